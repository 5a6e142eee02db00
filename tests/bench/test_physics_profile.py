"""benchmarks/physics_profile.py: the stage profile runs and its stages compose to mjx.step."""

import contextlib
import io

import numpy as np
import pytest

from benchmarks import physics_profile
from tests.programs import BENCH_LEGS as LEGS


@pytest.mark.slow
def test_physics_profile_runs():
    """The stage profile runs (one stage timed, the smallest: each is a program of its own),
    and its stages, all run in order, are mjx.step bit for bit."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rows = physics_profile.profile(LEGS, "auto", batch=2, min_s=0.0, stages=("integrate",))
    assert [r["stage"] for r in rows] == ["loop", "integrate", "step"]
    assert all(np.isfinite(r["ms"]) and r["compile_s"] > 0 for r in rows)
    assert all(r["stages_compose"] for r in rows)
    assert rows[-1]["share_of_step"] == 1.0 and rows[-1]["ms"] > 0
    assert f"sum of 1 of {len(physics_profile.STAGES)} stages" in physics_profile.markdown(rows)


def test_physics_profile_refuses_an_unknown_stage(capsys):
    with pytest.raises(SystemExit):
        physics_profile.parse_args(["--stages", "solve,warp"])
    assert "no stage warp" in capsys.readouterr().err
