"""sweeps/paper.py: the paper driver runs every study kind on one program and refuses bad input."""

import json

import numpy as np
import pytest

from mjx_legs.analysis import summary
from mjx_legs.study import compile as cp
from mjx_legs.study import presets, store
from tests.programs import ENGINE_STUDY as STUDY
from tests.programs import ENGINE_TILE as TILE

TRIALS = 2  # per group: the driver's wiring, not its statistics


def test_paper_driver_runs_every_kind_on_one_program(engine_reference, tmp_path):
    """sweeps/paper.py: intact, amputation, baselines in one process, one tile, one program;
    TRIALS trials per group."""
    from sweeps import paper

    before = len(cp._COMPILED)
    argv = ["--preset", "quick", "--robots", "4", "--seconds", str(STUDY.seconds)]
    argv += ["--tile", str(TILE), "--trials", str(TRIALS), "--out", str(tmp_path), "--no-progress"]
    assert paper.main(argv) == 0
    # The shared Settings and tile are the reference study's: nothing new was compiled.
    assert len(cp._COMPILED) == before
    timing = json.loads((tmp_path / "paper-timing.json").read_text())
    assert list(timing["kinds"]) == ["intact+amputation", "baselines"]
    assert timing["tiles"] == {"4": TILE}
    assert timing["kinds"]["intact+amputation"]["trials"] == {"4": 2 * TRIALS}
    assert timing["kinds"]["baselines"]["trials"] == {"4": len(presets.BASELINE_MODES) * TRIALS}
    # (compiled here, or loaded from a store that an earlier test session filled)
    assert timing["kinds"]["baselines"]["robots"]["4"]["program"] in ("compiled", "store")
    intact = store.load(tmp_path / "intact-legs4.nc", lazy=False)
    base = store.load(tmp_path / "baselines-legs4.nc", lazy=False)
    fixed = base.alpha_fixed.values[base.group.values == "fixed"]
    mean_alpha = summary.mean_converged_alpha(intact)
    np.testing.assert_allclose(fixed, mean_alpha, rtol=1e-6)
    amp = store.load(tmp_path / "amputation-legs4.nc", lazy=False)
    assert (amp.amputation_time.values == STUDY.seconds / 2).all()


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--kinds", "intact,walk"], "'walk' is not a study kind"),
        (["--kinds", "baselines"], "baselines need intact"),
        (["--kinds", "baselines,intact"], "intact must run before baselines"),
        (["--robots", "5"], "5"),
        (["--tile", "0"], "--tile = 0"),
        (["--trials", "0"], "trials = 0: an integer >= 1"),
    ],
)
def test_paper_driver_rejects_bad_input_before_compiling(argv, says, monkeypatch, capsys):
    from sweeps import paper

    monkeypatch.setattr(cp, "compile_program", lambda *a: pytest.fail("compiled"))
    assert paper.main(argv + ["--out", "/nonexistent/never-written"]) == 2
    assert says in capsys.readouterr().err
