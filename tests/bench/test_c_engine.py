"""benchmarks/c_engine.py: the benchmark's C-engine rows and agreement check on the default
model; the check holds, it can fail, and the engine's records do not depend on its workers."""

import dataclasses

import jax
import numpy as np
import pytest

from benchmarks import c_engine, harness
from mjx_legs.core import cengine
from mjx_legs.core import controller as ctl
from mjx_legs.core import loop as lp
from tests.programs import BENCH_LEGS as LEGS
from tests.programs import BENCH_SETTINGS as SETTINGS

# The agreement bounds were measured with XLA:CPU float32; a GPU has other round-off (and may
# use TF32 matmuls), so there the harness reports the agreement instead of a test asserting it.
cpu_only = pytest.mark.skipif(
    jax.default_backend() != "cpu", reason="agreement tolerance calibrated on CPU float32"
)


@cpu_only
@pytest.mark.parametrize("mode", ["adaptive", "fixed"])
def test_c_engine_agrees_with_mjx(mode, bench_smoke):
    """Noise off, same start and key: MJX (float32) and the C engine (float64) stay within
    tolerance over the first CHECK_TICKS ticks (640 physics steps of the default model)."""
    rows = {r["mode"]: r for r in c_engine.agreement(LEGS, SETTINGS)}
    r = rows[mode]
    assert r["ticks"] == c_engine.CHECK_TICKS
    for name, tol in c_engine.AGREEMENT_ATOL.items():
        assert r[f"{name}_dev"] <= tol, f"{mode}: max |mjx - c| of {name} = {r[name + '_dev']}"
    assert r["agree_ticks"] == c_engine.CHECK_TICKS


def test_agreement_check_can_fail(bench_smoke):
    """A 10 % different feedback strength on the C engine is caught: the bounds are not vacuous."""
    robot = harness.bench_robot(LEGS)
    c = harness.compile_rollout(LEGS, SETTINGS, 1)
    params = harness.batched(c_engine.agreement_params(robot, "fixed"), 1)
    wrong = dataclasses.replace(
        params,
        controller=harness.batched(ctl.mode_params("fixed", 0.9 * c_engine.CHECK_ALPHA), 1),
    )
    mjx_o = np.asarray(c.fn(params, harness.trial_keys(1)).o)[0]
    c_o = cengine.run_trials(robot, SETTINGS, wrong, harness.trial_keys(1), workers=1).o[0]
    assert np.abs(mjx_o - c_o).max() > 100 * c_engine.AGREEMENT_ATOL["o"]


def test_c_engine_records_do_not_depend_on_the_workers():
    """Trials spread over 2 worker processes (kept for the second call) equal those run in this
    process, with sensor noise on: every trial draws from its own key."""
    robot = harness.bench_robot(LEGS)
    settings = dataclasses.replace(SETTINGS, seconds=0.15)
    params = harness.batched(lp.default_params(robot, joint_jitter=0.02), 3)
    keys = harness.trial_keys(3)
    here = cengine.run_trials(robot, settings, params, keys, workers=1)
    for _ in range(2):  # the second call reuses the pool's workers and their controllers
        spread = cengine.run_trials(robot, settings, params, keys, workers=2)
        for f in dataclasses.fields(lp.Record):
            np.testing.assert_array_equal(
                getattr(spread, f.name), getattr(here, f.name), err_msg=f.name
            )
