"""The benchmark harness runs end to end on CPU, and the C-engine peer computes what MJX does.

CI-sized: the 4-legged robot, batch 1 and 2, 10 controller ticks. The two compiled programs
(batch 1 and 2) are compiled once by the smoke run and reused by the agreement tests
(``harness.compile_rollout`` is cached per process). Nothing here checks speed.
"""

import contextlib
import dataclasses
import io
import json

import jax
import numpy as np
import pytest

from benchmarks import bench, cpu_peer, harness, peer_compare, physics_profile, variants
from mjx_legs.core import controller as ctl
from mjx_legs.core import rollout as rl

LEGS = 4
# 10 ticks: round(0.37 s x 27 Hz) = 10 = peer_compare.CHECK_TICKS, so the smoke run's batch-1
# program is the one the agreement check needs.
SECONDS = 0.37
SETTINGS = rl.Settings(seconds=SECONDS)
# The agreement bounds were measured with XLA:CPU float32; a GPU has other round-off (and may
# use TF32 matmuls), so there the harness reports the agreement instead of a test asserting it.
cpu_only = pytest.mark.skipif(
    jax.default_backend() != "cpu", reason="agreement tolerance calibrated on CPU float32"
)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    argv = f"--robots {LEGS} --batches 1,2 --seconds {SECONDS} --peer --peer-threads 1,2"
    argv += f" --peer-trials-per-thread 2 --min-time 0 --out {out}"
    # The optimization-study paths: variants (one Settings knob, the physics-only stage), the
    # compile-only memory fit of the study program, all compiled up front on 2 threads.
    argv += f" --variant u2:unroll=2 --variant phys:stage=physics --variant-batches {LEGS}=2"
    argv += f" --fit {LEGS}=2 --fit-seconds {SECONDS} --compile-workers 2"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        result = bench.run_benchmark(bench.parse_args(argv.split()))
    return out, result, stdout.getvalue()


def test_settings_match_the_smoke_run():
    assert bench.settings_of(bench.parse_args(["--seconds", str(SECONDS)])) == SETTINGS
    assert SETTINGS.n_ticks == peer_compare.CHECK_TICKS


def test_harness_runs_end_to_end(smoke):
    out, result, text = smoke
    saved = json.loads(out.read_text())
    assert saved["env"]["platform"] == jax.default_backend() and saved["env"]["mujoco"]
    mjx = saved["mjx"]
    assert [(r["variant"], r["legs"], r["batch"], r["status"]) for r in mjx] == [
        ("base", LEGS, 1, "ok"),
        ("base", LEGS, 2, "ok"),
        ("u2", LEGS, 2, "ok"),
        ("phys", LEGS, 2, "ok"),
    ]
    for r in mjx:
        for key in ("lower_s", "compile_s", "wall_s", "steps_per_s", "sim_s_per_s", "peak_mb"):
            assert r[key] > 0, key
        assert r["physics_steps"] == SETTINGS.n_ticks * SETTINGS.substeps
    assert mjx[0]["speedup_vs_b1"] == pytest.approx(1.0)
    for r in mjx[2:]:
        assert r["sim_vs_base"] > 0 and r["compile_vs_base"] > 0 and "speedup_vs_b1" not in r
    assert saved["precompile_s"] > 0 and saved["env"]["compile_workers"] == 2
    # Compiled ahead: every program is logged as it finishes, so a run cut short keeps them.
    logged = sorted((e["program"], e["batch"]) for e in saved["compiled"])
    assert logged == [("base", 1), ("base", 2), ("fit", 2), ("phys", 2), ("u2", 2)]
    assert all(e["compile_s"] > 0 and e["done_at_s"] > 0 for e in saved["compiled"])
    assert saved["precompile_s"] == max(e["done_at_s"] for e in saved["compiled"])
    [fit] = saved["fit"]
    assert (fit["legs"], fit["batch"], fit["seconds"]) == (LEGS, 2, SECONDS)
    assert fit["compile_s"] > 0
    peer = saved["peer"]
    assert [(r["threads"], r["workers"]) for r in peer] == [
        (1, "threads"),
        (2, "threads"),
        (2, "processes"),
    ]
    assert all(r["steps_per_s"] > 0 for r in peer)
    assert saved["ratio"][0]["peer_steps_per_s"] == max(r["steps_per_s"] for r in peer[1:])
    assert saved["ratio"][0]["mjx_batch"] == 2 and saved["ratio"][0]["ratio"] > 0
    assert {r["mode"] for r in saved["agreement"]} == {"adaptive", "fixed"}
    assert out.with_suffix(".csv").read_text().count("\n") == len(mjx) + len(peer) + 1
    # The ratio to the peer uses base rows only.
    assert saved["ratio"][0]["mjx_steps_per_s"] == mjx[1]["steps_per_s"]
    assert "| mjx/peer |" in out.with_suffix(".md").read_text()
    # The table comes last.
    tail = text[text.index("== MJX closed loop") :]
    assert "steps/s" in tail and "mjx/peer" in tail and "max |MJX - peer|" in tail
    assert text.rstrip().splitlines()[-1].startswith("wrote ")


def test_unrolled_substeps_compute_the_same_trial(smoke):
    """Settings.unroll changes the loop structure, not the arithmetic."""
    robot = cpu_peer.load_robot(LEGS)  # the peer's (as-written) body
    args = harness.call_args(robot, 2)
    base = harness.compile_rollout(LEGS, SETTINGS, 2).fn(*args)
    unrolled = harness.compile_rollout(LEGS, dataclasses.replace(SETTINGS, unroll=2), 2).fn(*args)
    for name in ("pos", "o", "load", "alpha"):
        np.testing.assert_allclose(
            getattr(unrolled, name), getattr(base, name), atol=1e-5, err_msg=name
        )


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


@cpu_only
@pytest.mark.parametrize("mode", ["adaptive", "fixed"])
def test_peer_agrees_with_mjx(mode, smoke):
    """Noise off, same start: MJX (float32) and the C engine (float64) stay within tolerance.

    10 ticks (80 physics steps): long enough that the fixed-alpha run feeds every foot load
    into the CPG and the body moves, short enough that float32 round-off has not yet been
    amplified by a contact event into a different trajectory. See peer_compare.AGREEMENT_ATOL for
    the measured deviations and why the bounds are what they are.
    """
    rows = {r["mode"]: r for r in peer_compare.agreement(LEGS, SETTINGS)}
    r = rows[mode]
    assert r["ticks"] == peer_compare.CHECK_TICKS
    for name, tol in peer_compare.AGREEMENT_ATOL.items():
        assert r[f"{name}_dev"] <= tol, f"{mode}: max |mjx - peer| of {name} = {r[name + '_dev']}"
    assert r["agree_ticks"] == peer_compare.CHECK_TICKS


def test_agreement_check_can_fail():
    """A 10 % different feedback strength in the peer is caught: the bounds are not vacuous."""
    robot = cpu_peer.load_robot(LEGS)  # the peer's (as-written) body
    c = harness.compile_rollout(LEGS, SETTINGS, 1)
    params = cpu_peer.peer_params(
        robot,
        noise_std=0.0,
        controller=ctl.mode_params("fixed", alpha_fixed=peer_compare.CHECK_ALPHA),
    )
    wrong = dataclasses.replace(
        params, controller=ctl.mode_params("fixed", alpha_fixed=0.9 * peer_compare.CHECK_ALPHA)
    )
    mjx_o = np.asarray(c.fn(harness.batched(params, 1), harness.trial_keys(1)).o)[0]
    peer_o = cpu_peer.run_peer(robot, SETTINGS, wrong, [0]).record.o[0]
    assert np.abs(mjx_o - peer_o).max() > 100 * peer_compare.AGREEMENT_ATOL["o"]


def test_peer_does_not_depend_on_threads():
    robot = cpu_peer.load_robot(LEGS)  # the peer's (as-written) body
    params = cpu_peer.peer_params(robot)  # with sensor noise: per-trial streams must follow trials
    one = cpu_peer.run_peer(robot, SETTINGS, params, range(3), 1).record
    two = cpu_peer.run_peer(robot, SETTINGS, params, range(3), 2).record
    for f in dataclasses.fields(rl.Record):
        np.testing.assert_array_equal(getattr(one, f.name), getattr(two, f.name), err_msg=f.name)


def test_process_peer_runs_the_same_trials():
    """The process-pool peer splits trials over workers; each trial is the thread peer's."""
    robot = cpu_peer.load_robot(LEGS)  # the peer's (as-written) body
    params = cpu_peer.peer_params(robot)
    ref = cpu_peer.run_peer(robot, SETTINGS, params, range(3), 1).record
    runs = cpu_peer.run_peer_processes(LEGS, SETTINGS, params, range(3), 2, repeats=2)
    assert len(runs) == 2
    for r in runs:
        assert (r.n_trials, r.n_threads) == (3, 2) and r.wall_s > 0 and r.cpu_s > 0
        for f in dataclasses.fields(rl.Record):
            np.testing.assert_array_equal(getattr(r.record, f.name), getattr(ref, f.name), f.name)


def test_peer_workers_are_checked():
    with pytest.raises(SystemExit), contextlib.redirect_stderr(io.StringIO()) as err:
        bench.parse_args(["--peer-workers", "threads,fibers"])
    assert "fibers" in err.getvalue() and "processes" in err.getvalue()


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


def test_physics_profile_runs():
    """The stage profile runs, and its stages, run in order, are mjx.step bit for bit."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rows = physics_profile.profile(LEGS, "auto", batch=2, min_s=0.0)
    names = ["loop", *(name for name, _ in physics_profile.STAGES), "step"]
    assert [r["stage"] for r in rows] == names
    assert all(np.isfinite(r["ms"]) and r["compile_s"] > 0 for r in rows)
    assert all(r["stages_compose"] for r in rows)
    assert rows[-1]["share_of_step"] == 1.0 and rows[-1]["ms"] > 0
    assert "step" in physics_profile.markdown(rows)
