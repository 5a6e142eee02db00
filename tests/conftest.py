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
