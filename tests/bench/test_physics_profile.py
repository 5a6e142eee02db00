"""benchmarks/physics_profile.py: the stage profile runs and its stages compose to mjx.step."""

import contextlib
import io

import numpy as np
import pytest

from benchmarks import physics_profile
from tests.programs import BENCH_LEGS as LEGS


@pytest.mark.slow
def test_physics_profile_runs():
    """The stage profile runs, and its stages, run in order, are mjx.step bit for bit."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rows = physics_profile.profile(LEGS, "auto", batch=2, min_s=0.0)
    names = ["loop", *(name for name, _ in physics_profile.STAGES), "step"]
    assert [r["stage"] for r in rows] == names
    assert all(np.isfinite(r["ms"]) and r["compile_s"] > 0 for r in rows)
    assert all(r["stages_compose"] for r in rows)
    assert rows[-1]["share_of_step"] == 1.0 and rows[-1]["ms"] > 0
    assert "step" in physics_profile.markdown(rows)
