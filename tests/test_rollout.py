"""The closed loop on the 6-legged robot: invariants, amputation, and the study's claims.

One compiled program (a batch of four 30 s trials) serves most tests; a second one (a single
trial) checks that vmap over trials equals a loop of single trials.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_legs.core import bodies, metrics, robots
from mjx_legs.core import controller as ctl
from mjx_legs.core import rollout as ro
from mjx_legs.core import sensing as sn
from mjx_legs.core.trial import make_trial

N_LEGS = 6
SETTINGS = ro.Settings(seconds=30.0, record_qpos=True)
T_AMP = 15.0


@pytest.fixture(scope="module")
def robot():
    """The default body and the as-written one, as variants of one program."""
    return robots.load_set(N_LEGS, (bodies.DEFAULT_BODY, "as_written"))


def _params(robot):
    lift = np.zeros(N_LEGS)
    lift[list(robots.parse_legs("L1,R2", N_LEGS))] = 1
    fix = np.zeros(N_LEGS)
    fix[list(robots.parse_legs("L3", N_LEGS))] = 1
    return {
        "adaptive": ro.default_params(robot),
        "none": ro.default_params(robot, controller=ctl.mode_params("none")),
        "lift": ro.default_params(robot, disabled=lift, amputation_time=T_AMP),
        "fix": ro.default_params(
            robot, disabled=fix, amputation_time=T_AMP, amputation_mode=ro.AmputationMode.FIX
        ),
        "as_written": ro.default_params(robot, body=1.0, sensing=sn.AS_WRITTEN),
    }


@pytest.fixture(scope="module")
def batch(robot):
    """Five trials through one jit(vmap(make_trial)): records and metrics, as numpy."""
    rollout = ro.make_rollout(robot, SETTINGS)
    named = _params(robot)
    params = jax.tree.map(lambda *x: jnp.stack(x), *named.values())
    keys = jax.random.split(jax.random.key(0), len(named))
    met, rec = jax.jit(jax.vmap(make_trial(robot, SETTINGS)))(params, keys)
    out = {}
    for i, name in enumerate(named):
        out[name] = (
            jax.tree.map(lambda x, i=i: np.asarray(x[i]), rec),
            {k: np.asarray(v[i]) for k, v in met.items()},
        )
    out["_keys"], out["_params"], out["_rollout"] = keys, named, rollout
    return out


def _theta(rec):
    return -np.arctan2(rec.o[..., 1], rec.o[..., 0])


def test_no_nan_over_30_s(batch):
    for name in ("adaptive", "none", "lift", "fix"):
        rec, met = batch[name]
        for field in dataclasses.fields(rec):
            assert np.all(np.isfinite(getattr(rec, field.name))), f"{name}: NaN in {field.name}"
        assert not met["diverged"] and not met["fell"], name


def test_vmap_equals_loop_of_single_trials(batch):
    single = jax.jit(batch["_rollout"])
    for i, name in enumerate(("adaptive", "none")):
        rec = single(batch["_params"][name], batch["_keys"][i])
        ref = batch[name][0]
        # Same program body, same inputs: a batch axis must not change the physics. Over the
        # first 2 s (54 ticks) trajectories agree to float32 round-off; chaotic contact
        # dynamics may amplify last-bit differences later, so the check stops there.
        k = 54
        np.testing.assert_allclose(rec.pos[:k], ref.pos[:k], atol=1e-4, err_msg=f"{name} pos")
        np.testing.assert_allclose(rec.o[:k], ref.o[:k], atol=1e-4, err_msg=f"{name} o")
        np.testing.assert_allclose(rec.alpha[:k], ref.alpha[:k], atol=1e-6, err_msg=name)


def test_adaptive_legs_leave_phase_and_lock(batch):
    rec, met = batch["adaptive"]
    theta = _theta(rec)
    # From the identical in-phase start, relative phases leave zero...
    rel_end = np.angle(np.exp(1j * (theta[-81:, :1] - theta[-81:])))
    assert np.max(np.abs(np.mean(rel_end, axis=0))) > np.radians(30)
    # ...and lock into a (non-trivial) pattern that holds for 3 s.
    assert np.isfinite(met["gait_time"]) and met["gait_time"] < 25.0
    assert np.min(met["rel_strength_pre"]) > 0.9


def _walks_forward(rec, met):
    assert met["speed_end"] > 0.05, "forward speed over the last 3 s [m/s]"
    assert rec.pos[-1, 0] - rec.pos[0, 0] > 1.0, "net forward displacement over 30 s [m]"


def test_as_written_robot_walks_forward(batch):
    """The sign convention makes the as-written model walk forward once its gait forms."""
    _walks_forward(*batch["as_written"])


@pytest.mark.xfail(
    strict=True,
    reason="the default model walks in either direction from trial to trial (REPORT.md: on 6 "
    "legs 3 of 8 CPU trials walked forward); this trial moves 0.03 m/s",
)
def test_adaptive_robot_walks_forward(batch):
    _walks_forward(*batch["adaptive"])


def test_alpha_is_finite_bounded_and_settles(batch):
    rec, _ = batch["adaptive"]
    p = ctl.default_params()
    # e <= 1 + noise, so alpha can never exceed the steady state of a unit error by much.
    bound = ctl.steady_state_alpha(1.5, p)
    assert np.all(rec.alpha >= 0) and np.all(rec.alpha < bound)
    per_second = rec.alpha.reshape(30, 27, N_LEGS).mean(1)  # (s, L)
    late_drift = np.abs(per_second[-5:].mean(0) - per_second[-10:-5].mean(0))
    assert np.all(late_drift < 0.25 * per_second[-5:].mean(0)), "alpha still drifting"


def test_without_feedback_legs_stay_in_phase(batch):
    rec, met = batch["none"]
    np.testing.assert_array_equal(rec.alpha, 0.0)
    # Identical controllers with no input stay identical, bit for bit.
    np.testing.assert_array_equal(rec.o, np.broadcast_to(rec.o[:, :1], rec.o.shape))
    assert not np.isfinite(met["gait_time"])
    assert metrics.GAIT_CLASSES[int(met["gait_class_end"])] == "in_phase"


@pytest.mark.parametrize("name", ["adaptive", "as_written"])
def test_forward_model_expects_contact_when_foot_is_down(batch, name):
    rec, _ = batch[name]
    late = slice(10 * 27, None)
    g, c = rec.expected[late], rec.contact[late]
    assert g[c].mean() > 0.7, "G is high while the foot is measured on the ground"
    if name == "as_written":
        # By the study's definition G is also 1 while a lifted leg is being lowered (the second
        # half of swing), so it is high most of the cycle: with the as-written position servos
        # it is not *less* likely with contact. The lab's velocity servos lag the command (time
        # constant 2 / maxVel = 0.19 s), so a foot is still down when its lift starts: there
        # G is lower with contact than without (0.73 against 0.85 in this trial).
        assert g[c].mean() >= g[~c].mean()


def test_swing_moves_foot_forward_stance_backward(batch, robot):
    rec, _ = batch["adaptive"]
    late = slice(10 * 27, None)
    tc = rec.qpos[late][
        :, robot.members[0].leg_qpos_adr[:, 0]
    ]  # (T, L) [rad], positive = foot forward
    dtc = np.diff(tc, axis=0)
    c = rec.contact[late][1:]  # measured: the foot is on the ground
    assert dtc[~c].mean() > 0, "TC moves the foot forward while it is in the air (swing)"
    assert dtc[c].mean() < 0, "TC moves the foot backward while it is on the ground (stance)"


@pytest.mark.parametrize("name, legs", [("lift", "L1,R2"), ("fix", "L3")])
def test_disabled_legs_freeze(batch, robot, name, legs):
    rec, met = batch[name]
    idx = list(robots.parse_legs(legs, N_LEGS))
    after = SETTINGS.record_times() >= T_AMP
    first = np.argmax(after)
    assert not rec.active[after][:, idx].any() and rec.active[~after].all()
    # Frozen learner: alpha constant from the amputation on.
    a = rec.alpha[after][:, idx]
    np.testing.assert_array_equal(a, np.broadcast_to(rec.alpha[first][idx], a.shape))
    # Frozen controller state: the CPG output does not move.
    o = rec.o[after][:, idx]
    np.testing.assert_array_equal(o, np.broadcast_to(rec.o[first][idx], o.shape))
    q = rec.qpos[:, robot.members[0].leg_qpos_adr[idx]]  # (T, k, 3)
    settle = first + 27  # one second for the servos to reach the posture
    if name == "lift":
        want = ctl.command_to_angle(jnp.asarray(ro.LIFT_COMMAND), robot.members[0].joint_ranges)
        np.testing.assert_allclose(q[settle:], np.broadcast_to(want, q[settle:].shape), atol=0.1)
        # A lifted foot stays clear of the ground (it may brush it when the body rolls
        # toward the missing legs).
        touching = rec.contact[settle:, idx].mean()
        assert touching < 0.05, f"lifted feet touch the ground {touching:.1%} of the time"
    else:
        # Fixed in place: the joints hold still within the servo's compliance under load. The
        # lab's velocity servo yields until power tanh(|e|) carries the load: a 10-20 N m stance
        # torque on its 163 N m gives |e| <= atanh(0.12) x half the 150-degree range = 0.16
        # rad, so the joint's range of motion stays within twice that, 0.32 rad (the position
        # servo of the as-written body held 0.1 rad).
        assert np.ptp(q[settle:], axis=0).max() < 0.32
    # The remaining legs still run and their learners keep adapting.
    rest = [i for i in range(N_LEGS) if i not in idx]
    assert np.ptp(rec.alpha[after][:, rest], axis=0).min() > 0
    assert np.isfinite(met["speed_end"])


@pytest.mark.slow
def test_record_stride_subsamples_the_same_trajectory():
    robot = robots.load_robot(4)
    params, key = ro.default_params(robot), jax.random.key(3)
    every = jax.jit(ro.make_rollout(robot, ro.Settings(seconds=1.0)))(params, key)
    third = jax.jit(ro.make_rollout(robot, ro.Settings(seconds=1.0, record_every=3)))(params, key)
    assert third.pos.shape == (9, 3)
    # Different loop structure, same arithmetic: equal up to float32 round-off over 1 s.
    np.testing.assert_allclose(third.pos, every.pos[2::3], atol=1e-4)
    np.testing.assert_allclose(third.alpha, every.alpha[2::3], atol=1e-5)
    np.testing.assert_array_equal(third.active, every.active[2::3])


def test_body_variants_share_one_program_and_match_single_programs():
    """A RobotSet stacks its variants' models: each trial's variant runs as in its own
    program (the same physics to round-off), and structure-changing variants are refused."""
    settings = ro.Settings(seconds=0.5)
    bodies = ("as_written", "lab")
    rs = robots.load_set(4, bodies)
    together = jax.jit(jax.vmap(ro.make_rollout(rs, settings)))
    params = [
        ro.default_params(rs, body=float(i), joint_jitter=0.02, noise_std=0.0)
        for i in range(len(bodies))
    ]
    keys = jax.random.split(jax.random.key(3), len(bodies))
    both = together(jax.tree.map(lambda *x: jnp.stack(x), *params), keys)
    for i, body in enumerate(bodies):
        alone = jax.jit(ro.make_rollout(robots.load_robot(4, body), settings))
        rec = alone(dataclasses.replace(params[i], body=jnp.float32(0)), keys[i])
        for name in ("pos", "o", "load", "feedback"):
            np.testing.assert_allclose(
                np.asarray(getattr(both, name))[i], np.asarray(getattr(rec, name)),
                rtol=1e-4, atol=1e-5, err_msg=f"{body}: {name}",
            )  # fmt: skip
    # The variants differ: heavier legs change the trajectory.
    assert not np.allclose(np.asarray(both.pos)[0], np.asarray(both.pos)[1], atol=1e-3)
    with pytest.raises(ValueError, match="one leg count"):
        robots.RobotSet((robots.load_robot(4), robots.load_robot(6)))
    from mujoco import mjx

    with pytest.raises(ValueError, match="static MJX field"):
        ro.stack_models([mjx.put_model(robots.load_robot(n).mj_model) for n in (4, 6)])
