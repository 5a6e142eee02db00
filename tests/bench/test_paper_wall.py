"""benchmarks/paper_wall.py: cold and warm runs of a CI-sized paper study."""

import contextlib
import io
import json

import pytest

from tests.programs import BENCH_LEGS as LEGS
from tests.programs import BENCH_SECONDS as SECONDS


@pytest.mark.slow
def test_paper_wall_times_cold_and_warm_runs(tmp_path):
    """benchmarks.paper_wall end to end, CI-sized: two fresh processes, one shared cache."""
    from benchmarks import paper_wall

    argv = ["--out", str(tmp_path), "--preset", "quick", "--robots", str(LEGS)]
    argv += ["--seconds", str(SECONDS), "--tile", "2"]
    with contextlib.redirect_stdout(io.StringIO()):
        result = paper_wall.main(argv)
    saved = json.loads((tmp_path / "paper_wall.json").read_text())
    assert saved["cold"]["wall_s"] > 0 and saved["warm"]["wall_s"] > 0
    assert list(saved["cold"]["timing"]["kinds"]) == ["intact+amputation"]
    # The cold run filled the persistent cache and the executables store; the warm run loaded
    # its program from the store, and its results are the same bits.
    assert saved["cold"]["cache_files"] > 0
    programs = {run: saved[run]["timing"]["kinds"]["intact+amputation"]["robots"][str(LEGS)]
                for run in ("cold", "warm")}  # fmt: skip
    assert programs["cold"]["program"] == "compiled" and programs["warm"]["program"] == "store"
    assert saved["identical"] == {"amputation-legs4.nc": True, "intact-legs4.nc": True}
    assert result["identical"] == saved["identical"]
