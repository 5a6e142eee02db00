"""Compiled study programs on disk, so that a warm run neither compiles nor traces.

JAX's persistent compilation cache (``JAX_COMPILATION_CACHE_DIR``) saves XLA's compilation, but
a warm run still traces and lowers every program to compute that cache's key, one robot at a
time, because tracing holds the GIL (the cost per robot is in BENCHMARKS.md). This store keeps
the compiled executable itself (``jax.experimental.serialize_executable``) under a key of
everything that determines it, and a later process loads it without tracing.

Where: ``$MJX_LEGS_EXECUTABLES`` if set (``off`` disables the store), else
``<JAX compilation cache dir>/mjx_legs-executables`` when JAX's cache has a directory (run.sh
sets one), else nowhere. One file per executable, ``<key>.exe``, written atomically (a temporary
file, then a rename), so a killed run leaves no half-written entry. Entries are pickles: load
only a directory you wrote yourself, as with any cache. A file that fails to load is reported
and recompiled over, never trusted.

Only programs compiled in this process are stored (:func:`compile_and_store`). An executable
that JAX's persistent cache served serializes without the code of its host functions: on CPU a
fresh process loads it, and its first call fails ("Function wrapped_sine not found"). Such a
program is used, not stored; the next run gets it from JAX's cache again.

The key (:func:`key`) hashes the caller's description of the program (for a study: the model,
the settings, the tile, the placement and the devices) with everything else that can change the
compiled code or its results: the source of the package's result-producing modules and of the
module that builds the program (:data:`mjx_legs.study.provenance.PROGRAM_MODULES`), the jax /
jaxlib / mujoco / mujoco-mjx versions, the platform and device kind, ``XLA_FLAGS``, and the JAX
options that change what a program computes (below). Deleting the directory is always safe.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pathlib
import pickle
import threading
import warnings

import jax
import numpy as np

from mjx_legs.study import provenance, store

ENV = "MJX_LEGS_EXECUTABLES"
SUBDIR = "mjx_legs-executables"
# JAX options that change the lowered program or its random numbers; a store entry made under
# other values must not be reused.
JAX_OPTIONS = (
    "jax_enable_x64",
    "jax_default_matmul_precision",
    "jax_default_prng_impl",
    "jax_threefry_partitionable",
)
# Modules of mjx_legs whose source is part of the key: the ones that produce results (they
# build the program) and study.compile (it defines the program's inputs and outputs).
SOURCE_MODULES = provenance.PROGRAM_MODULES


# Persistent-cache hits per thread: compile_and_store asks whether its own compile was one
# (programs compile on several threads at once).
_CACHE_HIT = "/jax/compilation_cache/cache_hits"
_local = threading.local()


def _count_hit(event: str, **_kwargs) -> None:
    if event == _CACHE_HIT:
        _local.hits = getattr(_local, "hits", 0) + 1


jax.monitoring.register_event_listener(_count_hit)


def directory() -> pathlib.Path | None:
    """The store's directory, or None when it is off (module docstring)."""
    env = os.environ.get(ENV, "").strip()
    if env.lower() == "off":
        return None
    if env:
        return pathlib.Path(env)
    cache = jax.config.jax_compilation_cache_dir
    return pathlib.Path(cache) / SUBDIR if cache else None


def key(program: dict, device) -> str:
    """32 hex digits naming one executable: ``program`` (JSON-able fields that describe it,
    e.g. model hash, settings, input shapes) compiled for ``device``, plus the environment."""
    import importlib.metadata

    import jaxlib
    import mujoco

    fields = dict(
        program=program,
        source=provenance.source_hash(SOURCE_MODULES),
        jax=jax.__version__,
        jaxlib=jaxlib.__version__,
        mujoco=mujoco.__version__,
        mujoco_mjx=importlib.metadata.version("mujoco-mjx"),
        platform=device.platform,
        device_kind=device.device_kind,
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        processes=jax.process_count(),  # an executable of a jax.distributed client stays there
        jax_options={name: str(getattr(jax.config, name, None)) for name in JAX_OPTIONS},
    )
    text = json.dumps(fields, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def path(name: str) -> pathlib.Path | None:
    where = directory()
    return None if where is None else where / f"{name}.exe"


@functools.cache
def _prepare_runtime() -> None:
    """Register the kernels a stored program may call but this process has not loaded yet.

    jaxlib loads its CPU LAPACK kernels (MJX's Cholesky factorizations call them) the first
    time a program that needs them is lowered. A process that only loads a stored executable
    never lowers one, and calling into the unloaded kernels crashes it (a segfault on the
    first call). Lowering one small Cholesky loads them."""
    x = np.eye(2, dtype=np.float32)
    jax.jit(jax.numpy.linalg.cholesky).lower(x)


def load(name: str, devices):
    """The stored executable ``name``, loaded onto ``devices`` (the devices it was compiled
    for, in order) and ready to call, or None (not stored, store off, or unreadable: then a
    warning, and the caller compiles)."""
    file = path(name)
    if file is None or not file.exists():
        return None
    from jax.experimental import serialize_executable

    _prepare_runtime()
    try:
        payload, in_tree, out_tree = pickle.loads(file.read_bytes())
        return serialize_executable.deserialize_and_load(
            payload, in_tree, out_tree, devices[0].client, list(devices)
        )
    except Exception as e:  # a truncated, foreign or incompatible file: never trusted
        warnings.warn(f"{file}: not loadable ({type(e).__name__}: {e}); compiling", stacklevel=2)
        return None


def compile_and_store(lowered, name: str | None):
    """``(lowered.compile(), served)``: ``served`` is whether JAX's persistent cache served the
    compile. The executable is stored as ``name`` when it was compiled here, not served
    (module docstring); ``name`` None: not stored."""
    before = getattr(_local, "hits", 0)
    compiled = lowered.compile()
    served = getattr(_local, "hits", 0) != before
    if name is not None and not served:
        save(name, compiled)
    return compiled, served


def save(name: str, compiled) -> pathlib.Path | None:
    """Store ``compiled`` (a ``jax.stages.Compiled``) as ``name``; returns its file, or None
    when the store is off or the executable cannot be serialized (then a warning)."""
    file = path(name)
    if file is None:
        return None
    from jax.experimental import serialize_executable

    try:
        blob = pickle.dumps(serialize_executable.serialize(compiled))
    except Exception as e:  # some backends cannot serialize; running is unaffected
        warnings.warn(f"executable not stored ({type(e).__name__}: {e})", stacklevel=2)
        return None
    store.atomic_write(file, lambda tmp: pathlib.Path(tmp).write_bytes(blob))
    return file
