"""How a study's trials are grouped: tiles (the compiled batch), calls, chunks; the memory model.

Tiles are a fixed partition of the global trial indices (tile k = trials k*tile ..
k*tile+tile-1; the study's last tile padded by repeating its last trial, the padding dropped),
so which trials share a batch never depends on the chunk size or the device count. A call runs
up to one tile per local device; a chunk (``chunk_size`` trials, a whole number of tiles;
default one call) is one resumable unit (:mod:`mjx_legs.study.run`). One tile is compiled, and
``MIN_TILE = 2``: on CPU a batch of 1 compiles to a program with different bits than batches
2..7 (the module docstring of :mod:`mjx_legs.study.run` has the measurements).

Memory: ``tile`` = largest power of two with ``tile * bytes_per_trial <= budget`` (budget per
device: ``GPU_MEMORY_FRACTION`` of the allocator's limit, ``CPU_MEMORY_BUDGET`` on CPU), capped
by ``MAX_TILE`` and by the study size (next power of two >= N), at least ``MIN_TILE``.
``bytes_per_trial = record + metrics + physics`` with
  record  = n_records * (4 * (5 + 8 L) + 2 L)  [+ 4 nq with record_qpos]  (the Record fields),
  metrics = METRIC_COPIES * n_records * L * 8       (complex64 (T, L) phasor arrays)
            + WINDOW_COPIES * window * L^2 * 8    (the lock test's window of pair products),
  physics = PHYSICS_COPIES * bytes of one mjx.Data.
The estimate is checked against XLA's ``memory_analysis()`` of the compiled program
(BENCHMARKS.md); a small tile's fixed scratch is not in it. Speed is measured by
benchmarks/bench.py only (see BENCHMARKS.md).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import jax
import numpy as np

from mjx_legs.core import loop as lp
from mjx_legs.core import metrics, robots
from mjx_legs.study.schema import StudyError, is_int

# A batch of 1 compiles to a different program (different bits) than batches 2..7 on CPU.
MIN_TILE = 2
# Largest tile per platform. CPU: MJX throughput levels off at small batches and small tiles
# keep the padding of small studies low. GPU: throughput still grows to thousands of trials
# (BENCHMARKS.md).
MAX_TILE = {"cpu": 16, "gpu": 8192}
DEFAULT_MAX_TILE = 1024  # other platforms: unmeasured, a middle ground between the two
# [bytes] per CPU device: small next to any workstation's RAM; with MAX_TILE["cpu"] = 16 it
# only binds for very long horizons.
CPU_MEMORY_BUDGET = 2 * 2**30
GPU_MEMORY_FRACTION = 0.5  # of the allocator's limit per device: XLA needs room for scratch
# Working-set multipliers: the closed loop holds about one mjx.Data per trial and the metrics
# a few (T, L) complex64 arrays; these copies overestimate XLA's memory_analysis() of the CPU
# program (BENCHMARKS.md), a margin for backends that fuse less (GPU) and for scratch.
METRIC_COPIES = 8
WINDOW_COPIES = 2
PHYSICS_COPIES = 4


# --- Memory and tile --------------------------------------------------------------------------


def record_bytes(n_legs: int, settings: lp.Settings, nq: int = 0) -> int:
    """[bytes] one trial's Record: 5 + 8 L float32 and 2 L bool per record."""
    per = 4 * (5 + 8 * n_legs) + 2 * n_legs + (4 * nq if settings.record_qpos else 0)
    return settings.n_records * per


def metrics_bytes(n_legs: int, settings: lp.Settings) -> int:
    """[bytes] metric temporaries of one trial: phasor arrays and the lock test's window."""
    window = metrics.window_records(settings.record_dt)
    return 8 * (METRIC_COPIES * settings.n_records * n_legs + WINDOW_COPIES * window * n_legs**2)


@functools.cache
def data_bytes(robot: robots.Robot | robots.RobotSet, settings: lp.Settings) -> int:
    """[bytes] one mjx.Data of the robot (shapes only, nothing is allocated)."""
    from mujoco import mjx

    m = lp.physics_model(robots.robot_set(robot).members[0], settings)
    shapes = jax.eval_shape(lambda: mjx.make_data(m))
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes)))


def bytes_per_trial(robot: robots.Robot | robots.RobotSet, settings: lp.Settings) -> int:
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
    settings: lp.Settings,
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


def check_option(name: str, value, lo: int = 1) -> None:
    """StudyError unless ``value`` (a run option such as tile) is None or an integer >= lo."""
    if value is not None and (not is_int(value) or value < lo):
        raise StudyError(f"{name} = {value!r}: an integer >= {lo}, or None for automatic")


def make_plan(
    robot: robots.Robot | robots.RobotSet,
    settings: lp.Settings,
    n_trials: int,
    devices: Sequence,
    chunk_size: int | None = None,
    tile: int | None = None,
    memory_budget: int | None = None,
) -> Plan:
    """The plan of one robot; ``tile`` and ``chunk_size`` default as in the module docstring.

    A given chunk_size is rounded up to a whole number of tiles.
    """
    check_option("chunk_size", chunk_size)
    check_option("tile", tile)
    check_option("memory_budget", memory_budget)
    tile = tile or choose_tile(robot, settings, n_trials, devices[0], memory_budget)
    chunk_size = tile * math.ceil((chunk_size or tile * len(devices)) / tile)
    return Plan(n_trials, tile, len(devices), chunk_size)
