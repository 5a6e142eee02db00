"""Each controller equation (model.md §1) against the numpy reference (tests/reference.py),
one leg and trials x legs at once, and the controller's invariants."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_legs.core import controller as ctl
from tests import reference

RNG = np.random.default_rng(0)
TOL = dict(rtol=1e-5, atol=1e-6)


def test_reference_defaults_and_start_are_the_controllers():
    """The reference's parameters default to the controller's, and both start legs alike."""
    assert reference.NpControllerParams() == reference.NpControllerParams.of(ctl.default_params())
    start, ref = ctl.init_leg_state(), reference.np_init_state()
    for f in dataclasses.fields(ctl.LegState):
        np.testing.assert_allclose(getattr(start, f.name), getattr(ref, f.name), **TOL)
    legs = reference.np_init_state(3, 4)  # trials x legs: every leg starts the same
    assert legs.o.shape == (3, 4, 2) and legs.f_pred.shape == (3, 4)
    np.testing.assert_array_equal(legs.ctr_cmd, ref.ctr_cmd)


def test_cpg_step_matches_numpy():
    for _ in range(50):
        a, o = RNG.normal(size=2), RNG.uniform(-1, 1, 2)
        alpha, F = RNG.uniform(0, 1), RNG.uniform(0, 1.2)
        ja, jo = jax.jit(ctl.cpg_step)(jnp.asarray(a), jnp.asarray(o), alpha, F)
        ra, ro = reference.np_cpg_step(a, o, alpha, F)
        np.testing.assert_allclose(ja, ra, **TOL, err_msg="a(t+1)")
        np.testing.assert_allclose(jo, ro, **TOL, err_msg="o(t+1)")


def test_motor_commands_match_numpy():
    for _ in range(50):
        o, psi = RNG.uniform(-1, 1, 2), RNG.uniform(-1, 1)
        jpsi, jcmd = jax.jit(ctl.motor_commands)(jnp.asarray(o), psi)
        rpsi, rcmd = reference.np_motor_commands(o, psi)
        np.testing.assert_allclose(jpsi, rpsi, **TOL, err_msg="psi")
        np.testing.assert_allclose(jcmd, rcmd, **TOL, err_msg="TC, CTr, FTi")


def test_command_to_angle_maps_range_linearly():
    ranges = np.radians([[-70, 70], [-75, 75], [20, 130]])
    for cmd, want in [((-1, -1, -1), ranges[:, 0]), ((1, 1, 1), ranges[:, 1])]:
        np.testing.assert_allclose(ctl.command_to_angle(jnp.array(cmd), ranges), want, **TOL)
    np.testing.assert_allclose(
        ctl.command_to_angle(jnp.zeros(3), ranges), ranges.mean(1), **TOL, err_msg="centre"
    )


def test_forward_model_error_and_learner_match_numpy():
    p = ctl.default_params()
    for _ in range(50):
        fp, g, F = RNG.uniform(0, 1), float(RNG.integers(0, 2)), RNG.uniform(-0.2, 1.2)
        df, ds, e = RNG.uniform(0, 0.1), RNG.uniform(0, 0.1), RNG.uniform(0, 1)
        np.testing.assert_allclose(ctl.forward_model_step(fp, g, 0.5), 0.5 * g + 0.5 * fp, **TOL)
        np.testing.assert_allclose(ctl.prediction_error(fp, F), abs(fp - F), **TOL)
        np.testing.assert_allclose(ctl.prediction_error(fp, F, 1.0), F - fp, **TOL)
        jf, js = ctl.learner_step(df, ds, e, p)
        np.testing.assert_allclose(jf, 0.57 * df + 0.005 * e, **TOL, err_msg="Df")
        np.testing.assert_allclose(js, 0.992 * ds + 0.0004 * e, **TOL, err_msg="Ds")


def test_expected_contact_is_high_while_lowering_or_holding():
    assert ctl.expected_contact(-0.4, -0.4) == 1.0  # holding stance
    assert ctl.expected_contact(0.1, 0.3) == 1.0  # lowering
    assert ctl.expected_contact(0.3, 0.1) == 0.0  # lifting


def test_leg_step_trajectory_matches_numpy():
    p = ctl.default_params()
    state = ctl.init_leg_state()
    ref = reference.NpLegState(
        **{
            f.name: np.asarray(getattr(state, f.name), np.float64)
            for f in dataclasses.fields(state)
        }
    )
    np_p = reference.NpControllerParams.of(p)
    step = jax.jit(ctl.leg_step)
    for _ in range(200):
        # The CPG's feedback and the error's load differ (lab sensing: -0.5 in the air).
        F = RNG.uniform(0, 1)
        fb = 3 * F - 0.5
        state, cmd, sig = step(state, jnp.float32(fb), jnp.float32(F), p)
        ref, rcmd, rsig = reference.np_leg_step(ref, fb, F, np_p)
        np.testing.assert_allclose(cmd, rcmd, rtol=1e-4, atol=1e-4, err_msg="commands")
        np.testing.assert_allclose(sig.alpha, rsig["alpha"], rtol=1e-4, atol=1e-6, err_msg="alpha")
    np.testing.assert_allclose(state.d_slow, ref.d_slow, rtol=1e-3, err_msg="Ds after 200 ticks")


def test_numpy_controller_matches_controller():
    """The reference vectorized over trials x legs (as the C-engine peer runs it) against
    ctl.leg_step, leg by leg."""
    rng = np.random.default_rng(0)
    for cp in (ctl.default_params(), ctl.mode_params("fixed", alpha_fixed=0.3)):
        n, legs = 3, 4
        s = reference.NpLegState(
            a=rng.normal(size=(n, legs, 2)),
            o=rng.uniform(-1, 1, (n, legs, 2)),
            psi=rng.uniform(-1, 1, (n, legs)),
            ctr_cmd=rng.uniform(-0.4, 0.4, (n, legs)),
            f_pred=rng.uniform(0, 1, (n, legs)),
            d_fast=rng.uniform(0, 0.05, (n, legs)),
            d_slow=rng.uniform(0, 0.05, (n, legs)),
        )
        load = rng.uniform(-0.2, 1.2, (n, legs))
        new, cmd, sig = reference.np_leg_step(s, load, load, reference.NpControllerParams.of(cp))
        step = jax.jit(ctl.leg_step)
        for i in range(n):
            for j in range(legs):
                st = ctl.LegState(
                    **{f.name: getattr(s, f.name)[i, j] for f in dataclasses.fields(ctl.LegState)}
                )
                jnew, jcmd, jsig = step(st, load[i, j], load[i, j], cp)
                np.testing.assert_allclose(jcmd, cmd[i, j], rtol=1e-5, atol=1e-6, err_msg="cmd")
                for f in dataclasses.fields(ctl.LegState):
                    np.testing.assert_allclose(
                        getattr(jnew, f.name),
                        getattr(new, f.name)[i, j],
                        rtol=1e-5,
                        atol=1e-6,
                        err_msg=f.name,
                    )
                for k in ("alpha", "error", "expected"):
                    np.testing.assert_allclose(
                        getattr(jsig, k), sig[k][i, j], rtol=1e-5, atol=1e-6, err_msg=k
                    )


def free_run_phase(mi, steps):
    """Phase atan2(o2, o1) of the jitted CPG with F = 0, (steps,)."""

    def tick(o, _):
        _, o = ctl.cpg_step(o, o, 0.0, 0.0, mi)  # a is unused when F = 0
        return o, jnp.arctan2(o[1], o[0])

    _, ph = jax.lax.scan(tick, jnp.zeros(2), None, steps)
    return np.unwrap(np.asarray(ph, np.float64))


def test_free_running_cpg_runs_at_1p4_hz():
    ph = free_run_phase(ctl.MI, 3000)
    cycles = abs(ph[-1] - ph[1000]) / (2 * np.pi)
    freq = cycles / (1999 / ctl.CONTROL_HZ)
    assert freq == pytest.approx(1.4, rel=0.02)
    # The phase decreases: the metrics' "advancing phase" is -atan2(o2, o1).
    assert ph[-1] < ph[1000]
    assert ctl.free_running_period() == pytest.approx(27 / 1.4, rel=0.02)


def test_mi_018_runs_slower():
    # The lab's MI = 0.18 gives about 30 steps a cycle.
    assert ctl.free_running_period(0.18) == pytest.approx(30, rel=0.05)


def run_learner(p, errors, d0=(0.0, 0.0)):
    def tick(d, e):
        d = ctl.learner_step(*d, e, p)
        return d, d[0] + d[1]

    _, alpha = jax.lax.scan(tick, tuple(jnp.float32(x) for x in d0), jnp.asarray(errors))
    return np.asarray(alpha)


def test_learner_steady_state_for_constant_error():
    p = ctl.default_params()
    alpha = run_learner(p, np.full(3000, 0.3, np.float32))
    want = 0.3 * (0.0004 / (1 - 0.992) + 0.005 / (1 - 0.57))
    assert alpha[-1] == pytest.approx(want, rel=1e-3)
    assert ctl.steady_state_alpha(0.3, p) == pytest.approx(want)
    # Slow time constant 1 / (1 - As) = 125 steps: after 125 steps the slow part is 63 % there.
    slow = run_learner(dataclasses.replace(p, b_fast=0.0), np.full(125, 0.3, np.float32))
    assert slow[-1] == pytest.approx(0.3 * 0.05 * (1 - 0.992**125), rel=1e-3)


def test_zero_learning_rate_leaves_alpha_unchanged():
    errors = RNG.uniform(0, 1, 500).astype(np.float32)
    p = ctl.ControllerParams(b_slow=0.0, b_fast=0.0)
    np.testing.assert_array_equal(run_learner(p, errors), 0.0)
    # With no leak either (A = 1), any starting alpha is kept exactly.
    p = ctl.ControllerParams(a_slow=1.0, a_fast=1.0, b_slow=0.0, b_fast=0.0)
    np.testing.assert_allclose(run_learner(p, errors, (0.01, 0.02)), 0.03, rtol=1e-6)


def test_learner_modes_are_traced_numbers():
    fixed = ctl.mode_params("fixed", alpha_fixed=0.07)
    none = ctl.mode_params(ctl.LearnerMode.NONE)
    slow = ctl.mode_params("slow_only")
    fast = ctl.mode_params("fast_only")
    assert (fixed.learn, fixed.alpha_fixed) == (0.0, 0.07)
    assert (none.learn, none.alpha_fixed) == (0.0, 0.0)
    assert (slow.b_fast, fast.b_slow) == (0.0, 0.0)
    s = dataclasses.replace(ctl.init_leg_state(), d_fast=jnp.float32(0.5))
    assert float(ctl.alpha_of(s, fixed)) == pytest.approx(0.07)
    assert float(ctl.alpha_of(s, ctl.default_params())) == pytest.approx(0.5)
    # All modes share one compiled function: the mode is data, not a Python branch.
    traces = []

    @jax.jit
    def step(state, load, p):
        traces.append(1)  # runs once per trace
        return ctl.leg_step(state, load, load, p)

    state = ctl.init_leg_state()
    for p in (fixed, none, slow, fast, ctl.default_params()):
        step(state, jnp.float32(0.5), jax.tree.map(jnp.float32, p))
    assert len(traces) == 1


def test_no_feedback_keeps_identical_legs_identical():
    # Two legs with different loads but alpha = 0 stay exactly in phase.
    p = jax.tree.map(jnp.float32, ctl.mode_params("none"))
    step = jax.jit(jax.vmap(ctl.leg_step, in_axes=(0, 0, 0, None)))
    legs = jax.vmap(lambda _: ctl.init_leg_state())(jnp.arange(2))
    for _ in range(100):
        load = jnp.asarray(RNG.uniform(0, 1, 2), jnp.float32)
        legs, _, _ = step(legs, 3 * load - 0.5, load, p)
    np.testing.assert_array_equal(legs.o[0], legs.o[1])
