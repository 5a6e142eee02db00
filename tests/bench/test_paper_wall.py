"""benchmarks/paper_wall.py: cold and warm runs of a CI-sized paper study."""

import contextlib
import io
import json
import os

import pytest

from tests.programs import BENCH_LEGS as LEGS
from tests.programs import BENCH_SECONDS as SECONDS


@pytest.mark.slow
def test_paper_wall_times_cold_and_warm_runs(tmp_path):
    """benchmarks.paper_wall end to end, CI-sized: fresh processes (one per robot), one shared
    cache; the JSON says what was timed."""
    from benchmarks import paper_wall

    argv = ["--out", str(tmp_path), "--preset", "quick", "--robots", str(LEGS), "--per-robot"]
    argv += ["--kinds", "intact,amputation", "--seconds", str(SECONDS), "--tile", "2"]
    argv += ["--trials", "2"]
    # In two commands, as on a machine that limits one command's time: the cold run, then the
    # warm run completing the cold run's JSON.
    with contextlib.redirect_stdout(io.StringIO()):
        cold = paper_wall.main([*argv, "--stage", "cold"])
        assert "warm" not in cold and cold["cold"]["wall_s"] > 0
        result = paper_wall.main([*argv, "--stage", "warm"])
    saved = json.loads((tmp_path / "paper_wall.json").read_text())
    assert saved["per_robot"] and saved["robots"] == str(LEGS)
    for run in ("cold", "warm"):
        assert list(saved[run]["processes"]) == [str(LEGS)]
        proc = saved[run]["processes"][str(LEGS)]
        assert saved[run]["wall_s"] >= proc["wall_s"] > proc["timing"]["total_s"] > 0
        assert list(proc["timing"]["kinds"]) == ["intact+amputation"]
    timed = saved["timed"]
    assert (timed["engine"], timed["physics"], timed["model"]) == ("mjx", "jax", "lab")
    assert timed["substeps"] == 64 and timed["platform"] == "cpu" and timed["device"]
    assert timed["robots"] == [LEGS]
    # The cold run filled the persistent cache and the executables store; the warm run loaded
    # its program from the store, and its results are the same bits.
    assert saved["cold"]["cache_files"] > 0
    programs = {
        run: saved[run]["processes"][str(LEGS)]["timing"]["kinds"]["intact+amputation"]["robots"]
        for run in ("cold", "warm")
    }
    assert programs["cold"][str(LEGS)]["program"] == "compiled"
    assert programs["warm"][str(LEGS)]["program"] == "store"
    where = f"legs{LEGS}"
    assert saved["identical"] == {
        f"{where}/amputation-legs{LEGS}.nc": True,
        f"{where}/intact-legs{LEGS}.nc": True,
    }
    assert result["identical"] == saved["identical"]


def test_a_warm_stage_needs_the_cold_run_of_the_same_command(tmp_path):
    """--stage warm refuses, before running anything, without a cold run in --out or after a
    cold run of another command."""
    from benchmarks import paper_wall

    argv = ["--out", str(tmp_path), "--preset", "quick", "--robots", "6", "--stage", "warm"]
    with pytest.raises(SystemExit, match="no cold run at .*paper_wall.json"):
        paper_wall.main(argv)
    cold = dict(command_extra=["--preset", "quick"], robots="6", per_robot=False,
                executables_store=True, cold={"wall_s": 1.0})  # fmt: skip
    (tmp_path / "paper_wall.json").write_text(json.dumps(cold))
    with pytest.raises(SystemExit, match="command_extra = .* but the cold run"):
        paper_wall.main(argv)


def test_mps_is_refused_before_anything_runs_where_its_control_is_missing(tmp_path, monkeypatch):
    from benchmarks import paper_wall

    monkeypatch.setattr(paper_wall.shutil, "which", lambda name: None)
    monkeypatch.setattr(paper_wall, "run_paper", lambda *a: pytest.fail("ran"))
    with pytest.raises(SystemExit, match="--mps: nvidia-cuda-mps-control is not on PATH"):
        paper_wall.main(["--out", str(tmp_path), "--robots", "6", "--mps"])


def test_the_mps_daemon_is_started_for_the_run_and_stopped_after(tmp_path, monkeypatch):
    """mps_daemon starts the control daemon, yields its pipe directory for the processes
    started meanwhile, and quits it after; this process's environment stays as it was."""
    from benchmarks import paper_wall

    calls = []

    def run(cmd, **kw):  # (command, its input, the pipe directory it was given)
        calls.append((cmd, kw.get("input"), kw["env"]["CUDA_MPS_PIPE_DIRECTORY"]))

    monkeypatch.setattr(paper_wall.shutil, "which", lambda name: f"/bin/{name}")
    monkeypatch.setattr(paper_wall.subprocess, "run", run)
    monkeypatch.delenv("CUDA_MPS_PIPE_DIRECTORY", raising=False)
    with paper_wall.mps_daemon(tmp_path / "mps") as env:
        assert "CUDA_MPS_PIPE_DIRECTORY" not in os.environ
    pipe = str((tmp_path / "mps" / "pipe").resolve())
    assert env["CUDA_MPS_PIPE_DIRECTORY"] == pipe
    control = "/bin/nvidia-cuda-mps-control"
    assert calls == [([control, "-d"], None, pipe), ([control], "quit\n", pipe)]


def test_what_was_timed_names_the_robots_of_every_process():
    from benchmarks import paper_wall

    study = dict(model="lab", substeps=64, engine="mjx", physics="warp")
    timings = [
        dict(device="GPU", platform="gpu", study=dict(study, robots=[n])) for n in (20, 4, 6)
    ]
    assert paper_wall.timed(timings) == dict(study, robots=[4, 6, 20], device="GPU", platform="gpu")
