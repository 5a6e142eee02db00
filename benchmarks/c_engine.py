"""The C engine beside MJX in the benchmark: its rows, the agreement check, and the ratio.

The C engine is mjx_legs' second engine (:mod:`mjx_legs.core.cengine`): MuJoCo's
``mj_step`` in float64, the MJX rollout's own sensing and control jitted on the host, trials
spread over worker processes, one per core. Both engines run the benchmark's model, the
default one (:func:`harness.bench_robot`), with the same trial parameters and keys.

:func:`bench_c` times ``cengine.run_trials`` on ``workers`` processes as a study calls it (the
pool started and the controllers compiled by a first, untimed call; then the median of timed
calls, which include sending the trials to the workers and the records back);
:func:`agreement` runs both engines from the same start with noise off and reports how far they
part; :func:`ratio_row` divides the C engine's throughput on all workers by MJX's at its
best batch.
"""

from __future__ import annotations

import os
import statistics

import jax
import numpy as np

from benchmarks.harness import (
    MIN_TIMED_S,
    batched,
    bench_robot,
    compile_rollout,
    peak_memory_mb,
    time_calls,
    trial_keys,
)
from mjx_legs.core import cengine
from mjx_legs.core import controller as ctl
from mjx_legs.core import loop as lp

# C-engine trials per worker process: each worker then steps several trials between its
# controller calls (one vmapped call per tick over its trials), as a study's chunk does.
TRIALS_PER_WORKER = 8
# C-engine calls are repeated like MJX calls (until --min-time) but take only tenths of a
# second at the default horizon, so the cap is higher.
C_MAX_REPS = 50
# Agreement check: compare MJX and the C engine over the first CHECK_TICKS controller ticks
# (10 ticks = 0.37 s = 640 physics steps at the default 64 substeps). Later, float32 round-off
# (MJX) against float64 (C) is amplified at contact events and the trajectories part, as any two
# chaotic runs would.
CHECK_TICKS = 10
# Feedback strength of the second agreement run (fixed alpha): adaptive alpha is ~1e-2 during
# the first ticks, so only a strong fixed alpha makes the foot loads steer the CPG from tick 1.
CHECK_ALPHA = 1.0
# Max |MJX - C| allowed over CHECK_TICKS (tests/bench/test_c_engine.py), per record field: 8 to
# 200 times the largest deviation measured on the default 4-legged robot (pos 4e-7 m, o 1.3e-5,
# load 9e-7, alpha 5e-9: float32 round-off, amplified by the contacts in the fixed-alpha run;
# BENCHMARKS.md, "Agreement of MJX and the C engine"), and far below what a real mismatch
# gives: a 10 % different alpha moves the CPG output by more than 0.01 within the same ticks
# (the test checks it).
AGREEMENT_ATOL = {"pos": 1e-5, "o": 1e-4, "load": 1e-4, "alpha": 1e-6}
COMPARED = tuple(AGREEMENT_ATOL)


def bench_c(
    n_legs: int, settings: lp.Settings, workers: int, trials: int, min_s: float = MIN_TIMED_S
) -> dict:
    """One C-engine row: ``trials`` trials of the default model on ``workers`` processes
    (1: in this process). A first call starts the workers and compiles their controllers; the
    calls after it are timed until ``min_s`` of wall time (at most C_MAX_REPS)."""
    robot = bench_robot(n_legs)
    params = batched(lp.default_params(robot), trials)
    keys = trial_keys(trials)
    first, times, _ = time_calls(
        lambda: cengine.run_trials(robot, settings, params, keys, workers), min_s, C_MAX_REPS
    )
    wall = statistics.median(times)
    steps = settings.n_ticks * settings.substeps
    peak, source = peak_memory_mb(device=False)
    return dict(
        engine="c",
        legs=n_legs,
        batch=trials,
        workers=min(workers, trials),
        status="ok",
        first_call_s=first,
        wall_s=wall,
        reps=len(times),
        physics_steps=steps,
        steps_per_s=steps * trials / wall,
        sim_s_per_s=trials * settings.n_ticks * settings.control_dt / wall,
        leg_steps_per_s=steps * trials * n_legs / wall,
        peak_mb=peak,
        mem_source=source,
        load_1min=round(os.getloadavg()[0], 2),
    )


def agreement_params(robot, mode: str) -> lp.TrialParams:
    """One trial of the agreement check, noise off: the default adaptive controller
    (``"adaptive"``) or a strong fixed alpha (``"fixed"``, CHECK_ALPHA)."""
    cp = ctl.default_params() if mode == "adaptive" else ctl.mode_params("fixed", CHECK_ALPHA)
    return lp.default_params(robot, noise_std=0.0, controller=cp)


def agreement(
    n_legs: int,
    settings: lp.Settings,
    ticks: int = CHECK_TICKS,
    options: tuple[tuple[str, object], ...] = (),
) -> list[dict]:
    """MJX (jit, batch 1) against the C engine, noise off, same start and key: max |difference|.

    Two runs: the default adaptive controller, and a fixed strong alpha (CHECK_ALPHA) whose
    foot-load feedback steers the CPG from the first tick. For each compared record field:
    the max deviation over the first ``ticks`` ticks and over the whole horizon, and
    ``agree_ticks``, how many ticks all fields stay within AGREEMENT_ATOL.
    """
    robot = bench_robot(n_legs)
    c = compile_rollout(n_legs, settings, 1, None, options)
    n_frames = max(1, min(ticks // settings.record_every, settings.n_records))
    out = []
    for mode in ("adaptive", "fixed"):
        params = batched(agreement_params(robot, mode), 1)
        mjx_rec = jax.device_get(c.fn(params, trial_keys(1)))
        c_rec = cengine.run_trials(robot, settings, params, trial_keys(1), workers=1)
        row: dict = dict(legs=n_legs, mode=mode, ticks=n_frames * settings.record_every)
        first_out = settings.n_records
        for name in COMPARED:
            a = np.asarray(getattr(mjx_rec, name), np.float64)
            b = np.asarray(getattr(c_rec, name), np.float64)
            dev = np.abs(a - b)[0].reshape(settings.n_records, -1).max(axis=1)  # per frame
            row[f"{name}_dev"] = float(dev[:n_frames].max())
            row[f"{name}_dev_all"] = float(dev.max())
            first_out = min(first_out, int(first_disagreement(a, b, AGREEMENT_ATOL[name])[0]))
        row["agree_ticks"] = first_out * settings.record_every
        row["horizon_ticks"] = settings.n_ticks
        out.append(row)
    return out


def first_disagreement(a: np.ndarray, b: np.ndarray, tol: float) -> np.ndarray:
    """(N,) the first record index per trial where |a - b| > tol anywhere; T if never.
    a, b: (N, T, ...) records of the same trials on the two engines."""
    bad = np.abs(a - b).reshape(a.shape[0], a.shape[1], -1).max(-1) > tol  # (N, T)
    return np.where(bad.any(1), bad.argmax(1), a.shape[1])


def ratio_row(n_legs: int, result: dict) -> dict:
    """The C engine on its most workers (and on 1) over MJX at this robot's best batch, the
    base row of the most steps/s; and the fastest MJX row of any variant over the C engine."""
    ok = [
        r
        for r in result["mjx"]
        if r["legs"] == n_legs and r["status"] == "ok" and r.get("variant", "base") == "base"
    ]
    rows = [r for r in result["c"] if r["legs"] == n_legs]
    row: dict = dict(legs=n_legs)
    if ok and rows:
        best = max(ok, key=lambda r: r["steps_per_s"])
        most = max(rows, key=lambda r: (r["workers"], r["steps_per_s"]))
        one = min(rows, key=lambda r: r["workers"])
        row.update(
            mjx_batch=best["batch"],
            mjx_steps_per_s=best["steps_per_s"],
            c_workers=most["workers"],
            c_steps_per_s=most["steps_per_s"],
            c_over_mjx=most["steps_per_s"] / best["steps_per_s"],
            c_1_over_mjx=one["steps_per_s"] / best["steps_per_s"],
        )
    variants = [r for r in result["mjx"] if r["legs"] == n_legs and r["status"] == "ok"]
    if variants and rows:  # the fastest program of any variant (e.g. physics=warp)
        fastest = max(variants, key=lambda r: r["steps_per_s"])
        row.update(
            fastest_variant=fastest.get("variant", "base"),
            fastest_batch=fastest["batch"],
            fastest_steps_per_s=fastest["steps_per_s"],
            fastest_over_c=fastest["steps_per_s"] / most["steps_per_s"],
        )
    return row
