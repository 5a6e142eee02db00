"""The MJX side of the benchmark: compile the batched program, time its calls, report a row.

:func:`compile_rollout` lowers and compiles ``jax.jit(jax.vmap(...))`` of one (robot, settings,
batch, variant) once per process, timing tracing + lowering and XLA compilation apart and
counting persistent-cache hits (the closed loop is the MJX engine's own program,
:func:`mjx_legs.core.engines.mjx_program`, so that the engine's later calls of that batch reuse
the executable); :func:`compile_ahead` compiles several on threads;
:func:`bench_mjx` times one compiled program (:func:`time_calls`) into a row (columns: the
module docstring of :mod:`benchmarks.bench`); :func:`fit_row` asks XLA whether a batch of the
study program fits in device memory. :func:`environment` records the device, versions, cores
and load of the run.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import functools
import gc
import importlib.metadata
import os
import pathlib
import platform
import resource
import statistics
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from benchmarks.variants import physics_rollout
from mjx_legs.core import cengine, engines, robots
from mjx_legs.core import loop as lp
from mjx_legs.study import compile as study_compile
from mjx_legs.study import provenance

# Timed repeats of a compiled call: at least one, more until MIN_TIMED_S of wall time is
# accumulated (median reported), at most MAX_TIMED_REPS.
MIN_TIMED_S = 1.0
MAX_TIMED_REPS = 10
# XLA's out-of-memory errors carry one of these (GPU: RESOURCE_EXHAUSTED; CPU: allocation).
OOM_MARKERS = ("RESOURCE_EXHAUSTED", "Out of memory", "out of memory", "Resource exhausted")
MB = 1024**2

# --- Persistent compilation cache events (counted per compilation) ---------------------------
_CACHE_EVENTS = {"/jax/compilation_cache/cache_hits": 0, "/jax/compilation_cache/cache_misses": 0}


def _count_cache_event(event: str, **_kwargs) -> None:
    if event in _CACHE_EVENTS:
        _CACHE_EVENTS[event] += 1


jax.monitoring.register_event_listener(_count_cache_event)


# --- Environment ------------------------------------------------------------------------------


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
        host_cores=cengine.host_cores(),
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


def peak_memory_mb(device: bool = True) -> tuple[float, str]:
    """(peak memory [MB], its source): device peak_bytes_in_use, else the process max RSS."""
    stats = (jax.devices()[0].memory_stats() if device else None) or {}
    if "peak_bytes_in_use" in stats:
        return stats["peak_bytes_in_use"] / MB, "device_peak"
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / MB, "process_maxrss"


def _is_oom(e: BaseException) -> bool:
    return any(m in str(e) for m in OOM_MARKERS)


# --- Compiling --------------------------------------------------------------------------------


def batched(tree, batch: int):
    """Stack ``batch`` copies of every leaf: a flat batch of trials, as a sweep builds it."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + jnp.shape(x)), tree)


def trial_keys(batch: int, seed: int = 0) -> jax.Array:
    """(batch,) one PRNG key per trial: those of trials 0..batch-1 of a study with ``seed``."""
    return provenance.trial_keys(seed, np.arange(batch))


@functools.cache
def bench_robot(n_legs: int) -> robots.Robot:
    """The benchmark's robot: the default model of ``n_legs`` legs, for both engines."""
    return robots.load_robot(n_legs)


@dataclasses.dataclass(frozen=True)
class Compiled:
    """A compiled ``jit(vmap(rollout))`` for one (robot, settings, batch) and its compile cost."""

    fn: jax.stages.Compiled
    lower_s: float
    compile_s: float
    cache_hits: int
    cache_misses: int
    program_mb: float | None


_COMPILED: set[tuple] = set()


def call_args(robot, batch: int, stage: str = "closed-loop", device: bool = True) -> tuple:
    """The arguments of a ``batch``-trial call: (params, keys), or for the "study" stage the
    engine's (params, seed, trial index); placed on the default device if ``device``."""
    params = batched(lp.default_params(robot), batch)
    if stage == "study":
        args = (params, np.zeros(batch, np.uint32), np.arange(batch, dtype=np.uint32))
    else:
        args = (params, trial_keys(batch))
    return jax.device_put(args) if device else args


@functools.cache
def compile_rollout(
    n_legs: int,
    settings: lp.Settings,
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
    robot = bench_robot(n_legs)
    if stage == "study":
        fn = study_compile.program(robot, settings)
    elif stage == "closed-loop":  # the MJX engine's own program: engines.get("mjx") runs it
        fn = engines.mjx_program(robot, settings)
    else:
        fn = jax.jit(jax.vmap(physics_rollout(robot, settings)))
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


def fit_row(n_legs: int, batch: int, settings: lp.Settings, options=()) -> dict:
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


def compiled_keys() -> set[tuple]:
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


# --- Timing -----------------------------------------------------------------------------------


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
    settings: lp.Settings,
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
        args = call_args(bench_robot(n_legs), batch, stage)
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
    peak, source = peak_memory_mb()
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
