"""mjx_legs.study.executables: the store of compiled programs, its keys and damaged entries."""

import contextlib
import os
import pathlib
import subprocess
import sys

import jax
import numpy as np
import pytest
from jax.experimental.compilation_cache import compilation_cache

from mjx_legs.core import robots
from mjx_legs.study import compile as cp
from mjx_legs.study import executables
from mjx_legs.study import table as tb
from tests.programs import ENGINE_STUDY as STUDY
from tests.programs import ENGINE_TILE as TILE


@contextlib.contextmanager
def _persistent_cache_off():
    """JAX's persistent compilation cache neither read nor written inside (it is initialized
    once per process, so it is reset on the way in and out)."""
    enabled = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    compilation_cache.reset_cache()
    try:
        yield
    finally:
        jax.config.update("jax_enable_compilation_cache", enabled)
        compilation_cache.reset_cache()


def test_executable_store_loads_the_same_program_without_tracing(
    engine_reference, tmp_path, monkeypatch
):
    """mjx_legs.executables: a stored program is loaded instead of traced and compiled, and
    computes the same bits; an unreadable entry is recompiled over, not trusted."""
    monkeypatch.setenv(executables.ENV, str(tmp_path))
    table = tb.expand(STUDY, 4)
    # The engine's own key for this robot (a RobotSet of the table's bodies), so the session's
    # engine program (engine_reference, compiled in this process) is reused; saved here
    # directly, as the engine stores only programs it compiled itself (the test below).
    robot, settings = robots.load_set(4, table.bodies), STUDY.settings()
    devices = jax.local_devices()[:1]
    (exe,) = cp.compile_program(robot, settings, table, TILE, devices, "device")
    if not cp.compiled_here(robot, settings, TILE, devices, "device"):
        # An earlier test loaded it from a store, or JAX's persistent cache served it (another
        # test process compiled it first): it would serialize without its host functions, so
        # compile it here, bypassing that cache and the in-memory ones (a new jit, whose
        # lowering XLA has not compiled in this process).
        for table_of_programs in ("_COMPILED", "_SOURCE", "_CACHE_SERVED"):
            monkeypatch.setattr(cp, table_of_programs, type(getattr(cp, table_of_programs))())
        monkeypatch.setattr(cp, "program", cp.program.__wrapped__)
        with _persistent_cache_off():
            (exe,) = cp.compile_program(robot, settings, table, TILE, devices, "device")
        assert cp.compiled_here(robot, settings, TILE, devices, "device")
    args = cp._args(table, np.arange(TILE))
    name = cp._store_name(robot, settings, TILE, "device", (devices[0].id,), args, devices[0])
    assert executables.save(name, exe) == tmp_path / f"{name}.exe"
    assert [p.name for p in tmp_path.iterdir()] == [f"{name}.exe"]  # no temporary file left

    # A fresh process's view: nothing in memory, and tracing forbidden.
    monkeypatch.setattr(cp, "_COMPILED", {})
    monkeypatch.setattr(cp, "_SOURCE", {})
    monkeypatch.setattr(cp, "_CACHE_SERVED", set())
    monkeypatch.setattr(cp, "program", lambda *a: pytest.fail("traced a stored program"))
    (loaded,) = cp.compile_program(robot, settings, table, TILE, devices, "device")
    assert cp.program_source(robot, settings, TILE, devices, "device") == "store"
    a, b = jax.device_get(exe(*args)), jax.device_get(loaded(*args))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes()

    # A damaged entry: a warning and None, so that the caller compiles.
    (tmp_path / f"{name}.exe").write_bytes(b"not an executable")
    with pytest.warns(UserWarning, match="not loadable"):
        assert executables.load(name, devices) is None


def test_executable_store_key_names_the_program_and_its_environment(monkeypatch):
    device = jax.local_devices()[0]
    fields = dict(model="m", tile=2)
    base = executables.key(fields, device)
    assert executables.key(dict(fields), device) == base  # a pure function of its inputs
    assert executables.key(dict(fields, tile=4), device) != base
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", "") + " --xla_dump_to=/tmp/x")
    assert executables.key(fields, device) != base
    monkeypatch.setenv(executables.ENV, "off")
    assert executables.directory() is None and executables.path(base) is None
    monkeypatch.setenv(executables.ENV, "/some/dir")
    assert executables.path(base) == pathlib.Path("/some/dir") / f"{base}.exe"
    monkeypatch.delenv(executables.ENV)  # default: beside JAX's persistent cache, if any
    cache = jax.config.jax_compilation_cache_dir
    assert executables.directory() == (pathlib.Path(cache) / executables.SUBDIR if cache else None)


def _fresh_process(cache, store) -> dict[str, str]:
    worker = pathlib.Path(__file__).with_name("store_worker.py")
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    root = pathlib.Path(__file__).resolve().parents[2]
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), env.get("PYTHONPATH")]))
    out = subprocess.run(
        [sys.executable, str(worker), str(cache), str(store)],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    return dict(line.split(" ", 1) for line in out.stdout.splitlines() if " " in line)


@pytest.mark.slow
def test_programs_served_by_the_persistent_cache_are_not_stored(tmp_path):
    """With JAX's persistent cache on, a warm rerun never fails on a stored program: one that
    the cache served (whose serialized form lacks its host functions on CPU) is not stored."""
    cache, store = tmp_path / "jax-cache", tmp_path / "store"
    first = _fresh_process(cache, store)  # compiled here: stored
    assert (first["source"], first["hit"], first["stored"]) == ("compiled", "0", "1")
    second = _fresh_process(cache, store)  # loaded from the store, runs
    assert second["source"] == "store" and second["value"] == first["value"]
    (store / "small-program.exe").unlink()
    third = _fresh_process(cache, store)  # the persistent cache serves it: used, not stored
    assert (third["source"], third["hit"], third["stored"]) == ("compiled", "1", "0")
    assert third["value"] == first["value"]
    fourth = _fresh_process(cache, store)  # so the next run compiles (from the cache) again
    assert fourth["source"] == "compiled" and fourth["value"] == first["value"]
