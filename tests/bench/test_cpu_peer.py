"""benchmarks/cpu_peer.py and peer_compare.py: the C-engine peer computes what MJX does, its
agreement check can fail, and its results do not depend on threads or processes."""

import dataclasses

import jax
import numpy as np
import pytest

from benchmarks import cpu_peer, harness, peer_compare
from mjx_legs.core import controller as ctl
from mjx_legs.core import rollout as rl
from tests.programs import BENCH_LEGS as LEGS
from tests.programs import BENCH_SETTINGS as SETTINGS

# The agreement bounds were measured with XLA:CPU float32; a GPU has other round-off (and may
# use TF32 matmuls), so there the harness reports the agreement instead of a test asserting it.
cpu_only = pytest.mark.skipif(
    jax.default_backend() != "cpu", reason="agreement tolerance calibrated on CPU float32"
)


@cpu_only
@pytest.mark.parametrize("mode", ["adaptive", "fixed"])
def test_peer_agrees_with_mjx(mode):
    """Noise off, same start: MJX (float32) and the C engine (float64) stay within tolerance.

    10 ticks (640 physics steps): long enough that the fixed-alpha run feeds every foot load
    into the CPG and the body moves, short enough that float32 round-off has not yet been
    amplified by a contact event into a different trajectory. See peer_compare.AGREEMENT_ATOL for
    the measured deviations and why the bounds are what they are.
    """
    rows = {r["mode"]: r for r in peer_compare.agreement(LEGS, SETTINGS)}
    r = rows[mode]
    assert r["ticks"] == peer_compare.CHECK_TICKS
    for name, tol in peer_compare.AGREEMENT_ATOL.items():
        assert r[f"{name}_dev"] <= tol, f"{mode}: max |mjx - peer| of {name} = {r[name + '_dev']}"
    assert r["agree_ticks"] == peer_compare.CHECK_TICKS


def test_agreement_check_can_fail():
    """A 10 % different feedback strength in the peer is caught: the bounds are not vacuous."""
    robot = cpu_peer.load_robot(LEGS)  # the peer's (as-written) body
    c = harness.compile_rollout(LEGS, SETTINGS, 1)
    params = cpu_peer.peer_params(
        robot,
        noise_std=0.0,
        controller=ctl.mode_params("fixed", alpha_fixed=peer_compare.CHECK_ALPHA),
    )
    wrong = dataclasses.replace(
        params, controller=ctl.mode_params("fixed", alpha_fixed=0.9 * peer_compare.CHECK_ALPHA)
    )
    mjx_o = np.asarray(c.fn(harness.batched(params, 1), harness.trial_keys(1)).o)[0]
    peer_o = cpu_peer.run_peer(robot, SETTINGS, wrong, [0]).record.o[0]
    assert np.abs(mjx_o - peer_o).max() > 100 * peer_compare.AGREEMENT_ATOL["o"]


def test_peer_does_not_depend_on_threads():
    robot = cpu_peer.load_robot(LEGS)  # the peer's (as-written) body
    params = cpu_peer.peer_params(robot)  # with sensor noise: per-trial streams must follow trials
    one = cpu_peer.run_peer(robot, SETTINGS, params, range(3), 1).record
    two = cpu_peer.run_peer(robot, SETTINGS, params, range(3), 2).record
    for f in dataclasses.fields(rl.Record):
        np.testing.assert_array_equal(getattr(one, f.name), getattr(two, f.name), err_msg=f.name)


def test_process_peer_runs_the_same_trials():
    """The process-pool peer splits trials over workers; each trial is the thread peer's."""
    robot = cpu_peer.load_robot(LEGS)  # the peer's (as-written) body
    params = cpu_peer.peer_params(robot)
    ref = cpu_peer.run_peer(robot, SETTINGS, params, range(3), 1).record
    runs = cpu_peer.run_peer_processes(LEGS, SETTINGS, params, range(3), 2, repeats=2)
    assert len(runs) == 2
    for r in runs:
        assert (r.n_trials, r.n_threads) == (3, 2) and r.wall_s > 0 and r.cpu_s > 0
        for f in dataclasses.fields(rl.Record):
            np.testing.assert_array_equal(getattr(r.record, f.name), getattr(ref, f.name), f.name)
