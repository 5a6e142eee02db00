"""Benchmark of the closed loop as users run it, on CPU or GPU, against the C-engine peer.

One command (see BENCHMARKS.md for the CPU and GPU runs)::

    python -m benchmarks.bench --robots 4,6 --batches 1,32,256 --seconds 2 --peer --out b.json

For each robot and batch size it compiles ``jax.jit(jax.vmap(make_rollout(robot, settings)))``
with default :class:`mjx_legs.core.rollout.Settings` (controller + learning + sensing + physics
substeps + recording; flags override the knobs), a flat batch of (params, key) as sweeps run it,
and reports:

- ``lower_s``, ``compile_s``: tracing + lowering, and XLA compilation, timed apart from running;
  ``cache_hits``: persistent-cache hits during that compilation (only with ``--cache DIR``);
- ``first_call_s``: the first call of the compiled program (not used for throughput);
- ``steps_per_s``: robot-steps per wall second, physics steps x trials / wall s of one call of
  the already-compiled program (median of repeated calls, ``block_until_ready``);
- ``sim_s_per_s``: simulated seconds per wall second, trials x seconds / wall s;
- ``speedup_vs_b1``: steps_per_s relative to batch 1 of the same robot;
  ``leg_steps_per_s``: steps_per_s x legs (compares robots of different size);
- ``program_mb``: XLA's peak memory estimate of this row's compiled program;
  ``peak_mb``: the device's ``peak_bytes_in_use`` (GPU), else the process's max RSS (CPU),
  a process-lifetime peak: a row can show an earlier, larger row's peak;
- ``cores_used``: process CPU s / wall s over the timed calls (on CPU, how many cores the
  run really got; on GPU, the host thread); ``load_1min``: the host's 1-minute load average
  after the row. CPU timings are only as good as the host is idle.

With ``--peer`` the same controller and MJCF run on the MuJoCo C engine over a thread pool and
over a process pool (:mod:`benchmarks.cpu_peer`) at several worker counts, and the ratio MJX /
peer (its faster pool) is reported at each robot's largest batch; the agreement of the two
(noise off, same start) is checked over the first ``CHECK_TICKS`` ticks. The tables are printed
last; ``--out`` gets JSON, and CSV and Markdown tables beside it.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import csv
import dataclasses
import functools
import gc
import importlib.metadata
import json
import math
import os
import pathlib
import platform
import resource
import statistics
import sys
import threading
import time

if __package__ in (None, ""):  # run as a script: python benchmarks/bench.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from benchmarks import cpu_peer
from mjx_legs.core import controller as ctl
from mjx_legs.core import rollout as rl
from mjx_legs.study import compile as study_compile
from mjx_legs.study import provenance

# --- Constants ------------------------------------------------------------------------------
# Default horizon of a trial [s]: throughput is steady state, so the horizon only has to make
# one call long enough to time (2 s = 54 ticks = 432 physics steps at the default substeps).
DEFAULT_SECONDS = 2.0
# Without --batches, batch sizes grow by --batch-factor from 1 up to --max-batch or the first
# out-of-memory error. Default ceilings: on GPU, MJX_NOTES.md measured 6-leg throughput still
# rising at batch 8192, so the sweep goes one doubling further; on CPU throughput levels off by
# batch 32-128 (MJX_NOTES.md) and larger batches only take longer.
DEFAULT_MAX_BATCH = {"gpu": 16384, "cpu": 64}
# Timed repeats of a compiled call: at least one, more until MIN_TIMED_S of wall time is
# accumulated (median reported), at most MAX_TIMED_REPS.
MIN_TIMED_S = 1.0
MAX_TIMED_REPS = 10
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
# (10 ticks = 0.37 s = 80 physics steps). Later, float32 round-off (MJX) against float64 (C)
# is amplified at contact events and the trajectories part, as any two chaotic runs would.
CHECK_TICKS = 10
# Feedback strength of the second agreement run (fixed alpha): adaptive alpha is ~1e-2 during
# the first ticks, so only a strong fixed alpha makes the foot loads steer the CPG from tick 1.
CHECK_ALPHA = 1.0
# Max |MJX - peer| allowed over CHECK_TICKS (tests/test_benchmarks.py). Measured on the
# 4-legged robot (2-core CPU, jax 0.11.2; the largest over the models of commits 06776bf and
# 3d3ca5c): pos 9e-8 m, o 3e-7, load 1.1e-5, alpha 6e-8; with
# MJX in float64 the two agree to 1e-15, so what is left is float32 round-off. The bounds
# are ~100x the measured values and still far below what a real mismatch gives: over the
# first 10 ticks the CPG output moves 0.02-0.36 per tick and the root 8-13 mm per tick
# (measured, 4 legs), so an off-by-one tick or a wrong sign is 100-1000x over the bound; alpha
# moves by about Bf e = 5e-3 e per tick.
AGREEMENT_ATOL = {"pos": 1e-5, "o": 1e-4, "load": 1e-3, "alpha": 1e-5}
COMPARED = tuple(AGREEMENT_ATOL)
# XLA's out-of-memory errors carry one of these (GPU: RESOURCE_EXHAUSTED; CPU: allocation).
OOM_MARKERS = ("RESOURCE_EXHAUSTED", "Out of memory", "out of memory", "Resource exhausted")
MB = 1024**2

# --- Persistent compilation cache events (counted per compilation) --------------------------
_CACHE_EVENTS = {"/jax/compilation_cache/cache_hits": 0, "/jax/compilation_cache/cache_misses": 0}


def _count_cache_event(event: str, **_kwargs) -> None:
    if event in _CACHE_EVENTS:
        _CACHE_EVENTS[event] += 1


jax.monitoring.register_event_listener(_count_cache_event)


# ------------------------------------------------------------------------------------------
# Environment
# ------------------------------------------------------------------------------------------


def environment() -> dict:
    """Device, versions, cores and load of this run (printed first, stored in the JSON)."""
    dev = jax.devices()[0]
    return dict(
        device_kind=dev.device_kind,
        platform=dev.platform,
        n_devices=jax.device_count(),
        jax=jax.__version__,
        jaxlib=importlib.metadata.version("jaxlib"),
        mujoco=mujoco.__version__,
        mujoco_mjx=importlib.metadata.version("mujoco-mjx"),
        python=platform.python_version(),
        cpu_count=os.cpu_count(),
        host_cores=cpu_peer.host_cores(),
        cpu_model=_cpu_model(),
        load_avg_1min=round(os.getloadavg()[0], 2),
        xla_flags=os.environ.get("XLA_FLAGS", ""),  # flags set outside the compile options
        x64=bool(jax.config.jax_enable_x64),
        matmul_precision=jax.config.jax_default_matmul_precision,
        compilation_cache=jax.config.jax_compilation_cache_dir
        if jax.config.jax_enable_compilation_cache
        else None,
        time=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    )


def _cpu_model() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _peak_memory_mb(device: bool = True) -> tuple[float, str]:
    """(peak memory [MB], its source): device peak_bytes_in_use, else the process max RSS."""
    stats = (jax.devices()[0].memory_stats() if device else None) or {}
    if "peak_bytes_in_use" in stats:
        return stats["peak_bytes_in_use"] / MB, "device_peak"
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / MB, "process_maxrss"


def _is_oom(e: BaseException) -> bool:
    return any(m in str(e) for m in OOM_MARKERS)


# ------------------------------------------------------------------------------------------
# MJX
# ------------------------------------------------------------------------------------------


def batched(tree, batch: int):
    """Stack ``batch`` copies of every leaf: a flat batch of trials, as a sweep builds it."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + jnp.shape(x)), tree)


def trial_keys(batch: int, seed: int = 0) -> jax.Array:
    """(batch,) one PRNG key per trial: those of trials 0..batch-1 of a study with ``seed``."""
    return provenance.trial_keys(seed, np.arange(batch))


@dataclasses.dataclass(frozen=True)
class Compiled:
    """A compiled ``jit(vmap(rollout))`` for one (robot, settings, batch) and its compile cost."""

    fn: jax.stages.Compiled
    lower_s: float
    compile_s: float
    cache_hits: int
    cache_misses: int
    program_mb: float | None


@dataclasses.dataclass(frozen=True)
class Variant:
    """A named change of the benchmarked program, for the optimization study (``--variant``).

    settings: (field, value) overrides of :class:`mjx_legs.core.rollout.Settings`;
    precision: ``jax.default_matmul_precision`` while tracing (None: JAX's default);
    options: (name, value) XLA compile options over the run's base options (``base_options``);
    stage: "closed-loop" (the full trial), "physics" (``physics_rollout``: the same MJX steps
    under an open-loop command, no sensing, controller or record) or "study" (the program
    studies compile, :func:`mjx_legs.study.compile.program`: the closed loop plus every metric), for
    the profile by stage.
    """

    name: str = "base"
    settings: tuple[tuple[str, object], ...] = ()
    precision: str | None = None
    options: tuple[tuple[str, object], ...] = ()
    stage: str = "closed-loop"

    def apply(self, settings: rl.Settings) -> rl.Settings:
        return dataclasses.replace(settings, **dict(self.settings))


BASE = Variant()
STAGES = ("closed-loop", "physics", "study")
# Open-loop command of the "physics" stage: every joint swings +-OPEN_LOOP_AMPLITUDE [rad] about
# the stance posture at the CPG's 1.4 Hz, legs in phase, so the feet make and break contact
# as in walking (MJX's Newton solver stops early once converged: a robot standing still
# would cost less per step than a walking one).
OPEN_LOOP_AMPLITUDE = 0.3
OPEN_LOOP_HZ = 1.4
# [rad] std of the random initial joint offsets of the "physics" stage (the study's joint
# jitter). The trials must differ: a vmapped computation that does not depend on the batched
# input is not batched at all, and identical trials timed batch 1 instead of batch B (the
# first version of this stage did that and "ran" 8x faster than the closed loop on CPU).
OPEN_LOOP_JITTER = 0.02
SETTINGS_FIELDS = tuple(f.name for f in dataclasses.fields(rl.Settings))


def _value(text: str):
    low = text.lower()
    if low in ("true", "on", "yes"):
        return True
    if low in ("false", "off", "no"):
        return False
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_variant(text: str) -> Variant:
    """``"name:key=value,key=value"``: Settings fields, ``matmul_precision``, ``xla_*`` options.

    ``deterministic=off`` is short for ``xla_gpu_deterministic_ops=false``.
    """
    name, sep, body = text.partition(":")
    if not sep or not name or not body:
        raise ValueError(f"--variant {text!r}: expected NAME:key=value[,key=value...]")
    settings, options, precision, stage = [], [], None, "closed-loop"
    for item in body.split(","):
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq:
            raise ValueError(f"--variant {text!r}: {item!r} is not key=value")
        value = _value(raw.strip())
        if key in SETTINGS_FIELDS:
            settings.append((key, value))
        elif key == "matmul_precision":
            precision = str(value)
        elif key == "stage":
            if value not in STAGES:
                raise ValueError(f"--variant {text!r}: stage {value!r}, one of {STAGES}")
            stage = str(value)
        elif key == "deterministic":
            options.append(("xla_gpu_deterministic_ops", bool(value)))
        elif key.startswith("xla_"):
            options.append((key, value))
        else:
            allowed = ", ".join(
                SETTINGS_FIELDS + ("matmul_precision", "stage", "deterministic", "xla_*")
            )
            raise ValueError(f"--variant {text!r}: unknown key {key!r}; allowed: {allowed}")
    return Variant(name, tuple(settings), precision, tuple(options), stage)


def base_options(platform: str, deterministic: bool = True) -> tuple[tuple[str, object], ...]:
    """XLA compile options of every row: on GPU, deterministic kernels, as studies run
    (mjx_legs.study.compile sets the same flag through XLA_FLAGS); none on CPU."""
    return (("xla_gpu_deterministic_ops", True),) if platform == "gpu" and deterministic else ()


_COMPILED: set[tuple] = set()


def call_args(robot, batch: int, stage: str = "closed-loop", device: bool = True) -> tuple:
    """The arguments of a ``batch``-trial call: (params, keys), or for the "study" stage the
    engine's (params, seed, trial index); placed on the default device if ``device``."""
    params = batched(cpu_peer.peer_params(robot), batch)
    if stage == "study":
        args = (params, np.zeros(batch, np.uint32), np.arange(batch, dtype=np.uint32))
    else:
        args = (params, trial_keys(batch))
    return jax.device_put(args) if device else args


def physics_rollout(robot, settings: rl.Settings):
    """``run(params, key) -> root positions (n_ticks, 3)``: MJX physics alone, for profiling.

    The same model, substeps and tick loop as :func:`mjx_legs.core.rollout.make_rollout`, driven by
    an open-loop command (OPEN_LOOP_AMPLITUDE at OPEN_LOOP_HZ) instead of the controllers;
    ``key`` draws the initial joint offsets (OPEN_LOOP_JITTER); ``params`` is not read.
    """
    mx = mjx.put_model(rl.physics_model(robot, settings), device=jax.local_devices()[0])
    act = jnp.asarray(robot.leg_actuators).reshape(-1)
    stand = jnp.asarray(robot.stand_qpos, jnp.float32)[jnp.asarray(robot.leg_qpos_adr)]
    stand = stand.reshape(-1)

    qadr = jnp.asarray(robot.leg_qpos_adr)

    def run(params, key):
        del params
        qpos = jnp.asarray(robot.stand_qpos, jnp.float32)
        qpos = qpos.at[qadr].add(OPEN_LOOP_JITTER * jax.random.normal(key, qadr.shape))
        data = mjx.forward(mx, mjx.make_data(mx).replace(qpos=qpos))

        def tick(data, k):
            phase = 2 * jnp.pi * OPEN_LOOP_HZ * k * settings.control_dt
            ctrl = data.ctrl.at[act].set(stand + OPEN_LOOP_AMPLITUDE * jnp.sin(phase))
            data, _ = jax.lax.scan(
                lambda d, _: (mjx.step(mx, d), None),
                data.replace(ctrl=ctrl),
                None,
                settings.substeps,
                unroll=settings.unroll,
            )
            return data, data.xpos[robot.root_body]

        return jax.lax.scan(tick, data, jnp.arange(settings.n_ticks))[1]

    return run


@functools.cache
def compile_rollout(
    n_legs: int,
    settings: rl.Settings,
    batch: int,
    precision: str | None = None,
    options: tuple[tuple[str, object], ...] = (),
    stage: str = "closed-loop",
) -> Compiled:
    """Lower and compile the batched closed loop (cached per process, so tests share it).

    precision: matmul precision while tracing; options: XLA compile options (name, value);
    stage: "closed-loop", or "physics" (:func:`physics_rollout`). Thread-safe for distinct
    arguments: XLA compiles without the GIL, so ``compile_ahead`` runs several at once.
    """
    robot = cpu_peer.load_robot(n_legs)
    if stage == "study":
        fn = study_compile.program(robot, settings)
    else:
        make = rl.make_rollout if stage == "closed-loop" else physics_rollout
        fn = jax.jit(jax.vmap(make(robot, settings)))
    t0 = time.perf_counter()
    with jax.default_matmul_precision(precision) if precision else contextlib.nullcontext():
        lowered = fn.lower(*call_args(robot, batch, stage, device=False))
    t1 = time.perf_counter()
    hits0, miss0 = _CACHE_EVENTS.values()
    compiled = lowered.compile(compiler_options=dict(options)) if options else lowered.compile()
    t2 = time.perf_counter()
    hits1, miss1 = _CACHE_EVENTS.values()
    _COMPILED.add((n_legs, settings, batch, precision, options, stage))
    return Compiled(
        fn=compiled,
        lower_s=t1 - t0,
        compile_s=t2 - t1,
        cache_hits=hits1 - hits0,
        cache_misses=miss1 - miss0,
        program_mb=_program_mb(compiled),
    )


def fit_row(n_legs: int, batch: int, settings: rl.Settings, options=()) -> dict:
    """Compile (do not run) ``batch`` trials of the study program (closed loop + metrics,
    :func:`mjx_legs.study.compile.program`) under ``settings``; XLA's peak memory estimate of the
    program against the device's memory limit (``bytes_limit``; None on CPU)."""
    c = compile_rollout(n_legs, settings, batch, None, options, "study")
    limit = (jax.devices()[0].memory_stats() or {}).get("bytes_limit")
    row = dict(legs=n_legs, batch=batch, seconds=settings.seconds, program_mb=c.program_mb)
    row.update(compile_s=c.compile_s, device_limit_mb=limit / MB if limit else None)
    if limit and c.program_mb is not None:
        row.update(fits=c.program_mb <= limit / MB, mb_per_trial=c.program_mb / batch)
    return row


def compile_ahead(jobs: list[tuple], workers: int, on_done=None) -> dict:
    """Start compiling every ``compile_rollout(*job)`` on ``workers`` threads, in ``jobs``
    order; returns {job: future}, and calls ``on_done(job, Compiled or exception)`` from the
    compiling thread as each one finishes.

    Rows wait only for their own program, so timing starts as soon as the first program is
    ready and a run cut short still reports every program that compiled. Tracing holds the
    GIL, so lowerings take turns; XLA compilations overlap. Each row's ``compile_s`` is
    measured while others compile (cache events are counted globally, so per-row cache hits
    are only exact with one worker). Failures are left for the row.
    """

    def one(job):
        try:
            c = compile_rollout(*job)
        except Exception as e:  # the row reports it (out of memory) or raises it again
            c = e
        if on_done:
            on_done(job, c)
        return c

    pool = concurrent.futures.ThreadPoolExecutor(max(1, workers), thread_name_prefix="compile")
    futures = {job: pool.submit(one, job) for job in dict.fromkeys(jobs)}
    pool.shutdown(wait=False)  # the threads finish their queue; nothing new is submitted
    return futures


def _compiled_keys() -> set[tuple]:
    """(legs, settings, batch, precision, options, stage) of the programs compiled so far."""
    return set(_COMPILED)


def _program_mb(compiled: jax.stages.Compiled) -> float | None:
    try:
        ma = compiled.memory_analysis()
    except Exception:  # not every backend implements it
        return None
    if ma is None:
        return None
    peak = getattr(ma, "peak_memory_in_bytes", 0)
    if not peak:
        peak = (
            ma.argument_size_in_bytes
            + ma.output_size_in_bytes
            + ma.temp_size_in_bytes
            - ma.alias_size_in_bytes
        )
    return peak / MB


def time_calls(call, min_s: float = MIN_TIMED_S, max_reps: int = MAX_TIMED_REPS):
    """``call()`` once to warm up, then repeatedly until ``min_s`` of wall time is timed.

    Returns (first call [s], timed calls [s], process CPU s / wall s over the timed calls).
    """
    t0 = time.perf_counter()
    jax.block_until_ready(call())
    first = time.perf_counter() - t0
    times: list[float] = []
    c0 = time.process_time()
    while not times or (sum(times) < min_s and len(times) < max_reps):
        t0 = time.perf_counter()
        jax.block_until_ready(call())
        times.append(time.perf_counter() - t0)
    return first, times, (time.process_time() - c0) / sum(times)


def bench_mjx(
    n_legs: int,
    settings: rl.Settings,
    batch: int,
    min_s: float,
    precision: str | None = None,
    options: tuple[tuple[str, object], ...] = (),
    variant: str = "base",
    stage: str = "closed-loop",
) -> dict:
    """One MJX row: compile (or take the program compiled ahead), then time ``batch`` trials."""
    row: dict = dict(engine="mjx", variant=variant, legs=n_legs, batch=batch, status="ok")
    try:
        c = compile_rollout(n_legs, settings, batch, precision, options, stage)
        args = call_args(cpu_peer.load_robot(n_legs), batch, stage)
        first, times, cores = time_calls(lambda: c.fn(*args), min_s)
    except Exception as e:  # XLA raises its runtime error type for memory exhaustion
        if not _is_oom(e):
            raise
        row.update(status="oom", error=str(e).splitlines()[0][:200])
    finally:
        args = None  # free the batch's buffers before the next row
    if row["status"] != "ok":
        gc.collect()
        return row
    wall = statistics.median(times)
    steps = settings.n_ticks * settings.substeps
    peak, source = _peak_memory_mb()
    row.update(
        substeps=settings.substeps,
        lower_s=c.lower_s,
        compile_s=c.compile_s,
        cache_hits=c.cache_hits,
        cache_misses=c.cache_misses,
        first_call_s=first,
        wall_s=wall,
        reps=len(times),
        cores_used=cores,
        physics_steps=steps,
        steps_per_s=steps * batch / wall,
        sim_s_per_s=batch * settings.n_ticks * settings.control_dt / wall,
        leg_steps_per_s=steps * batch * n_legs / wall,
        program_mb=c.program_mb,
        peak_mb=peak,
        mem_source=source,
        load_1min=round(os.getloadavg()[0], 2),
    )
    return row


# ------------------------------------------------------------------------------------------
# Peer and agreement
# ------------------------------------------------------------------------------------------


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
    peak, source = _peak_memory_mb(device=False)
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


# ------------------------------------------------------------------------------------------
# Sweep
# ------------------------------------------------------------------------------------------


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def batch_plan(spec: list[str] | None, robots: list[int], max_batch: int, factor: int):
    """{legs: batch sizes}: ``--batches 1,32`` for every robot, ``--batches 20=1,64`` for one.

    Without a list for a robot: 1, factor, factor^2, ... up to ``max_batch``.
    """
    if factor < 2:
        raise ValueError(f"--batch-factor must be >= 2, got {factor}")
    auto = [factor**i for i in range(int(math.log(max_batch, factor) + 1e-9) + 1)]
    common = [_ints(s) for s in spec or [] if "=" not in s]
    plan = {n: common[-1] if common else auto for n in robots}
    for s in spec or []:
        if "=" in s:
            legs, sizes = s.split("=", 1)
            if int(legs) in plan:
                plan[int(legs)] = _ints(sizes)
    return {n: sorted(set(b)) for n, b in plan.items()}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="4,6,8,20", help="leg counts, e.g. 4,6,8,20")
    ap.add_argument(
        "--batches",
        action="append",
        help="batch sizes for all robots (1,32,256) or one robot (20=1,64,512); repeatable. "
        "Default: 1, x factor, ... up to --max-batch or the first out-of-memory error",
    )
    ap.add_argument("--max-batch", type=int, help="ceiling of the automatic batch sweep")
    ap.add_argument("--batch-factor", type=int, default=2, help="growth of the automatic sweep")
    ap.add_argument("--seconds", type=float, default=DEFAULT_SECONDS, help="simulated s per trial")
    d = rl.Settings()
    ap.add_argument("--substeps", type=int, default=d.substeps)
    ap.add_argument("--solver-iterations", type=int, default=d.solver_iterations)
    ap.add_argument("--ls-iterations", type=int, default=d.ls_iterations)
    ap.add_argument("--record-every", type=int, default=d.record_every)
    ap.add_argument("--min-time", type=float, default=MIN_TIMED_S, help="timed s per row")
    ap.add_argument("--peer", action="store_true", help="also run the C-engine peer")
    ap.add_argument("--peer-threads", default="1,all", help="worker counts, 'all' = host cores")
    ap.add_argument(
        "--peer-workers",
        default=",".join(PEER_WORKERS),
        help="peer worker kinds: threads (one process, shares the GIL), processes (one each); "
        "1 worker runs as threads only",
    )
    ap.add_argument(
        "--peer-trials-per-thread", type=int, default=PEER_TRIALS_PER_THREAD, help="peer batch"
    )
    ap.add_argument("--no-check", action="store_true", help="skip the peer/MJX agreement check")
    ap.add_argument(
        "--budget-s",
        type=float,
        help="after this wall s, skip MJX rows whose program is not compiled yet (a compiled "
        "row costs only its timing, so it still runs)",
    )
    ap.add_argument("--cache", help="persistent compilation cache directory (off by default)")
    ap.add_argument(
        "--matmul-precision",
        help="jax_default_matmul_precision (e.g. highest: no TF32 on GPU); default: JAX's",
    )
    ap.add_argument(
        "--variant",
        action="append",
        type=parse_variant,
        default=[],
        help="an extra program to time, NAME:key=value,... (Settings fields, matmul_precision, "
        "deterministic=off, xla_* compile options), e.g. sub4:substeps=4; repeatable",
    )
    ap.add_argument(
        "--variant-batches",
        help="batch per robot for the variants, e.g. 6=4096,20=4096 (default: the robot's "
        "largest batch); robots not named get no variant rows when this is given",
    )
    ap.add_argument(
        "--fit",
        help="compile only, at --fit-seconds: does this batch fit in device memory? "
        "e.g. 20=16384 (XLA's peak estimate of the program against the device's limit)",
    )
    ap.add_argument("--fit-seconds", type=float, default=rl.Settings.seconds)
    ap.add_argument(
        "--compile-workers",
        type=int,
        default=1,
        help="compile every program ahead on this many threads, rows timed as their program "
        "is ready (1: compile row by row)",
    )
    ap.add_argument(
        "--compile-first",
        action="store_true",
        help="with --compile-workers: wait until every program has compiled before timing",
    )
    ap.add_argument(
        "--no-deterministic",
        action="store_true",
        help="GPU: compile without xla_gpu_deterministic_ops (studies run with it)",
    )
    ap.add_argument(
        "--out", default="results/bench.json", help="JSON path (CSV and Markdown tables beside it)"
    )
    args = ap.parse_args(argv)
    bad = sorted(set(args.peer_workers.split(",")) - set(PEER_WORKERS))
    if bad:
        ap.error(f"--peer-workers {args.peer_workers!r}: {bad} not among {list(PEER_WORKERS)}")
    return args


def settings_of(args: argparse.Namespace) -> rl.Settings:
    return rl.Settings(
        seconds=args.seconds,
        substeps=args.substeps,
        record_every=args.record_every,
        solver_iterations=args.solver_iterations,
        ls_iterations=args.ls_iterations,
    )


def configure_cache(directory: str | None) -> None:
    """Persistent compilation cache at ``directory``, or none (also overriding the env var)."""
    if directory:
        jax.config.update("jax_compilation_cache_dir", directory)
        jax.config.update("jax_enable_compilation_cache", True)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    else:
        jax.config.update("jax_enable_compilation_cache", False)


def variant_plan(spec: str | None, plan: dict[int, list[int]]) -> dict[int, int]:
    """{legs: batch} of the variant rows: ``6=4096,20=4096``, or each robot's largest batch."""
    if not spec:
        return {n: max(b) for n, b in plan.items()}
    out = {}
    for item in spec.split(","):
        legs, eq, batch = item.partition("=")
        if not eq:
            raise ValueError(f"--variant-batches {spec!r}: expected LEGS=BATCH[,LEGS=BATCH]")
        out[int(legs)] = int(batch)
    return {n: b for n, b in out.items() if n in plan}


def run_benchmark(args: argparse.Namespace) -> dict:
    """Run the sweep described by ``args``; write JSON + CSV after every row; print the table."""
    t_start = time.perf_counter()
    settings = settings_of(args)
    robots = _ints(args.robots)
    env = environment()
    gpu = env["platform"] != "cpu"
    max_batch = args.max_batch or DEFAULT_MAX_BATCH["gpu" if gpu else "cpu"]
    plan = batch_plan(args.batches, robots, max_batch, args.batch_factor)
    variants: list[Variant] = list(args.variant)
    vplan = variant_plan(args.variant_batches, plan) if variants else {}
    base_opts = base_options(env["platform"], not args.no_deterministic)
    env["base_options"] = dict(base_opts)
    env["compile_workers"] = args.compile_workers
    cores = cpu_peer.host_cores()
    threads = sorted({cores if t == "all" else int(t) for t in args.peer_threads.split(",")})
    kinds = args.peer_workers.split(",")
    result = dict(
        env=env,
        settings=dataclasses.asdict(settings) | dict(n_ticks=settings.n_ticks),
        args=vars(args),
        variants=[dataclasses.asdict(v) for v in variants],
        mjx=[],
        peer=[],
        ratio=[],
        agreement=[],
    )
    _print_header(env, settings, plan)
    out = pathlib.Path(args.out)

    fits = variant_plan(args.fit, {n: [0] for n in robots}) if args.fit else {}  # {legs: batch}
    fit_settings = dataclasses.replace(settings, seconds=args.fit_seconds)

    def fit_job(n_legs, batch):
        return (n_legs, fit_settings, batch, None, base_opts, "study")

    def job(n_legs, batch, v: Variant = BASE):
        return (n_legs, v.apply(settings), batch, v.precision, base_opts + v.options, v.stage)

    lock = threading.Lock()  # compile threads and the main thread both write the files

    def save():
        with lock:
            _write(out, result)

    futures: dict = {}
    if env["compile_workers"] > 1:
        labels = {job(n, b): ("base", n, b) for n in robots for b in plan[n]}
        for v in variants:
            labels |= {job(n, vplan[n], v): (v.name, n, vplan[n]) for n in robots if n in vplan}
        if args.peer and not args.no_check:
            labels |= {job(n, 1): ("base", n, 1) for n in robots}
        labels |= {fit_job(n, b): ("fit", n, b) for n, b in fits.items()}
        result["compiled"] = []

        def compiled(j, c):
            name, n, b = labels[j]
            entry = dict(program=name, legs=n, batch=b, done_at_s=time.perf_counter() - t_start)
            if isinstance(c, Exception):
                entry.update(error=str(c).splitlines()[0][:200])
            else:
                entry.update(lower_s=c.lower_s, compile_s=c.compile_s, program_mb=c.program_mb)
            with lock:
                result["compiled"].append(entry)
            print(f"  compiled {name} {n} legs x {b} in {entry.get('compile_s', 0):.0f} s "
                  f"(at {entry['done_at_s']:.0f} s)")  # fmt: skip
            save()

        futures = compile_ahead(list(labels), env["compile_workers"], compiled)
        if args.compile_first:
            concurrent.futures.wait(futures.values())

    def all_compiled() -> None:
        if futures:
            concurrent.futures.wait(futures.values())
            result["precompile_s"] = max(e["done_at_s"] for e in result["compiled"])
            print(f"compiled {len(futures)} programs on {env['compile_workers']} threads "
                  f"in {result['precompile_s']:.0f} s")  # fmt: skip

    def over_budget() -> bool:
        return bool(args.budget_s) and time.perf_counter() - t_start > args.budget_s

    def mjx_row(n_legs, batch, v: Variant = BASE) -> dict:
        j = job(n_legs, batch, v)
        if over_budget() and not (j in futures and futures[j].done()):
            return dict(engine="mjx", variant=v.name, legs=n_legs, batch=batch,
                        status="skipped (budget)")  # fmt: skip
        if j in futures:
            futures[j].result()  # its program, compiled ahead (an error is the row's own)
        _, s, b, precision, options, stage = j
        return bench_mjx(n_legs, s, b, args.min_time, precision, options, v.name, stage)

    # MJX rows first (each as soon as its program is ready), then the peer and the agreement
    # check once nothing compiles any more: the peer uses every core of the host.
    for n_legs in robots:
        for batch in plan[n_legs]:
            row = mjx_row(n_legs, batch)
            result["mjx"].append(row)
            _print_row(row)
            save()
            if row["status"] == "oom":
                break  # larger batches will not fit either
        for v in variants:
            if n_legs in vplan:
                row = mjx_row(n_legs, vplan[n_legs], v)
                result["mjx"].append(row)
                _print_row(row)
                save()
    all_compiled()
    save()
    for n_legs in robots if args.peer else ():
        for th in threads:
            trials = th * args.peer_trials_per_thread
            for kind in kinds if th > 1 else ["threads"]:
                row = bench_peer(n_legs, settings, th, trials, args.min_time, kind)
                result["peer"].append(row)
                _print_row(row)
        result["ratio"].append(_ratio(n_legs, result))
        if args.no_check:
            pass
        elif over_budget() and job(n_legs, 1) not in _compiled_keys():
            print(f"  agreement {n_legs} legs: skipped (budget; batch 1 not compiled)")
        else:
            for row in agreement(n_legs, settings, options=base_opts):
                result["agreement"].append(row)
                _print_agreement(row)
        save()
    for n_legs, batch in fits.items():
        row = fit_row(n_legs, batch, fit_settings, base_opts)
        result.setdefault("fit", []).append(row)
        print(f"  fit {n_legs} legs x {batch} trials x {fit_settings.seconds} s: {row}")
    result["total_s"] = time.perf_counter() - t_start
    _write(out, result)
    print_table(result)
    print(f"wrote {out} (+ .csv, .md) in {result['total_s']:.0f} s")
    return result


def _ratio(n_legs: int, result: dict) -> dict:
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


def _with_speedups(result: dict) -> None:
    """Add ``speedup_vs_b1`` (base rows, against batch 1) and, for variant rows, the ratios to
    the base row of the same robot and batch: ``sim_vs_base`` (simulated s per wall s, which
    stays comparable when substeps change) and ``compile_vs_base``."""
    ok = [r for r in result["mjx"] if r["status"] == "ok"]
    base = {(r["legs"], r["batch"]): r for r in ok if r.get("variant", "base") == "base"}
    for r in ok:
        b1 = base.get((r["legs"], 1))
        if r.get("variant", "base") == "base" and b1:
            r["speedup_vs_b1"] = r["steps_per_s"] / b1["steps_per_s"]
        ref = base.get((r["legs"], r["batch"]))
        if r.get("variant", "base") != "base" and ref:
            r["sim_vs_base"] = r["sim_s_per_s"] / ref["sim_s_per_s"]
            r["compile_vs_base"] = r["compile_s"] / ref["compile_s"]


def _write(out: pathlib.Path, result: dict) -> None:
    _with_speedups(result)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, default=_json_default))
    rows = result["mjx"] + result["peer"]
    fields: list[str] = []
    for r in rows:
        fields += [k for k in r if k not in fields]
    with out.with_suffix(".csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    out.with_suffix(".md").write_text(markdown(result))


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


# ------------------------------------------------------------------------------------------
# Printing
# ------------------------------------------------------------------------------------------


def _print_header(env: dict, settings: rl.Settings, plan: dict) -> None:
    print(
        f"device: {env['device_kind']} ({env['platform']}, {env['n_devices']} device(s)) | "
        f"jax {env['jax']} jaxlib {env['jaxlib']} | mujoco {env['mujoco']} mjx "
        f"{env['mujoco_mjx']} | python {env['python']}"
    )
    print(
        f"host: {env['cpu_model']}, {env['cpu_count']} CPUs ({env['host_cores']} usable), "
        f"load {env['load_avg_1min']} | compilation cache: {env['compilation_cache'] or 'off'} "
        f"| matmul precision: {env['matmul_precision'] or 'default'}"
    )
    print(
        f"settings: {settings.seconds} s = {settings.n_ticks} ticks x {settings.substeps} "
        f"substeps (dt {settings.timestep * 1e3:.3f} ms), solver {settings.solver_iterations}/"
        f"{settings.ls_iterations} iterations, record every {settings.record_every} tick(s)"
    )
    print("batches:", "; ".join(f"{n} legs: {','.join(map(str, b))}" for n, b in plan.items()))
    sys.stdout.flush()


def _print_row(r: dict) -> None:
    tag = f" [{r['variant']}]" if r.get("variant", "base") != "base" else ""
    if r["status"] != "ok":
        print(f"  {r['engine']:6s} {r['legs']:2d} legs batch {r['batch']:6d}{tag}: {r['status']}")
    elif r["engine"] == "mjx":
        print(
            f"  mjx    {r['legs']:2d} legs batch {r['batch']:6d}{tag}: compile {r['lower_s']:.1f}+"
            f"{r['compile_s']:.1f} s, {r['steps_per_s']:.3g} steps/s, "
            f"{r['sim_s_per_s']:.3g} sim-s/s"
        )
    else:
        print(
            f"  c-peer {r['legs']:2d} legs {r['threads']:3d} {r.get('workers', 'threads')} x "
            f"{r['batch']} trials: "
            f"{r['steps_per_s']:.3g} steps/s, {r['sim_s_per_s']:.3g} sim-s/s, "
            f"{r['cores_used']:.2f} cores used"
        )
    sys.stdout.flush()


def _print_agreement(r: dict) -> None:
    devs = ", ".join(f"{n} {r[f'{n}_dev']:.1e}" for n in COMPARED)
    print(
        f"  agreement {r['legs']} legs {r['mode']}: max |mjx - peer| over {r['ticks']} ticks: "
        f"{devs}; within tolerance for {r['agree_ticks']}/{r['horizon_ticks']} ticks"
    )


def _fmt(x, spec: str) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return format(x, spec)


MJX_COLUMNS = (
    ("variant", "variant", "s"),
    ("legs", "legs", "d"),
    ("batch", "batch", "d"),
    ("compile s", "compile_s", ".1f"),
    ("lower s", "lower_s", ".1f"),
    ("cache hit", "cache_hits", "d"),
    ("steps/s", "steps_per_s", ".3g"),
    ("sim-s/s", "sim_s_per_s", ".3g"),
    ("x batch 1", "speedup_vs_b1", ".2f"),
    ("sim vs base", "sim_vs_base", ".2f"),
    ("compile vs base", "compile_vs_base", ".2f"),
    ("leg-steps/s", "leg_steps_per_s", ".3g"),
    ("program MB", "program_mb", ".1f"),
    ("peak MB", "peak_mb", ".0f"),
    ("cores used", "cores_used", ".2f"),
    ("load", "load_1min", ".1f"),
    ("status", "status", "s"),
)
PEER_COLUMNS = (
    ("legs", "legs", "d"),
    ("workers", "threads", "d"),
    ("kind", "workers", "s"),
    ("trials", "batch", "d"),
    ("cores used", "cores_used", ".2f"),
    ("steps/s", "steps_per_s", ".3g"),
    ("sim-s/s", "sim_s_per_s", ".3g"),
    ("leg-steps/s", "leg_steps_per_s", ".3g"),
    ("load", "load_1min", ".1f"),
)
RATIO_COLUMNS = (
    ("legs", "legs", "d"),
    ("mjx batch", "mjx_batch", "d"),
    ("mjx steps/s", "mjx_steps_per_s", ".3g"),
    ("peer workers", "peer_threads", "d"),
    ("peer kind", "peer_workers", "s"),
    ("peer steps/s", "peer_steps_per_s", ".3g"),
    ("mjx/peer", "ratio", ".2f"),
    ("mjx/peer 1 thread", "ratio_vs_1_thread", ".2f"),
)
AGREEMENT_COLUMNS = (
    (("legs", "legs", "d"), ("mode", "mode", "s"), ("ticks", "ticks", "d"))
    + tuple((n, f"{n}_dev", ".1e") for n in COMPARED)
    + (("agree ticks", "agree_ticks", "d"), ("of", "horizon_ticks", "d"))
)


def tables(result: dict) -> list[tuple[str, tuple, list[dict]]]:
    """(title, columns, rows) of every summary table of ``result``."""
    env = result["env"]
    out = [
        (f"MJX closed loop on {env['device_kind']} ({env['platform']})", MJX_COLUMNS, result["mjx"])
    ]
    if result["peer"]:
        out.append(
            (f"C-engine peer on the host ({env['host_cores']} cores)", PEER_COLUMNS, result["peer"])
        )
        out.append(("MJX at its largest batch / peer", RATIO_COLUMNS, result["ratio"]))
    if result["agreement"]:
        tol = ", ".join(f"{k} {v:g}" for k, v in AGREEMENT_ATOL.items())
        title = f"max |MJX - peer| over the first ticks, noise off (tolerance: {tol})"
        out.append((title, AGREEMENT_COLUMNS, result["agreement"]))
    return out


def print_table(result: dict) -> None:
    """The summary tables: MJX rows, peer rows, ratios, agreement."""
    for title, cols, rows in tables(result):
        print(f"\n== {title} ==")
        cells = [[h for h, _, _ in cols]] + [[_fmt(r.get(k), f) for _, k, f in cols] for r in rows]
        widths = [max(len(c[i]) for c in cells) for i in range(len(cols))]
        for j, line in enumerate(cells):
            print("  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)))
            if j == 0:
                print("  ".join("-" * w for w in widths))


def markdown(result: dict) -> str:
    """The summary tables as Markdown, with the run's environment: paste-ready."""
    env = result["env"]
    st = result["settings"]
    lines = [
        f"Device {env['device_kind']} ({env['platform']}); host {env['cpu_model']}, "
        f"{env['host_cores']} cores; jax {env['jax']}, mujoco {env['mujoco']}, mujoco-mjx "
        f"{env['mujoco_mjx']}, Python {env['python']}; {env['time']}. Settings: {st['seconds']} s "
        f"({st['n_ticks']} ticks) x {st['substeps']} substeps, solver {st['solver_iterations']}/"
        f"{st['ls_iterations']}, record every {st['record_every']}; matmul precision "
        f"{env['matmul_precision'] or 'default'}.",
    ]
    for title, cols, rows in tables(result):
        lines += ["", f"**{title}**", ""]
        lines.append("| " + " | ".join(h for h, _, _ in cols) + " |")
        lines.append("|" + "---:|" * len(cols))
        lines += ["| " + " | ".join(_fmt(r.get(k), f) for _, k, f in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    configure_cache(args.cache)
    if args.matmul_precision:
        jax.config.update("jax_default_matmul_precision", args.matmul_precision)
    return run_benchmark(args)


if __name__ == "__main__":
    main()
