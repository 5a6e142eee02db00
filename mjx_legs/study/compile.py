"""The study program: one trial function batched over trials, compiled once per robot and tile.

:func:`program` is ``jax.jit(jax.vmap(trial))`` with ``trial(params, seed, index)`` = the key
of trial ``index`` of a study with seed ``seed`` (:func:`mjx_legs.study.provenance.trial_key`),
then :func:`mjx_legs.core.trial.make_trial`'s rollout and metrics, all in one XLA program.
Learner modes, rates, noise, amputation patterns and friction are traced, so one program runs
every group. :func:`compile_program` compiles it for one tile on each device ("device"
placement) or over a 1-D ``"trials"`` mesh ("spmd"); executables are kept in this process and
in :mod:`mjx_legs.study.executables`. :func:`run_trials` runs the rows of a chunk, tile by tile.
An engine without study executables (the C engine: ``Engine.study_program`` false,
:mod:`mjx_legs.core.engines`) runs a chunk's rows through its own ``run_trials`` instead, the
metrics computed on the host (:func:`run_trials_engine`): the same chunk arrays.

GPU determinism: :func:`request_deterministic_gpu` asks XLA for run-to-run deterministic
kernels (``DETERMINISTIC_FLAG``) through ``XLA_FLAGS``, which XLA reads when its first backend
starts; whether one has started is asked of JAX's private ``jax._src.xla_bridge``, in
:func:`_backends_started` only.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import os
import threading
from collections.abc import Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from mjx_legs.core import engines, robots
from mjx_legs.core import loop as lp
from mjx_legs.core.trial import make_trial
from mjx_legs.study import executables, provenance, store
from mjx_legs.study.plan import Plan
from mjx_legs.study.table import TrialTable

# Run-to-run deterministic GPU kernels (no atomics in scatter/reduce): without them the same
# executable on the same inputs can give different bits on a second run (BENCHMARKS.md).
DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"
PLACEMENTS = ("device", "spmd")


def _backends_started() -> bool:
    """Whether a JAX backend (hence XLA, with its flags) has started in this process.

    The one use of JAX's private API in mjx_legs: public JAX has no way to ask this without
    starting a backend."""
    from jax._src import xla_bridge

    return xla_bridge.backends_are_initialized()


def request_deterministic_gpu() -> bool:
    """Add DETERMINISTIC_FLAG to XLA_FLAGS if no backend has started yet; True if it applies.

    XLA reads its flags when the first backend starts, so this must run before anything
    touches a device (run_study calls it first thing). Harmless on CPU.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if DETERMINISTIC_FLAG in flags.split():
        return True
    if _backends_started():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {DETERMINISTIC_FLAG}".strip()
    return True


# --- The program ------------------------------------------------------------------------------


@functools.cache
def program(robot: robots.Robot | robots.RobotSet, settings: lp.Settings):
    """``jit(vmap(trial))``: (TrialParams (n,), seed (n,), index (n,)) -> (metrics, Record).

    seed and index of each trial are its study's seed and its index in that study (the
    TrialTable's ``seed`` and ``trial``): its key does not depend on what else runs beside it.
    """
    trial = make_trial(robot, settings)  # model on this process's first local device

    def keyed(params: lp.TrialParams, seed, index):
        return trial(params, provenance.trial_key(seed, index))

    return jax.jit(jax.vmap(keyed))


_COMPILED: dict[tuple, object] = {}  # compiled executables, reused by later studies
# One lowering at a time. Lowering (tracing) holds the GIL, so robots compiling ahead on
# threads would lower interleaved and each finish only when all had (BENCHMARKS.md). In turn,
# each program starts its XLA compilation (which runs without the GIL) as soon as it is
# lowered, and the first robot runs sooner.
_LOWERING = threading.Lock()
# How each executable of _COMPILED was made: "store" (loaded by study.executables) or
# "compiled" (traced, lowered and compiled by XLA, possibly from JAX's persistent cache).
_SOURCE: dict[tuple, str] = {}
# Keys of _COMPILED whose compile JAX's persistent cache served: such an executable runs, but
# serializes without its host functions on CPU (mjx_legs.study.executables).
_CACHE_SERVED: set[tuple] = set()


def _args(table: TrialTable, rows: np.ndarray):
    """The program's inputs for the rows ``rows`` of ``table``: (params, seed, index) (n,)."""
    seed, index = table.seed[rows].astype(np.uint32), table.trial[rows].astype(np.uint32)
    return table.params(rows), seed, index


def _targets(devices, placement) -> list[tuple[tuple[int, ...], object]]:
    """[(device ids, where its inputs go: a device or a sharding)] of a program's executables."""
    if placement == "spmd":
        return [(tuple(d.id for d in devices), _spmd_sharding(devices))]
    return [((d.id,), d) for d in devices]


def _program_keys(robot, settings, tile, devices, placement) -> list[tuple]:
    return [(robot, settings, tile, placement, ids) for ids, _ in _targets(devices, placement)]


def _store_name(robot, settings, tile, placement, ids, args, device) -> str:
    """The executables-store key of one executable (mjx_legs.study.executables)."""
    leaves, tree = jax.tree.flatten(args)
    fields = dict(
        model=robot.model_hash,
        settings=dataclasses.asdict(settings),
        tile=tile,
        placement=placement,
        device_ids=list(ids),
        inputs=[str(tree)] + [f"{np.shape(x)} {np.asarray(x).dtype}" for x in leaves],
    )
    return executables.key(fields, device)


def compile_program(robot, settings, table, tile, devices, placement) -> list:
    """Compiled executables: one per device ("device") or one over all devices ("spmd").

    Each comes from this process's memory, else from the executables store (no tracing,
    mjx_legs.study.executables), else it is lowered here and compiled; per-device executables
    compile in parallel threads (XLA releases the GIL), and JAX's persistent compilation cache,
    when enabled, serves devices after the first. Programs compiled here go into the store
    (not those JAX's persistent cache served: :mod:`mjx_legs.study.executables`).
    """
    index = np.zeros(tile * (len(devices) if placement == "spmd" else 1), np.int64)
    args = _args(table, index)
    by_id = {d.id: d for d in devices}
    targets = _targets(devices, placement)
    keys = _program_keys(robot, settings, tile, devices, placement)
    names = {}
    for key, (ids, _) in zip(keys, targets, strict=True):
        if key not in _COMPILED:
            names[key] = _store_name(robot, settings, tile, placement, ids, args, by_id[ids[0]])
            exe = executables.load(names[key], [by_id[i] for i in ids])
            if exe is not None:
                _COMPILED[key], _SOURCE[key] = exe, "store"
    # Lower in this thread (the trace is shared), compile the missing ones in parallel.
    lowered = {}
    with _LOWERING:
        for key, (_, where) in zip(keys, targets, strict=True):
            if key not in _COMPILED:
                lowered[key] = program(robot, settings).lower(*_place(args, where))
    workers = max(1, min(len(lowered), os.cpu_count() or 1))
    with concurrent.futures.ThreadPoolExecutor(workers) as pool:
        stored_as = [names[k] for k in lowered]
        compiled = list(pool.map(executables.compile_and_store, lowered.values(), stored_as))
    for key, (exe, served) in zip(lowered, compiled, strict=True):
        _COMPILED[key], _SOURCE[key] = exe, "compiled"
        if served:
            _CACHE_SERVED.add(key)
    return [_COMPILED[k] for k in keys]


def compiled_here(robot, settings, tile, devices, placement) -> bool:
    """Whether XLA compiled every executable of the program in this process: neither loaded
    from the store nor served by JAX's persistent cache. Only such executables serialize
    whole on CPU (mjx_legs.study.executables)."""
    keys = _program_keys(robot, settings, tile, devices, placement)
    return all(_SOURCE.get(k) == "compiled" and k not in _CACHE_SERVED for k in keys)


def program_source(robot, settings, tile, devices, placement) -> str:
    """How this process got the program's executables: "store", "compiled" or "unknown";
    several kinds joined by "+" (devices served differently)."""
    keys = _program_keys(robot, settings, tile, devices, placement)
    return "+".join(sorted({_SOURCE.get(k, "unknown") for k in keys}))


def _spmd_sharding(devices):
    """Inputs split along trials over a 1-D "trials" mesh of ``devices``."""
    return NamedSharding(Mesh(np.array(devices), ("trials",)), P("trials"))


def _place(args, where):
    """Put (params, seed, index) on a device, or shard them along trials (a NamedSharding)."""
    return jax.device_put(args, where)


def run_trials(
    executables: list,
    table: TrialTable,
    index: np.ndarray,
    plan: Plan,
    devices: Sequence,
    placement: str = "device",
    series: np.ndarray | None = None,
    series_every: int = 1,
) -> dict[str, np.ndarray]:
    """Run the rows ``index`` of ``table`` and return one chunk's arrays.

    Returns ``trial`` (n,) (= ``index``), ``m.<metric>`` (n, ...) and, for the rows of
    ``index`` that are in ``series``, ``series_trial`` (s,) and ``s.<field>`` (s,
    T // series_every, ...).
    """
    parts = []
    for call in plan.calls(index):
        parts += _dispatch(executables, table, call, devices, placement)
    out = {"trial": index.astype(np.int64)}
    names = parts[0][1].keys()
    for name in names:
        out[f"m.{name}"] = np.concatenate([np.asarray(m[name])[keep] for keep, m, _, _ in parts])
    out.update(_series(parts, np.zeros(0, np.int64) if series is None else series, series_every))
    return out


def run_trials_engine(
    engine: engines.Engine,
    robot,
    settings: lp.Settings,
    table: TrialTable,
    index: np.ndarray,
    series: np.ndarray | None = None,
    series_every: int = 1,
    **options,
) -> dict[str, np.ndarray]:
    """:func:`run_trials` through ``engine.run_trials`` (:mod:`mjx_legs.core.engines`) and the
    metrics on the host: the same rows, keys and metrics, the same chunk arrays. The path of
    an engine without study executables (``engine.study_program`` false: the C engine);
    ``options`` are the engine's (the C engine's ``workers``)."""
    params, seed, trial = _args(table, index)
    keys = jax.vmap(provenance.trial_key)(seed, trial)
    record = engine.run_trials(robot, settings, params, keys, **options)
    metrics = engines.record_metrics(settings)
    m = jax.device_get(metrics(record, params.disabled, params.amputation_time))
    out = {"trial": index.astype(np.int64)}
    out |= {f"m.{k}": np.asarray(v) for k, v in m.items()}
    pos = np.flatnonzero(np.isin(index, np.zeros(0, np.int64) if series is None else series))
    out["series_trial"] = index[pos].astype(np.int64)
    if pos.size:
        for k in store.SERIES_DIMS:
            out[f"s.{k}"] = np.asarray(getattr(record, k))[pos, ::series_every]
    return out


def _dispatch(executables, table, call, devices, placement):
    """Start every tile of a call, one per device, then fetch the metrics.

    Returns [(real (n,) bool, metrics, trials (n,), record on device)] per tile ("device") or
    for the whole call ("spmd", missing tiles filled with copies of the last one).
    """
    if placement == "spmd":
        call = call + [(call[-1][0], np.zeros_like(call[-1][1]))] * (len(devices) - len(call))
        trials, real = np.concatenate([t for t, _ in call]), np.concatenate([r for _, r in call])
        m, rec = executables[0](*_place(_args(table, trials), _spmd_sharding(devices)))
        return [(real, jax.device_get(m), trials, rec)]
    started = []
    for (trials, real), device, exe in zip(call, devices, executables, strict=False):
        args = _place(_args(table, trials), device)
        started.append((real, exe(*args), trials))
    return [(real, jax.device_get(m), trials, rec) for real, (m, rec), trials in started]


def _series(parts, series, every) -> dict[str, np.ndarray]:
    """Time series of the wanted trials, cut on the device before the transfer."""
    rows, out = [], {}
    for keep, _, trials, rec in parts:
        pos = np.flatnonzero(keep & np.isin(trials, series))
        if pos.size:
            fields = {k: getattr(rec, k) for k in store.SERIES_DIMS}
            rows.append(
                (trials[pos], jax.device_get({k: v[pos, ::every] for k, v in fields.items()}))
            )
    out["series_trial"] = np.concatenate([t for t, _ in rows]) if rows else np.zeros(0, np.int64)
    for k in store.SERIES_DIMS:
        if rows:
            out[f"s.{k}"] = np.concatenate([r[k] for _, r in rows])
    return out
