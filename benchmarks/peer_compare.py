"""The C-engine peer against MJX: peer rows, the agreement check, and MJX over the peer.

:func:`bench_peer` times the same controller and MJCF on the MuJoCo C engine
(:mod:`benchmarks.cpu_peer`) over a thread pool or a process pool; :func:`agreement` runs MJX
and the peer from the same start with noise off and reports how far they part;
:func:`ratio_row` divides MJX's throughput at a robot's largest batch by the peer's.
"""

from __future__ import annotations

import os

import jax
import numpy as np

from benchmarks import cpu_peer
from benchmarks.harness import (
    MIN_TIMED_S,
    batched,
    compile_rollout,
    peak_memory_mb,
    trial_keys,
)
from mjx_legs.core import controller as ctl
from mjx_legs.core import rollout as rl

# Peer trials per worker thread: enough that every thread stays busy through a tick and the
# host-side numpy controller (one vectorized call per tick) is amortized over many trials.
PEER_TRIALS_PER_THREAD = 8
# Peer runs are repeated like MJX calls (until --min-time), but one takes only tens of ms at
# the default horizon, so the cap is higher.
PEER_MAX_REPS = 100
# Runs per row of the process-pool peer (median reported): its workers start once per row, so
# it cannot repeat until --min-time like the thread pool without timing the start-up.
PEER_PROCESS_REPS = 5
PEER_WORKERS = ("threads", "processes")
# Agreement check: compare MJX and the peer over the first CHECK_TICKS controller ticks
# (10 ticks = 0.37 s = 640 physics steps at the default 64 substeps). Later, float32 round-off
# (MJX) against float64 (C)
# is amplified at contact events and the trajectories part, as any two chaotic runs would.
CHECK_TICKS = 10
# Feedback strength of the second agreement run (fixed alpha): adaptive alpha is ~1e-2 during
# the first ticks, so only a strong fixed alpha makes the foot loads steer the CPG from tick 1.
CHECK_ALPHA = 1.0
# Max |MJX - peer| allowed over CHECK_TICKS (tests/bench/test_cpu_peer.py), per record field: about
# 100 times the largest deviation measured on the 4-legged robot, which is float32 round-off
# (MJX in float64 agrees with the peer to double precision), and far below what a real mismatch
# gives: an off-by-one tick or a wrong sign moves the CPG output, the root and alpha by much
# more than the bound within one tick (the measured deviations and per-tick motions:
# BENCHMARKS.md, "Agreement of MJX and the C-engine peer").
# The root position's bound is 1e-4 m since the default step became 8 times shorter: over 640
# steps its round-off reached 1.5e-5 m (adaptive run, 4 legs), against 4e-8 over 80 (BENCHMARKS.md).
AGREEMENT_ATOL = {"pos": 1e-4, "o": 1e-4, "load": 1e-3, "alpha": 1e-5}
COMPARED = tuple(AGREEMENT_ATOL)


def bench_peer(
    n_legs: int,
    settings: rl.Settings,
    threads: int,
    trials: int,
    min_s: float = MIN_TIMED_S,
    workers: str = "threads",
) -> dict:
    """One peer row: ``trials`` trials on the C engine over ``threads`` workers.

    ``workers="threads"``: a thread pool in this process (:func:`cpu_peer.run_peer`), the run
    repeated until ``min_s`` of wall time is timed (at most PEER_MAX_REPS runs; a peer run of a
    short horizon takes only tens of ms). ``"processes"``: one process per worker
    (:func:`cpu_peer.run_peer_processes`), PEER_PROCESS_REPS runs. The median run is reported.
    """
    robot = cpu_peer.load_robot(n_legs)
    params = cpu_peer.peer_params(robot)
    if workers == "processes":
        runs = cpu_peer.run_peer_processes(
            n_legs, settings, params, range(trials), threads, PEER_PROCESS_REPS
        )
    else:
        runs: list[cpu_peer.PeerResult] = []
        while not runs or (sum(r.wall_s for r in runs) < min_s and len(runs) < PEER_MAX_REPS):
            runs.append(cpu_peer.run_peer(robot, settings, params, range(trials), threads))
    r = sorted(runs, key=lambda r: r.wall_s)[len(runs) // 2]
    peak, source = peak_memory_mb(device=False)
    return dict(
        engine="c-peer",
        legs=n_legs,
        batch=trials,
        threads=r.n_threads,
        workers=workers,
        status="ok",
        wall_s=r.wall_s,
        reps=len(runs),
        cores_used=r.cores_used,
        physics_steps=r.physics_steps,
        steps_per_s=r.steps_per_s,
        sim_s_per_s=trials * settings.n_ticks * settings.control_dt / r.wall_s,
        leg_steps_per_s=r.steps_per_s * n_legs,
        peak_mb=peak,
        mem_source=source,
        load_1min=round(os.getloadavg()[0], 2),
    )


def agreement(
    n_legs: int,
    settings: rl.Settings,
    ticks: int = CHECK_TICKS,
    options: tuple[tuple[str, object], ...] = (),
) -> list[dict]:
    """MJX (jit, batch 1) against the peer, noise off, same start: max |difference|.

    Two runs: the default adaptive controller, and a fixed strong alpha (CHECK_ALPHA) whose
    foot-load feedback steers the CPG from the first tick. For each compared record field:
    the max deviation over the first ``ticks`` ticks and over the whole horizon, and
    ``agree_ticks``, how many ticks all fields stay within AGREEMENT_ATOL.
    """
    robot = cpu_peer.load_robot(n_legs)
    c = compile_rollout(n_legs, settings, 1, None, options)
    n_frames = max(1, min(ticks // settings.record_every, settings.n_records))
    out = []
    for mode, cp in (
        ("adaptive", ctl.default_params()),
        ("fixed", ctl.mode_params("fixed", alpha_fixed=CHECK_ALPHA)),
    ):
        params = cpu_peer.peer_params(robot, noise_std=0.0, controller=cp)
        mjx_rec = jax.device_get(c.fn(batched(params, 1), trial_keys(1)))
        peer_rec = cpu_peer.run_peer(robot, settings, params, [0], 1).record
        row: dict = dict(legs=n_legs, mode=mode, ticks=n_frames * settings.record_every)
        within = np.ones(settings.n_records, bool)
        for name in COMPARED:
            a = np.asarray(getattr(mjx_rec, name), np.float64)[0]
            b = np.asarray(getattr(peer_rec, name), np.float64)[0]
            dev = np.abs(a - b).reshape(settings.n_records, -1).max(axis=1)  # per frame
            row[f"{name}_dev"] = float(dev[:n_frames].max())
            row[f"{name}_dev_all"] = float(dev.max())
            within &= dev <= AGREEMENT_ATOL[name]
        first_out = int(np.argmin(within)) if not within.all() else settings.n_records
        row["agree_ticks"] = first_out * settings.record_every
        row["horizon_ticks"] = settings.n_ticks
        out.append(row)
    return out


def ratio_row(n_legs: int, result: dict) -> dict:
    """MJX at this robot's largest batch that ran, over the peer: its fastest row at the most
    workers (threads or processes), and 1 thread."""
    ok = [
        r
        for r in result["mjx"]
        if r["legs"] == n_legs and r["status"] == "ok" and r.get("variant", "base") == "base"
    ]
    peers = [r for r in result["peer"] if r["legs"] == n_legs]
    row: dict = dict(legs=n_legs)
    if ok and peers:
        best = max(ok, key=lambda r: r["batch"])
        n_most = max(r["threads"] for r in peers)
        most = max((r for r in peers if r["threads"] == n_most), key=lambda r: r["steps_per_s"])
        one = min(peers, key=lambda r: r["threads"])
        row.update(
            mjx_batch=best["batch"],
            mjx_steps_per_s=best["steps_per_s"],
            peer_threads=most["threads"],
            peer_workers=most.get("workers", "threads"),
            peer_steps_per_s=most["steps_per_s"],
            ratio=best["steps_per_s"] / most["steps_per_s"],
            ratio_vs_1_thread=best["steps_per_s"] / one["steps_per_s"],
        )
    return row
