"""Fixtures shared by the test files, seen from every folder under tests/; plain helpers (no
fixtures) are in tests/helpers.py, the compiled programs the session shares in tests/programs.py.
"""

import pytest

from mjx_legs.core import rollout as ro
from mjx_legs.study import compile as cp
from tests.programs import bench_smoke, closed_loop, engine_reference  # noqa: F401

# --- fixtures of the no-compile tests ------------------------------------------------------------


@pytest.fixture
def no_compile(monkeypatch):
    """Any attempt to build or compile a rollout fails the test."""

    def boom(*a, **k):
        raise AssertionError("compiled before validating")

    monkeypatch.setattr(ro, "make_rollout", boom)
    monkeypatch.setattr(cp, "program", boom)
    monkeypatch.setattr(cp, "compile_program", boom)


# --- Parallel runs (pytest-xdist, --dist loadgroup) -------------------------------------------

# Tests that share a session program run on one worker, so that each program compiles once per
# session; every other test stays with the tests of its file (its module fixtures).
SHARED_PROGRAMS = ("closed_loop", "bench_smoke", "engine_reference")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group"):
            continue
        shared = [f for f in SHARED_PROGRAMS if f in getattr(item, "fixturenames", ())]
        group = shared[0] if shared else item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(group))
