"""mjx_legs.study.executables: the store of compiled programs, its keys and damaged entries."""

import os
import pathlib

import jax
import numpy as np
import pytest

from mjx_legs.core import robots
from mjx_legs.study import compile as cp
from mjx_legs.study import executables
from mjx_legs.study import table as tb
from tests.programs import ENGINE_STUDY as STUDY
from tests.programs import ENGINE_TILE as TILE


def test_executable_store_loads_the_same_program_without_tracing(tmp_path, monkeypatch):
    """mjx_legs.executables: a stored program is loaded instead of traced and compiled, and
    computes the same bits; an unreadable entry is recompiled over, not trusted."""
    monkeypatch.setenv(executables.ENV, str(tmp_path))
    table = tb.expand(STUDY, 4)
    # The engine's own key for this robot (a RobotSet of the table's bodies), so a program an
    # earlier test compiled in this process is reused. A CPU executable that JAX's persistent
    # compilation cache served instead serializes without all of its code ("Function ... not
    # found" when the stored copy runs): an open problem of the store.
    robot, settings = robots.load_set(4, table.bodies), STUDY.settings()
    devices = jax.local_devices()[:1]
    (exe,) = cp.compile_program(robot, settings, table, TILE, devices, "device")
    args = cp._args(table, np.arange(TILE))
    name = cp._store_name(robot, settings, TILE, "device", (devices[0].id,), args, devices[0])
    assert executables.save(name, exe) == tmp_path / f"{name}.exe"
    assert [p.name for p in tmp_path.iterdir()] == [f"{name}.exe"]  # no temporary file left

    # A fresh process's view: nothing in memory, and tracing forbidden.
    monkeypatch.setattr(cp, "_COMPILED", {})
    monkeypatch.setattr(cp, "_SOURCE", {})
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
