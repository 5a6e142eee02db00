"""Provenance: what a result depends on. Trial keys, source hashes, versions, run keys.

- **Trial keys.** Trial ``i`` of a study with seed ``s`` runs with the JAX key
  ``fold_in(key(s), i)`` (:func:`trial_key`; ``i`` is the trial's global index in its study,
  never a chunk index). The study program derives it inside the compiled program from uint32
  ``s`` and ``i`` (:func:`mjx_legs.study.compile.program`); :func:`trial_keys` gives the same
  keys outside it, for ``mjx-legs walk``/``video``, the tests and the benchmarks.
- **Source hashes.** :data:`RESULT_MODULES` are the modules whose source can change a result;
  their hash (:func:`code_hash`) is part of every chunk's run key, and with the program's own
  module (:data:`PROGRAM_MODULES`) of every stored executable's key
  (:mod:`mjx_legs.study.executables`).
- **Run key** (:func:`run_key`): hashes everything that can change a bit of a chunk's results,
  so a changed spec, model, code, tile, placement, device or version never reuses stale chunks;
  :func:`metadata`: the attributes written into every results file.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import json
import os
import pathlib
import subprocess
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import jax
import numpy as np

import mjx_legs
from mjx_legs.core import engines, gaits, models, robots
from mjx_legs.study.spec import Study
from mjx_legs.study.studyfile import to_json

if TYPE_CHECKING:
    from mjx_legs.study.plan import Plan

# Modules of mjx_legs (dotted, from the package) whose source changes results: hashed into the
# chunk key. The core layer (robot models, controller, sensing, the shared loop, the engines
# and their registry, gait classes, metrics, the trial) and the study modules that turn a
# study into trial parameters (the parameters' declarations and defaults, the checks and
# readers of their values, the validation, the study file, the amputation patterns and their
# random draws, the table of trials).
RESULT_MODULES = (
    "core.bodies",
    "core.mjcf",
    "core.servo",
    "core.robots",
    "core.controller",
    "core.sensing",
    "core.loop",
    "core.rollout",
    "core.warp_physics",
    "core.gaits",
    "core.metrics",
    "core.trial",
    "core.cengine",
    "core.engines",
    "core.models",
    "study.schema",
    "study.values",
    "study.spec",
    "study.validation",
    "study.studyfile",
    "study.patterns",
    "study.table",
)
# ... and for a stored executable also the module that builds the program and its inputs.
PROGRAM_MODULES = (*RESULT_MODULES, "study.compile")


# --- Trial keys -------------------------------------------------------------------------------


def trial_key(seed, index) -> jax.Array:
    """The JAX key of trial ``index`` of a study with seed ``seed``: ``fold_in(key(seed), index)``.

    Traceable (the study program calls it on uint32 seed and index, one trial at a time)."""
    return jax.random.fold_in(jax.random.key(seed), index)


def trial_keys(seed: int, index) -> jax.Array:
    """(n,) keys of the trials ``index`` (int, (n,)) of a study with seed ``seed``: exactly the
    keys the study program derives for them (seed and index as uint32, one trial at a time)."""
    if not 0 <= int(seed) < 2**32:
        raise ValueError(f"seed {seed}: a study seed is an integer in [0, 2**32)")
    index = np.asarray(index, np.int64)
    if index.size and (index.min() < 0 or index.max() >= 2**32):
        raise ValueError("trial indices are integers in [0, 2**32)")
    seeds = np.full(index.shape, seed, np.uint32)
    return jax.vmap(trial_key)(seeds, index.astype(np.uint32))


# --- Source hashes and versions ---------------------------------------------------------------


def source_hash(modules: Sequence[str]) -> str:
    """16 hex digits hashing the source of the mjx_legs ``modules`` (dotted names from the
    package, e.g. ``"core.loop"``)."""
    pkg = pathlib.Path(mjx_legs.__file__).parent
    h = hashlib.sha256()
    for name in modules:
        h.update((pkg.joinpath(*name.split(".")).with_suffix(".py")).read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def code_hash() -> str:
    """Hash of the source of the modules that produce results (RESULT_MODULES)."""
    return source_hash(RESULT_MODULES)


def versions() -> dict[str, str]:
    """The versions of mjx_legs and of the libraries that compute its results."""
    import jaxlib
    import mujoco

    return {
        "package_version": mjx_legs.__version__,
        "jax_version": jax.__version__,
        "jaxlib_version": jaxlib.__version__,
        "mujoco_version": mujoco.__version__,
        "mujoco_mjx_version": importlib.metadata.version("mujoco-mjx"),
    }


def physics_versions(settings) -> dict[str, str]:
    """The version of MuJoCo Warp's kernels (warp-lang) where ``settings.physics`` is "warp"."""
    if settings.physics != "warp":
        return {}
    return {"warp_version": importlib.metadata.version("warp-lang")}


# --- Run keys and metadata --------------------------------------------------------------------


def run_key(
    study: Study | Sequence[Study],
    robot: robots.Robot | robots.RobotSet,
    plan: Plan,
    devices,
    placement: str,
    deterministic: bool = True,
) -> str:
    """16 hex digits hashing everything that can change the bits of a chunk (module doc;
    mjx_legs.study.run on tiles, placement and determinism).

    study: one study, or the studies that run together (run_studies)."""
    d = devices[0]
    studies = [study] if isinstance(study, Study) else list(study)
    texts = [to_json(s.for_robot(robot.n_legs)) for s in studies]
    fields = {
        "study": texts[0] if len(texts) == 1 else texts,
        "model": robot.model_hash,
        # A registered model's numbers are not in the source: the MJCF holds only part of a
        # body (not its servo), so the bodies and sensing maps are hashed as numbers.
        "entries": model_entries(studies, robot),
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
        **physics_versions(studies[0].settings()),
    }
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:16]


def model_entries(studies: Sequence[Study], robot: robots.Robot | robots.RobotSet) -> dict:
    """The numbers of the models a run uses: each body variant of ``robot``, each member's
    segment layout (body, pairs per segment) and each sensing map of the studies' groups
    (:mod:`mjx_legs.core.models`), as JSON-ready dicts."""
    members = robots.robot_set(robot).members
    maps = sorted({models.resolve(g.model).sensing for s in studies for g in s.groups})
    return {
        "bodies": {r.body: dataclasses.asdict(r.spec) for r in members},
        "layouts": [list(r.variant) for r in members],
        "sensing": {
            name: {k: float(v) for k, v in dataclasses.asdict(models.sensing_params(name)).items()}
            for name in maps
        },
    }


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
    """The global attributes of a results file (see :mod:`mjx_legs.study.store`)."""
    settings = study.settings()
    platform, device_kind = engines.get(study.engine).hardware(devices)
    return {
        "study": to_json(study),
        "study_name": study.name,
        "study_kind": study.kind,
        "engine": study.engine,
        "physics": settings.physics,
        "servo_scheme": settings.servo_scheme,
        "substeps": settings.substeps,
        "n_legs": robot.n_legs,
        "run_key": key,
        "git_commit": git_commit(),
        "model_hash": robot.model_hash,
        **versions(),
        **physics_versions(settings),
        # Where the engine runs: the C engine on the host's CPU whatever devices JAX has.
        "platform": platform,
        "device_kind": device_kind,
        "n_devices": plan.n_devices * jax.process_count(),
        "n_processes": jax.process_count(),
        "chunk_size": plan.chunk_size,
        "tile": plan.tile,
        "placement": placement,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "deterministic": int(deterministic or devices[0].platform == "cpu"),
        "record_dt": settings.record_dt,
        "series_every": study.series_every,
        "gait_classes": " ".join(gaits.GAIT_CLASSES),
    }
