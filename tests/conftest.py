"""Fixtures of the whole suite. The compiled programs that tests share live in programs.py."""

from tests.programs import bench_smoke, closed_loop, engine_reference  # noqa: F401
