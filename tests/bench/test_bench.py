"""benchmarks/bench.py and harness.py: the benchmark runs end to end on CPU (nothing here
checks speed), its options, and its out-of-memory handling.

CI-sized: the 4-legged robot, batch 1, 10 controller ticks; the smoke run's programs are
the session's ``bench_smoke`` (tests/programs.py), reused by the C-engine agreement tests.
"""

import contextlib
import dataclasses
import io
import json

import jax
import numpy as np
import pytest

from benchmarks import bench, c_engine, harness, variants
from tests.programs import BENCH_LEGS as LEGS
from tests.programs import BENCH_SECONDS as SECONDS
from tests.programs import BENCH_SETTINGS as SETTINGS


def test_settings_match_the_smoke_run():
    assert bench.settings_of(bench.parse_args(["--seconds", str(SECONDS)])) == SETTINGS
    assert SETTINGS.n_ticks == c_engine.CHECK_TICKS


@pytest.mark.slow
def test_harness_runs_end_to_end(bench_smoke):
    out, result, text = bench_smoke
    saved = json.loads(out.read_text())
    assert saved["env"]["platform"] == jax.default_backend() and saved["env"]["mujoco"]
    mjx = saved["mjx"]
    assert [(r["variant"], r["legs"], r["batch"], r["status"]) for r in mjx] == [
        ("base", LEGS, 1, "ok"),
        ("u2", LEGS, 1, "ok"),
        ("phys", LEGS, 1, "ok"),
    ]
    for r in mjx:
        for key in ("lower_s", "compile_s", "wall_s", "steps_per_s", "sim_s_per_s", "peak_mb"):
            assert r[key] > 0, key
        assert r["physics_steps"] == SETTINGS.n_ticks * SETTINGS.substeps
    assert mjx[0]["speedup_vs_b1"] == pytest.approx(1.0)
    for r in mjx[1:]:
        assert r["sim_vs_base"] > 0 and r["compile_vs_base"] > 0 and "speedup_vs_b1" not in r
    assert saved["precompile_s"] > 0 and saved["env"]["compile_workers"] == 2
    # Compiled ahead: every program is logged as it finishes, so a run cut short keeps them.
    logged = sorted((e["program"], e["batch"]) for e in saved["compiled"])
    assert logged == [("base", 1), ("fit", 1), ("phys", 1), ("u2", 1)]
    assert all(e["compile_s"] > 0 and e["done_at_s"] > 0 for e in saved["compiled"])
    assert saved["precompile_s"] == max(e["done_at_s"] for e in saved["compiled"])
    [fit] = saved["fit"]
    assert (fit["legs"], fit["batch"], fit["seconds"]) == (LEGS, 1, SECONDS)
    assert fit["compile_s"] > 0
    c = saved["c"]
    assert [(r["workers"], r["batch"]) for r in c] == [(1, 2), (2, 4)]
    assert all(r["steps_per_s"] > 0 and r["first_call_s"] > 0 for r in c)
    [ratio] = saved["ratio"]
    assert ratio["c_workers"] == 2 and ratio["c_steps_per_s"] == c[1]["steps_per_s"]
    # Over MJX's best base row (variants do not count; over several batches: test_ratio_row).
    best = mjx[0]
    assert ratio["mjx_batch"] == best["batch"] and ratio["mjx_steps_per_s"] == best["steps_per_s"]
    assert ratio["c_over_mjx"] == pytest.approx(c[1]["steps_per_s"] / best["steps_per_s"])
    assert {r["mode"] for r in saved["agreement"]} == {"adaptive", "fixed"}
    assert out.with_suffix(".csv").read_text().count("\n") == len(mjx) + len(c) + 1
    assert "| c/mjx |" in out.with_suffix(".md").read_text()
    # The table comes last.
    tail = text[text.index("== MJX closed loop") :]
    assert "steps/s" in tail and "c/mjx" in tail and "max |MJX - C|" in tail
    assert text.rstrip().splitlines()[-1].startswith("wrote ")


@pytest.mark.slow
def test_unrolled_substeps_compute_the_same_trial(bench_smoke):
    """Settings.unroll changes the loop structure, not the arithmetic."""
    args = harness.call_args(harness.bench_robot(LEGS), 1)
    base = harness.compile_rollout(LEGS, SETTINGS, 1).fn(*args)
    unrolled = harness.compile_rollout(LEGS, dataclasses.replace(SETTINGS, unroll=2), 1).fn(*args)
    for name in ("pos", "o", "load", "alpha"):
        np.testing.assert_allclose(
            getattr(unrolled, name), getattr(base, name), atol=1e-5, err_msg=name
        )


def test_ratio_row():
    """The C engine on its most workers over MJX's base row of the most steps/s at any batch
    (other robots, failed rows and variants do not count); the fastest row of any variant
    over the C engine."""
    mjx = [
        dict(legs=LEGS, batch=1, variant="base", status="ok", steps_per_s=10.0),
        dict(legs=LEGS, batch=2, variant="base", status="ok", steps_per_s=30.0),
        dict(legs=LEGS, batch=4, variant="base", status="oom"),
        dict(legs=LEGS, batch=2, variant="phys", status="ok", steps_per_s=90.0),
        dict(legs=6, batch=2, variant="base", status="ok", steps_per_s=500.0),
    ]
    c = [dict(legs=LEGS, workers=w, steps_per_s=s) for w, s in ((1, 6.0), (2, 12.0))]
    row = c_engine.ratio_row(LEGS, dict(mjx=mjx, c=c))
    assert (row["mjx_batch"], row["mjx_steps_per_s"], row["c_workers"]) == (2, 30.0, 2)
    assert row["c_over_mjx"] == pytest.approx(0.4) and row["c_1_over_mjx"] == pytest.approx(0.2)
    assert (row["fastest_variant"], row["fastest_batch"]) == ("phys", 2)
    assert row["fastest_over_c"] == pytest.approx(7.5)
    assert c_engine.ratio_row(LEGS, dict(mjx=[], c=c)) == dict(legs=LEGS)


def test_parse_variant():
    v = variants.parse_variant("fast:substeps=4,solver_iterations=2,matmul_precision=highest")
    assert v.name == "fast" and v.precision == "highest" and v.stage == "closed-loop"
    assert v.apply(SETTINGS) == dataclasses.replace(SETTINGS, substeps=4, solver_iterations=2)
    v = variants.parse_variant("nd:deterministic=off,xla_gpu_autotune_level=0,stage=physics")
    assert v.options == (("xla_gpu_deterministic_ops", False), ("xla_gpu_autotune_level", 0))
    assert v.stage == "physics" and v.apply(SETTINGS) == SETTINGS
    for bad, says in (
        ("nocolon", "NAME:key=value"),
        ("x:substeps", "is not key=value"),
        ("x:bogus=1", "unknown key 'bogus'"),
        ("x:stage=gpu", "stage 'gpu'"),
    ):
        with pytest.raises(ValueError, match=says):
            variants.parse_variant(bad)
    assert bench.variant_plan("6=64,20=8", {6: [1, 2], 20: [1], 4: [1]}) == {6: 64, 20: 8}
    assert bench.variant_plan(None, {6: [1, 32], 20: [1, 4]}) == {6: 32, 20: 4}


def test_batch_plan():
    assert bench.batch_plan(None, [4, 6], 8, 2) == {4: [1, 2, 4, 8], 6: [1, 2, 4, 8]}
    plan = bench.batch_plan(["1,32", "20=1,64"], [6, 20], 8, 2)
    assert plan == {6: [1, 32], 20: [1, 64]}


def test_c_workers_are_checked():
    assert bench.c_workers("1,all", 16) == [1, 16] and bench.c_workers("2,2,1", 2) == [1, 2]
    with pytest.raises(SystemExit), contextlib.redirect_stderr(io.StringIO()) as err:
        bench.parse_args(["--c-workers", "1,many"])
    assert "'many'" in err.getvalue() and "'all'" in err.getvalue()


def test_out_of_memory_ends_the_robots_sweep(monkeypatch, tmp_path):
    """An XLA resource-exhausted error becomes an "oom" row; larger batches are not tried."""

    def fake_compile(n_legs, settings, batch, *_):
        if batch >= 4:
            raise RuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 1 GiB")
        raise AssertionError("only the out-of-memory path is exercised here")

    monkeypatch.setattr(harness, "compile_rollout", fake_compile)
    row = harness.bench_mjx(LEGS, SETTINGS, 4, 0.0)
    assert row["status"] == "oom" and "RESOURCE_EXHAUSTED" in row["error"]
    with pytest.raises(AssertionError):  # any other error propagates
        harness.bench_mjx(LEGS, SETTINGS, 2, 0.0)

    tried = []

    def fake_bench(n_legs, settings, batch, min_s, *_):
        tried.append(batch)
        return dict(
            engine="mjx",
            legs=n_legs,
            batch=batch,
            status="oom" if batch >= 4 else "ok",
            steps_per_s=1.0,
            sim_s_per_s=1.0,
            lower_s=0.0,
            compile_s=0.0,
        )

    monkeypatch.setattr(harness, "bench_mjx", fake_bench)
    argv = f"--robots {LEGS} --max-batch 64 --seconds {SECONDS} --out {tmp_path / 'b.json'}"
    with contextlib.redirect_stdout(io.StringIO()):
        bench.run_benchmark(bench.parse_args(argv.split()))
    assert tried == [1, 2, 4]
