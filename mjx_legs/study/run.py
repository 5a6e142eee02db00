"""Running a study: one compiled program per robot, chunked, spread over devices, resumable.

``run_study(spec, out_dir)`` runs every trial of a :class:`mjx_legs.study.Study` on each of its
robots and writes ``<out_dir>/<study>-legs<n>.nc`` (see :mod:`mjx_legs.store`).

Execution model
---------------
- **One program per robot.** ``jax.jit(jax.vmap(trial))`` where ``trial`` = rollout + every
  metric of :func:`mjx_legs.metrics.trial_metrics`, all in one XLA program. Learner modes,
  rates, noise, amputation patterns and friction are traced, so one program runs every group.
- **Tiles.** The program is compiled for ONE batch shape, ``tile`` trials on one device. Tiles
  are a fixed partition of the global trial indices (tile k = trials k*tile .. k*tile+tile-1;
  the study's last tile padded by repeating its last trial, the padding dropped), so which
  trials share a batch never depends on the chunk size or the device count.
- **Calls and devices.** A call runs up to one tile per local device. The same single-device
  executable runs on every device ("device" placement, the default), dispatched
  asynchronously so that all devices run at once. ``placement="spmd"`` instead compiles one
  program over a 1-D ``"trials"`` mesh with ``NamedSharding`` inputs; see bit-identity below.
- **Chunks.** ``chunk_size`` trials (a whole number of tiles; default one call, tile x local
  devices) are one resumable unit, written atomically to
  ``<study>-legs<n>.chunks/chunk-00012-<key>.npz``. Chunks only group tiles on the host.
- **Hosts.** Under ``jax.distributed`` chunk i belongs to process ``i % process_count``; each
  process writes its own chunk files into the shared output directory (a file system all
  hosts see), process 0 waits for all of them and assembles the final file, the others wait
  for that file. Each process builds the MJX model on its own first local device (the default of
  ``rollout.make_rollout``).
- **Resume.** Finished chunk files are skipped; a killed sweep loses at most the chunks in
  flight. The key in each chunk's name hashes everything that can change a bit of its results
  (:func:`run_key`): the study as seen by this robot, the model, the code of the result-
  producing modules, chunk size, tile, placement, platform, device kind and versions. A changed
  spec therefore never reuses stale chunks.
- **Compile ahead.** All robots' programs start compiling at once on background threads
  (tracing takes turns on the GIL, XLA compilations overlap), and each robot runs as soon as
  its own program is ready, while the others still compile: a cold study costs about the
  slowest compilation plus the run, not the sum of the compilations.
- **Stored programs.** Each executable is also kept by :mod:`mjx_legs.executables` (when a
  store directory is set: by default beside JAX's persistent compilation cache), so a later
  process loads it instead of tracing, lowering and compiling it again.
- **Keys.** Trial i's JAX key is ``fold_in(key(study seed), i)`` (i = global trial index).
- **Studies together.** ``run_studies`` runs several studies with the same robots and
  settings as one table per robot (rows study by study), so they share tiles, calls and
  chunks (``<a>+<b>-legs<n>.chunks``), and splits the results into one file per study. Each
  trial keeps its study's seed and index, hence its key; only the tiles' composition differs
  from a separate run.

Bit-identity (measured December 2026, jax 0.11.2; tests/test_engine.py checks the CPU rows)
- CPU (2 cores): per-trial results depend on the compiled batch size: batches 2..7 gave bits
  identical to each other, batches 1, 8, 9 and 10 each different ones (last-bit, 1e-7
  differences that chaos then amplifies). Hence one compiled tile, ``MIN_TILE = 2``, the tile
  in the chunk key, and a tile chosen without regard to the device count.
- CPU: the same single-device executable on 1 or 4 (forced host) devices, or in 2
  jax.distributed processes, gives identical bits; so do chunk sizes 2, 4, 6 and resumed runs.
- CPU: an SPMD program (NamedSharding inputs over 2 or 4 devices, 2 trials per device) gave
  bits identical between 2 and 4 devices but different from the 1-device program (up to 1e-6
  after 1 s): hence "device" placement by default.
- GPU (one H100): without deterministic kernels the SAME executable on the same inputs gave
  different bits on a second run (atomics in scatter-adds; speeds differed by up to 0.018 m/s
  after 1 s). With ``--xla_gpu_deterministic_ops=true`` repeated runs were identical, but
  tiles grouped differently (chunk 3 vs 2 under the earlier, unaligned tiling) were not: per
  -trial bits depend on the batch composition there. Hence aligned tiles, and run_study asks
  for deterministic kernels (DETERMINISTIC_FLAG) unless told not to. Their cost, H200, 20
  legs, batch 4096: 1.74x with the dense mass matrix, 4.7x with the sparse one (BENCHMARKS.md).
  A cold and a warm paper study on one H200 gave bit-identical results (8 files). Not yet
  measured on GPU: the aligned tiling's chunk-size invariance.
- The rollout closes over the MJX model (``mjx.put_model``, committed to device 0). Under
  jit the closed-over arrays became program constants: a sharded call over 4 CPU devices ran
  without the "incompatible devices" error MJX_NOTES warns of, and per-device executables get
  their own copy, so no explicit replication is needed. Across processes it did fail (process
  1 cannot close over process 0's device): hence make_rollout's local-device default.
- A trial that produces NaN (e.g. NaN friction or noise) is flagged by ``diverged`` in its own
  row; the other trials of its tile are bit-identical to a clean run (vmapped trials never mix).

Memory: ``tile`` = largest power of two with ``tile * bytes_per_trial <= budget`` (budget per
device: ``GPU_MEMORY_FRACTION`` of the allocator's limit, ``CPU_MEMORY_BUDGET`` on CPU), capped
by ``MAX_TILE`` and by the study size (next power of two >= N), at least ``MIN_TILE``.
``bytes_per_trial = record + metrics + physics`` with
  record  = n_records * (4 * (5 + 8 L) + 2 L)  [+ 4 nq with record_qpos]  (the Record fields),
  metrics = METRIC_COPIES * n_records * L * 8       (complex64 (T, L) phasor arrays)
            + WINDOW_COPIES * window * L^2 * 8    (the lock test's window of pair products),
  physics = PHYSICS_COPIES * bytes of one mjx.Data.
XLA's memory_analysis() of the 20-legged, 30 s program on CPU (tile 4): temporaries 1.04 MB +
outputs 0.51 MB per trial (estimate 2.3 MB). Before the lock test ran as a scan over records
(metrics.lock_flags) it held (T, L, L) arrays: 6.67 MB of temporaries per trial for the same
program. Small tiles carry a fixed ~30 MB of scratch that the estimate ignores.
Speed is measured by benchmarks/bench.py only (see BENCHMARKS.md).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import functools
import hashlib
import importlib.metadata
import json
import math
import os
import pathlib
import shutil
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P
from tqdm import tqdm

import mjx_legs
from mjx_legs import executables, metrics, robots, store, summary
from mjx_legs import rollout as ro
from mjx_legs import study as st

# --- Constants --------------------------------------------------------------------------------

# A batch of 1 compiles to a different program (different bits) than batches 2..7 on CPU.
MIN_TILE = 2
# Largest tile per platform. CPU: MJX throughput on 2 cores levels off well below this
# (MJX_NOTES: ~batch 32-128) and small tiles keep the padding of small studies low. GPU: one
# H200 still gained from 1024 to 8192 trials (MJX_NOTES, 6 legs).
MAX_TILE = {"cpu": 16, "gpu": 8192}
DEFAULT_MAX_TILE = 1024  # other platforms: unmeasured, a middle ground between the two
# [bytes] per CPU device: small next to any workstation's RAM; with MAX_TILE["cpu"] = 16 it
# only binds for very long horizons (a 20-legged, 30 s trial needs about 2.3 MB).
CPU_MEMORY_BUDGET = 2 * 2**30
GPU_MEMORY_FRACTION = 0.5  # of the allocator's limit per device: XLA needs room for scratch
# Working-set multipliers. XLA's memory_analysis() of the compiled CPU program, 20 legs x 30 s,
# tile 4: 0.42 MB of temporaries per trial for the closed loop alone (about one mjx.Data), 1.04
# MB with the metrics, i.e. about 5 (T, L) complex64 arrays more. 8 phasor copies, 2 lock
# windows and 4 mjx.Data copies estimate 2.3 MB against the measured 1.55 MB (temporaries +
# outputs): margin for backends that fuse less (GPU) and for scratch.
METRIC_COPIES = 8
WINDOW_COPIES = 2
PHYSICS_COPIES = 4
POLL_S = 2.0  # [s] how often process 0 looks for other processes' chunk files
# Run-to-run deterministic GPU kernels (no atomics in scatter/reduce). Without it, the same
# executable on the same H100 gave different bits on a repeated run (measured, 4 legs, 1 s).
DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"
PLACEMENTS = ("device", "spmd")
# Modules whose source changes results: hashed into the chunk key.
RESULT_MODULES = ("robots", "controller", "rollout", "metrics", "study")


# --- Memory and tile --------------------------------------------------------------------------


def record_bytes(n_legs: int, settings: ro.Settings, nq: int = 0) -> int:
    """[bytes] one trial's Record: 5 + 8 L float32 and 2 L bool per record."""
    per = 4 * (5 + 8 * n_legs) + 2 * n_legs + (4 * nq if settings.record_qpos else 0)
    return settings.n_records * per


def metrics_bytes(n_legs: int, settings: ro.Settings) -> int:
    """[bytes] metric temporaries of one trial: phasor arrays and the lock test's window."""
    window = metrics.window_records(settings.record_dt)
    return 8 * (METRIC_COPIES * settings.n_records * n_legs + WINDOW_COPIES * window * n_legs**2)


@functools.cache
def data_bytes(robot: robots.Robot | robots.RobotSet, settings: ro.Settings) -> int:
    """[bytes] one mjx.Data of the robot (shapes only, nothing is allocated)."""
    from mujoco import mjx

    m = ro.physics_model(robots.robot_set(robot).members[0], settings)
    shapes = jax.eval_shape(lambda: mjx.make_data(m))
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes)))


def bytes_per_trial(robot: robots.Robot | robots.RobotSet, settings: ro.Settings) -> int:
    """[bytes] estimated device memory of one trial in the program (module docstring)."""
    rec = record_bytes(robot.n_legs, settings, robot.mj_model.nq)
    return (
        rec + metrics_bytes(robot.n_legs, settings) + PHYSICS_COPIES * data_bytes(robot, settings)
    )


def device_budget(device) -> int:
    """[bytes] memory budget per device."""
    if device.platform == "cpu":
        return CPU_MEMORY_BUDGET
    stats = device.memory_stats() or {}
    limit = stats.get("bytes_limit")
    return int(GPU_MEMORY_FRACTION * limit) if limit else CPU_MEMORY_BUDGET


def choose_tile(
    robot: robots.Robot | robots.RobotSet,
    settings: ro.Settings,
    n_trials: int,
    device,
    memory_budget: int | None = None,
) -> int:
    """Trials per device per call (module docstring); independent of the device count."""
    budget = memory_budget or device_budget(device)
    fit = max(1, budget // bytes_per_trial(robot, settings))
    cap = MAX_TILE.get(device.platform, DEFAULT_MAX_TILE)
    tile = min(fit, cap, 1 << max(0, math.ceil(math.log2(max(n_trials, 1)))))
    return max(MIN_TILE, 1 << (tile.bit_length() - 1))


def request_deterministic_gpu() -> bool:
    """Add DETERMINISTIC_FLAG to XLA_FLAGS if no backend has started yet; True if it applies.

    XLA reads its flags when the first backend starts, so this must run before anything
    touches a device (run_study calls it first thing). Harmless on CPU.
    """
    from jax._src import xla_bridge

    flags = os.environ.get("XLA_FLAGS", "")
    if DETERMINISTIC_FLAG in flags.split():
        return True
    if xla_bridge.backends_are_initialized():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {DETERMINISTIC_FLAG}".strip()
    return True


# --- Plan -------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Plan:
    """How the N trials of one robot are grouped into tiles, calls and chunks.

    Tiles are a fixed partition of the global trial indices, whatever the chunk size and the
    device count: tile k holds trials k * tile .. (k + 1) * tile - 1, the study's last tile
    padded by repeating its last trial. A call runs up to n_devices consecutive tiles, one per
    device; a chunk holds chunk_size trials, a whole number of tiles.
    """

    n_trials: int
    tile: int
    n_devices: int
    chunk_size: int

    def __post_init__(self):
        if self.chunk_size % self.tile:
            raise ValueError(f"chunk_size {self.chunk_size} is not a multiple of tile {self.tile}")

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.n_trials / self.chunk_size)

    def chunk(self, c: int) -> np.ndarray:
        """Global trial indices of chunk c."""
        return np.arange(c * self.chunk_size, min((c + 1) * self.chunk_size, self.n_trials))

    def tiles(self, index: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """A chunk's trials as tiles: (trials (tile,), real (tile,) bool) each."""
        out = []
        for start in range(0, len(index), self.tile):
            part = index[start : start + self.tile]
            pad = np.full(self.tile - len(part), part[-1], part.dtype)
            out.append((np.concatenate([part, pad]), np.arange(self.tile) < len(part)))
        return out

    def calls(self, index: np.ndarray) -> list[list[tuple[np.ndarray, np.ndarray]]]:
        """A chunk's tiles grouped into calls of at most n_devices tiles."""
        tiles = self.tiles(index)
        return [tiles[i : i + self.n_devices] for i in range(0, len(tiles), self.n_devices)]


def _check_option(name: str, value, lo: int = 1) -> None:
    if value is not None and (not st._is_int(value) or value < lo):
        raise st.StudyError(f"{name} = {value!r}: an integer >= {lo}, or None for automatic")


def make_plan(
    robot: robots.Robot | robots.RobotSet,
    settings: ro.Settings,
    n_trials: int,
    devices: Sequence,
    chunk_size: int | None = None,
    tile: int | None = None,
    memory_budget: int | None = None,
) -> Plan:
    """The plan of one robot; ``tile`` and ``chunk_size`` default as in the module docstring.

    A given chunk_size is rounded up to a whole number of tiles.
    """
    _check_option("chunk_size", chunk_size)
    _check_option("tile", tile)
    _check_option("memory_budget", memory_budget)
    tile = tile or choose_tile(robot, settings, n_trials, devices[0], memory_budget)
    chunk_size = tile * math.ceil((chunk_size or tile * len(devices)) / tile)
    return Plan(n_trials, tile, len(devices), chunk_size)


# --- The program ------------------------------------------------------------------------------


@functools.cache
def program(robot: robots.Robot | robots.RobotSet, settings: ro.Settings):
    """``jit(vmap(trial))``: (TrialParams (n,), seed (n,), index (n,)) -> (metrics, Record).

    seed and index of each trial are its study's seed and its index in that study (the
    TrialTable's ``seed`` and ``trial``): its key does not depend on what else runs beside it.
    """
    rollout = ro.make_rollout(robot, settings)  # model on this process's first local device
    times = settings.record_times()

    def trial(params: ro.TrialParams, seed, index):
        record = rollout(params, st.trial_key(seed, index))
        m = metrics.rollout_metrics(record, times, params.disabled, params.amputation_time)
        return m, record

    return jax.jit(jax.vmap(trial))


_COMPILED: dict[tuple, object] = {}  # compiled executables, reused by later studies
# One lowering at a time. Lowering (tracing) holds the GIL, so robots compiling ahead on
# threads lowered interleaved and each finished only when all had: on an H200 host the
# 4-legged program, the first to run, waited 135 s in a cold paper study, while each program
# took 60-66 s to lower beside four others against about 15 s alone (BENCHMARKS.md). In
# turn, each program starts its XLA compilation (which runs without the GIL) as soon as it
# is lowered, and the first robot runs sooner.
_LOWERING = threading.Lock()
# How each executable of _COMPILED was made: "store" (loaded by mjx_legs.executables) or
# "compiled" (traced, lowered and compiled by XLA, possibly from JAX's persistent cache).
_SOURCE: dict[tuple, str] = {}


def _args(table: st.TrialTable, rows: np.ndarray):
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
    """The executables-store key of one executable (mjx_legs.executables)."""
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
    mjx_legs.executables), else it is lowered here and compiled; per-device executables compile
    in parallel threads (XLA releases the GIL), and JAX's persistent compilation cache, when
    enabled, serves devices after the first. Newly compiled ones go into the store.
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
        compiled = list(pool.map(lambda low: low.compile(), lowered.values()))
    for key, exe in zip(lowered, compiled, strict=True):
        _COMPILED[key], _SOURCE[key] = exe, "compiled"
        executables.save(names[key], exe)
    return [_COMPILED[k] for k in keys]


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
    table: st.TrialTable,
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


# --- Keys and metadata ------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def code_hash() -> str:
    """Hash of the source of the modules that produce results (RESULT_MODULES)."""
    return executables.source_hash(RESULT_MODULES)


def versions() -> dict[str, str]:
    import jaxlib
    import mujoco

    return {
        "package_version": mjx_legs.__version__,
        "jax_version": jax.__version__,
        "jaxlib_version": jaxlib.__version__,
        "mujoco_version": mujoco.__version__,
        "mujoco_mjx_version": importlib.metadata.version("mujoco-mjx"),
    }


def run_key(
    study: st.Study | Sequence[st.Study],
    robot: robots.Robot | robots.RobotSet,
    plan: Plan,
    devices,
    placement: str,
    deterministic: bool = True,
) -> str:
    """16 hex digits hashing everything that can change the bits of a chunk (module doc).

    study: one study, or the studies that run together (run_studies)."""
    d = devices[0]
    studies = [study] if isinstance(study, st.Study) else list(study)
    texts = [st.to_json(s.for_robot(robot.n_legs)) for s in studies]
    fields = {
        "study": texts[0] if len(texts) == 1 else texts,
        "model": robot.model_hash,
        "code": code_hash(),
        "chunk_size": plan.chunk_size,
        "tile": plan.tile,
        "placement": placement,
        # SPMD programs differ between 1 and several devices (module docstring).
        "spmd_devices": plan.n_devices if placement == "spmd" else None,
        "platform": d.platform,
        "device_kind": d.device_kind,
        # Without deterministic kernels GPU bits vary run to run: such a run never resumes.
        "nondeterministic_run": None if deterministic or d.platform == "cpu" else time.time_ns(),
        **versions(),
    }
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:16]


def git_commit() -> str:
    """The repository's commit (``+dirty`` with local changes), or "unknown"."""
    here = pathlib.Path(mjx_legs.__file__).parent

    def git(*a):
        return subprocess.run(["git", *a], cwd=here, capture_output=True, text=True, timeout=10)

    try:
        head = git("rev-parse", "HEAD")
        if head.returncode:
            return "unknown"
        dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip()
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def metadata(study, robot, plan, devices, key, placement, deterministic=True) -> dict:
    settings = study.settings()
    return {
        "study": st.to_json(study),
        "study_name": study.name,
        "n_legs": robot.n_legs,
        "run_key": key,
        "git_commit": git_commit(),
        "model_hash": robot.model_hash,
        **versions(),
        "platform": devices[0].platform,
        "device_kind": devices[0].device_kind,
        "n_devices": plan.n_devices * jax.process_count(),
        "n_processes": jax.process_count(),
        "chunk_size": plan.chunk_size,
        "tile": plan.tile,
        "placement": placement,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "deterministic": int(deterministic or devices[0].platform == "cpu"),
        "record_dt": settings.record_dt,
        "series_every": study.series_every,
        "gait_classes": " ".join(metrics.GAIT_CLASSES),
    }


# --- Running studies --------------------------------------------------------------------------


def run_study(
    spec: st.Study | str | os.PathLike,
    out_dir: str | os.PathLike,
    chunk_size: int | None = None,
    progress: bool = True,
    **options,
) -> dict[int, pathlib.Path]:
    """Run every trial of ``spec`` on each robot; returns {n_legs: path of the results file}.

    spec: a Study or a study file. Options as for :func:`run_studies`.
    """
    study = spec if isinstance(spec, st.Study) else st.load(spec)
    return run_studies([study], out_dir, chunk_size, progress, **options)[study.name]


def run_studies(
    specs: Sequence[st.Study | str | os.PathLike],
    out_dir: str | os.PathLike,
    chunk_size: int | None = None,
    progress: bool = True,
    *,
    tile: int | Mapping[int, int] | None = None,
    memory_budget: int | None = None,
    devices: Sequence | None = None,
    placement: str = "device",
    keep_chunks: bool = False,
    on_chunk: Callable[[int, int], None] | None = None,
    wait_timeout: float | None = None,
    deterministic: bool = True,
) -> dict[str, dict[int, pathlib.Path]]:
    """Run several studies together: on each robot their trials form one table, so they share
    tiles, calls and chunks (fewer, fuller calls: on a GPU a small call costs about as much as
    a full one). Returns {study name: {n_legs: path of its results file}}.

    The studies must share robots, settings and ``series_every``. Each trial keeps its own
    study's seed and index, hence its key and parameters; each study still gets its own
    results file. What changes is only which trials share a tile, as with a different tile
    size (the module docstring says when that changes bits); the run key covers it.

    chunk_size: trials per chunk file (default: one call), rounded up to whole tiles. tile:
    trials per device per call, one number or {n_legs: tile} (default, and for robots a
    mapping leaves out: from the memory budget [bytes per device]). devices: local devices to
    use (default all). placement: "device" or "spmd" (module doc). keep_chunks: keep the
    chunk files after assembling. on_chunk(n_legs, chunk index): called after each chunk file
    is written (progress hooks). wait_timeout: [s] how long processes wait for each other's
    files (None: forever). deterministic: ask XLA for deterministic GPU kernels
    (DETERMINISTIC_FLAG; only possible before the first device is touched). Without them GPU
    results are not reproducible, so such a run never reuses chunks.

    Everything is validated before anything is compiled; finished results files with the
    same run key are returned as they are. Under jax.distributed every process returns once
    process 0 has written the files.
    """
    studies = tuple(s if isinstance(s, st.Study) else st.load(s) for s in specs)
    for study in studies:
        st.validate(study)
        st.check_resolved(study)
    _check_together(studies)
    if placement not in PLACEMENTS:
        raise st.StudyError(f"placement = {placement!r}: one of {', '.join(PLACEMENTS)}")
    tiles = {f"tile[{n}]": v for n, v in tile.items()} if isinstance(tile, Mapping) else {}
    options = {"chunk_size": chunk_size, "memory_budget": memory_budget}
    for name, v in (options | (tiles or {"tile": tile})).items():
        _check_option(name, v)
    robot_list = studies[0].robots
    parts = {n: [st.expand(s, n) for s in studies] for n in robot_list}  # host-side, no JAX
    deterministic = deterministic and request_deterministic_gpu()
    run = _Run(
        studies=studies,
        out_dir=pathlib.Path(out_dir),
        devices=list(devices or jax.local_devices()),
        placement=placement,
        deterministic=deterministic,
        plan_options=dict(chunk_size=chunk_size, tile=tile, memory_budget=memory_budget),
        progress=progress,
        keep_chunks=keep_chunks,
        on_chunk=on_chunk,
        wait_timeout=wait_timeout,
    )
    if run.devices[0].platform != "cpu" and not deterministic:
        warnings.warn(
            f"XLA_FLAGS lacks {DETERMINISTIC_FLAG} (set it before jax starts): GPU results "
            "are not reproducible bit for bit, and chunks will not be reused",
            stacklevel=2,
        )
    jobs = {n: _Job.of(studies, parts[n]) for n in robot_list}
    with concurrent.futures.ThreadPoolExecutor(max(1, len(jobs))) as pool:
        run.pending = {n: pool.submit(run.compile, jobs[n]) for n in robot_list}
        paths = {n: run.robot(jobs[n]) for n in robot_list}
    return {s.name: {n: paths[n][i] for n in robot_list} for i, s in enumerate(studies)}


def _check_together(studies: tuple[st.Study, ...]) -> None:
    """Studies run together share robots, settings and series_every, and differ in name."""
    if not studies:
        raise st.StudyError("no study to run")
    first = studies[0]
    names = [s.name for s in studies]
    if len(set(names)) != len(names):
        raise st.StudyError(f"studies run together need distinct names, got {names}")
    for s in studies[1:]:
        for field, a, b in (
            ("robots", first.robots, s.robots),
            ("settings", first.settings(), s.settings()),
            ("series_every", first.series_every, s.series_every),
        ):
            if a != b:
                raise st.StudyError(
                    f"studies {first.name!r} and {s.name!r} cannot run together: {field} "
                    f"{a!r} against {b!r} (run them one at a time)"
                )


@dataclasses.dataclass(frozen=True)
class _Job:
    """The trials of one or more studies on one robot, as one table (rows study by study)."""

    studies: tuple[st.Study, ...]
    table: st.TrialTable  # the studies' tables, one after another (st.concat_tables)
    offsets: tuple[int, ...]  # first row of each study
    sizes: tuple[int, ...]  # rows of each study

    @classmethod
    def of(cls, studies, tables) -> _Job:
        sizes = tuple(len(t) for t in tables)
        offsets = tuple(int(o) for o in np.cumsum((0,) + sizes[:-1]))
        return cls(tuple(studies), st.concat_tables(tables), offsets, sizes)

    @property
    def name(self) -> str:
        """``intact+amputation``: names the chunk directory and the results' ``run_together``."""
        return "+".join(s.name for s in self.studies)

    @property
    def n_legs(self) -> int:
        return self.table.n_legs

    def series(self) -> np.ndarray:
        """Rows whose time series are saved (each study's st.series_trials)."""
        rows = [
            o + st.series_trials(s, self.table.take(np.arange(o, o + n)))
            for s, o, n in zip(self.studies, self.offsets, self.sizes, strict=True)
        ]
        return np.concatenate(rows).astype(np.int64)

    def split(self, results: dict[str, np.ndarray], i: int) -> tuple[st.TrialTable, dict]:
        """Study i's table and results, rows and series renumbered from 0."""
        o, n = self.offsets[i], self.sizes[i]
        rows = slice(o, o + n)
        out = {k: v[rows] for k, v in results.items() if k == "trial" or k.startswith("m.")}
        out["trial"] = out["trial"] - o
        series = results["series_trial"]
        keep = (series >= o) & (series < o + n)
        out["series_trial"] = series[keep] - o
        out |= {k: v[keep] for k, v in results.items() if k.startswith("s.")}
        return self.table.take(np.arange(o, o + n)), out


@dataclasses.dataclass
class _Run:
    """One run_studies call: its options, and running one robot's job."""

    studies: tuple[st.Study, ...]
    out_dir: pathlib.Path
    devices: list
    placement: str
    deterministic: bool
    plan_options: dict
    progress: bool
    keep_chunks: bool
    on_chunk: Callable[[int, int], None] | None
    wait_timeout: float | None
    # {n_legs: Future of compile()}: set by run_studies, which starts every robot's compilation.
    pending: dict = dataclasses.field(default_factory=dict)
    # {n_legs: {"compile_wait_s", "run_s", "chunks_run", "program"}} of this process: the
    # seconds its turn waited for the program (less than the compile time when it compiled
    # ahead) and ran chunks, and where the program came from (program_source). Written to the
    # results files' attributes, so wall times stay with the results.
    timing: dict = dataclasses.field(default_factory=dict)

    @property
    def settings(self) -> ro.Settings:
        return self.studies[0].settings()

    def _state(self, job: _Job):
        """(robot, plan, run key, results paths, chunk dir, chunks this process must run)."""
        robot = robots.load_set(job.n_legs, job.table.bodies)
        opts = dict(self.plan_options)
        if isinstance(opts["tile"], Mapping):
            opts["tile"] = opts["tile"].get(robot.n_legs)
        plan = make_plan(robot, self.settings, len(job.table), self.devices, **opts)
        key = run_key(job.studies, robot, plan, self.devices, self.placement, self.deterministic)
        finals = [store.result_path(self.out_dir, s.name, robot.n_legs) for s in job.studies]
        if all(store.read_attr(f, "run_key") == key for f in finals):
            return robot, plan, key, finals, None, []
        cdir = store.chunk_dir(self.out_dir, job.name, robot.n_legs)
        pid, n_proc = jax.process_index(), jax.process_count()
        todo = [
            c
            for c in range(plan.n_chunks)
            if c % n_proc == pid and not store.chunk_path(cdir, c, key).exists()
        ]
        return robot, plan, key, finals, cdir, todo

    def compile(self, job: _Job) -> list | None:
        """The executables of this robot's program, or None when no chunk is left to run."""
        robot, plan, _, _, _, todo = self._state(job)
        return self._executables(robot, plan, job) if todo else None

    def _executables(self, robot, plan, job: _Job) -> list:
        return compile_program(
            robot, self.settings, job.table, plan.tile, self.devices, self.placement
        )

    def robot(self, job: _Job) -> list[pathlib.Path]:
        """Run (or resume, or reuse) one robot's trials; returns its results files."""
        robot, plan, key, finals, cdir, todo = self._state(job)
        if cdir is None:
            return finals
        pid = jax.process_index()
        if todo:
            self.chunks(robot, job, plan, key, cdir, todo)
        if pid == 0:
            self.assemble(robot, job, plan, key, cdir, finals)
        else:
            # Wait for process 0's files: processes then leave together, and none sits in
            # jax.distributed's shutdown barrier (which times out after 5 min, killing all).
            left = lambda: [f for f in finals if store.read_attr(f, "run_key") != key]  # noqa: E731
            _wait_for(left, self.wait_timeout)
        return finals

    def chunks(self, robot, job: _Job, plan, key, cdir, todo) -> None:
        """Compile, then run and write the chunks ``todo``, with a progress bar."""
        series, every = job.series(), job.studies[0].series_every
        label = f"{job.name} legs{robot.n_legs}"
        with tqdm(total=len(todo), desc=label, unit="chunk", disable=not self.progress) as bar:
            bar.set_postfix_str(f"compiling {plan.tile} trials/device x {plan.n_devices} device(s)")
            t0 = time.perf_counter()
            pending = self.pending.get(robot.n_legs)
            exe = pending.result() if pending is not None else None
            exe = exe or self._executables(robot, plan, job)
            waited = time.perf_counter() - t0
            bar.set_postfix_str(f"compiled (waited {waited:.0f} s)")
            done, t0 = 0, time.perf_counter()
            for c in todo:
                index = plan.chunk(c)
                chunk = run_trials(exe, job.table, index, plan, self.devices, self.placement,
                                   series, every)  # fmt: skip
                store.write_chunk(store.chunk_path(cdir, c, key), chunk, key)
                done += len(index)
                bar.update(1)
                bar.set_postfix_str(f"{done / (time.perf_counter() - t0):.2f} trials/s")
                if self.on_chunk is not None:
                    self.on_chunk(robot.n_legs, c)
        self.timing[robot.n_legs] = dict(
            compile_wait_s=waited,
            run_s=time.perf_counter() - t0,
            chunks_run=len(todo),
            program=program_source(robot, self.settings, plan.tile, self.devices, self.placement),
        )

    def assemble(self, robot, job: _Job, plan, key, cdir, finals) -> None:
        """Wait for every chunk file, then write each study's results file (process 0)."""
        paths = [store.chunk_path(cdir, c, key) for c in range(plan.n_chunks)]
        _wait_for(lambda: [p for p in paths if not p.exists()], self.wait_timeout)
        results = store.concat_chunks([store.read_chunk(p) for p in paths])
        results.setdefault("series_trial", np.zeros(0, np.int64))
        t = self.timing.get(robot.n_legs)  # absent when every chunk was on disk already
        for i, (study, final) in enumerate(zip(job.studies, finals, strict=True)):
            table, part = job.split(results, i)
            times = study.settings().record_times()[:: study.series_every]
            attrs = metadata(
                study, robot, plan, self.devices, key, self.placement, self.deterministic
            )
            attrs["run_together"] = job.name
            if t:  # this process's share: a resumed run reports only the chunks it ran
                attrs |= t | {"wall_s": t["compile_wait_s"] + t["run_s"]}
            store.write_dataset(
                store.build_dataset(table, part, robot.leg_names, times, attrs), final
            )
        if not self.keep_chunks:
            shutil.rmtree(cdir, ignore_errors=True)


def _wait_for(missing: Callable[[], list], timeout: float | None) -> None:
    """Block until ``missing()`` (files other processes write) is empty."""
    start = time.monotonic()
    while left := missing():
        if timeout is not None and time.monotonic() - start > timeout:
            raise TimeoutError(f"{len(left)} files still missing after {timeout} s: {left[0]}")
        time.sleep(POLL_S)


# --- Sweeps -----------------------------------------------------------------------------------


def sweep_main(kind: str, argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sweeps/<kind>.py``: parse options, run, print the summary table."""
    parser = argparse.ArgumentParser(
        prog=f"sweeps/{kind}.py", description=f"The {kind} study of docs/model.md §5 (mjx_legs)."
    )
    st.add_arguments(parser, kind)
    args = parser.parse_args(argv)
    return run_sweep(kind, args, parser)


def run_sweep(kind: str, args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run a parsed sweep (also used by ``mjx-legs study``); prints the summary table."""
    try:
        study = st.from_args(kind, args)
        opts = dict(chunk_size=args.chunk_size, tile=args.tile, progress=not args.no_progress)
        if kind == "baselines" and _needs_alpha(study):
            alpha = fixed_alpha_reference(
                study, args.out, args.intact, args.reference_trials, args.preset, **opts
            )
            study = st.with_fixed_alpha(study, alpha)
            print(
                "fixed alpha (mean converged alpha of intact runs): "
                + ", ".join(f"{n} legs {a:.4f}" for n, a in alpha.items())
            )
        paths = run_study(study, args.out, **opts)
    except (st.StudyError, FileNotFoundError) as e:
        parser.exit(2, f"{parser.prog}: error: {e}\n")
    if jax.process_index() == 0:
        print(summary.format_table(summary.summarize_files(paths)))
    return 0


def _needs_alpha(study: st.Study) -> bool:
    return bool(st.unresolved(study))


def fixed_alpha_reference(
    study: st.Study,
    out_dir,
    intact: str | os.PathLike | None = None,
    reference_trials: int | None = None,
    preset: str = "quick",
    **run_opts,
) -> dict[int, float]:
    """{n_legs: mean converged alpha of intact adaptive runs} for the baselines' fixed group.

    Read from ``intact`` (a results file, or a directory holding ``*-legs<n>.nc``); otherwise
    an intact study with the same robots, horizon and randomization is run first
    (``reference_trials`` trials, default the preset's REFERENCE_TRIALS).
    """
    st.validate(study)  # every error shows before the reference run compiles
    if intact is not None:
        paths = {n: _intact_file(pathlib.Path(intact), n) for n in study.robots}
    else:
        trials = reference_trials or st.REFERENCE_TRIALS[preset]
        ref = dataclasses.replace(
            study,
            name=f"{study.name}-intact-reference",
            groups=(st.Group(name="intact", trials=trials),),
        )
        paths = run_study(ref, out_dir, **run_opts)
    return {n: summary.mean_converged_alpha(store.load(p, lazy=False)) for n, p in paths.items()}


def _intact_file(path: pathlib.Path, n_legs: int) -> pathlib.Path:
    if path.is_file():
        if store.read_attr(path, "n_legs") not in (n_legs, None):
            raise FileNotFoundError(f"--intact {path} holds another robot, not {n_legs} legs")
        return path
    found = sorted(path.glob(f"*-legs{n_legs}.nc"))
    preferred = [p for p in found if p.name.startswith("intact-")]
    if not (preferred or found):
        raise FileNotFoundError(f"--intact {path}: no results file *-legs{n_legs}.nc in it")
    return (preferred or found)[0]


def add_cli(sub) -> None:
    """``mjx-legs study --kind intact|amputation|baselines`` (hooked into mjx_legs.cli)."""
    p = sub.add_parser("study", help="run a study (intact, amputation or baselines)")
    p.add_argument("--kind", choices=st.KINDS, default="intact")
    st.add_arguments(p, "all")  # every sweep option; those of other kinds are ignored
    p.set_defaults(func=lambda args: run_sweep(args.kind, args, p))


if __name__ == "__main__":
    sys.exit(sweep_main(sys.argv[1] if len(sys.argv) > 1 else "intact", sys.argv[2:]))
