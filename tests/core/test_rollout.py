"""mjx_legs.core.rollout: the closed loop on the 6-legged robot.

Invariants (no NaN, vmap equals single trials, body variants as their own programs, the record
stride), amputation (disabled legs freeze), the gait's emergence, and the physics timestep. The
batch of 30 s trials is the session's shared ``closed_loop`` (tests/programs.py); the programs
compiled here are the single-trial ones the comparisons need.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_legs.core import controller as ctl
from mjx_legs.core import gaits, robots
from mjx_legs.core import loop as lp
from mjx_legs.core import rollout as ro
from tests.programs import LOOP_LEGS, LOOP_SETTINGS, T_AMP

N_LEGS = LOOP_LEGS
SETTINGS = LOOP_SETTINGS
TICKS_PER_S = 27


def _theta(rec):
    return -np.arctan2(rec.o[..., 1], rec.o[..., 0])


STRIDE = 3  # record_every of the default body's single-trial program
# [s] the single-trial programs' horizon: the comparisons stop at 1 s (sensor noise is drawn per
# tick index, so a shorter trial is the first second of the long one)
SINGLE_SECONDS = 1


@pytest.fixture(scope="module")
def single(closed_loop):
    """Each body variant's own single-trial program (no vmap, no RobotSet) on the shared batch's
    "adaptive" (default body, recording every STRIDE-th tick) and "as_written" rows: {row:
    record} of SINGLE_SECONDS. Against the batch they check vmap, the stacked models and the
    record stride."""
    out = {}
    for name, body, every in (("adaptive", 0, STRIDE), ("as_written", 1, 1)):
        params, key = closed_loop["_rows"][name]
        robot = robots.load_robot(N_LEGS, closed_loop["_robot"].members[body].body)
        settings = dataclasses.replace(SETTINGS, seconds=SINGLE_SECONDS, record_every=every)
        alone = jax.jit(ro.make_rollout(robot, settings))
        out[name] = jax.device_get(alone(dataclasses.replace(params, body=jnp.float32(0)), key))
    return out


def _frames(rec, name):
    """The batch record's frames at the single-trial program's record times."""
    return jax.tree.map(lambda x: x[STRIDE - 1 :: STRIDE], rec) if name == "adaptive" else rec


# --- Invariants -------------------------------------------------------------------------------


def test_no_nan_over_30_s(closed_loop):
    for name in ("adaptive", "none", "lift", "fix"):
        rec, met = closed_loop[name]
        for field in dataclasses.fields(rec):
            assert np.all(np.isfinite(getattr(rec, field.name))), f"{name}: NaN in {field.name}"
        assert not met["diverged"] and not met["fell"], name


def test_vmap_equals_loop_of_single_trials(closed_loop, single):
    """A batch axis and a RobotSet's stacked models do not change the physics: each row of the
    batched body-variant program equals its body's own single-trial program."""
    for name in ("adaptive", "as_written"):
        rec, ref = single[name], _frames(closed_loop[name][0], name)
        per_s = rec.pos.shape[0] // SINGLE_SECONDS  # records per second
        # Over the first second (27 ticks, 1728 physics steps) trajectories agree to float32
        # round-off; chaotic contact dynamics amplify last-bit differences later (by 2 s the
        # root of the rigid-bodied default drifts by a few 1e-4 m), so the check stops there.
        k = per_s
        np.testing.assert_allclose(rec.pos[:k], ref.pos[:k], atol=1e-4, err_msg=f"{name} pos")
        np.testing.assert_allclose(rec.o[:k], ref.o[:k], atol=1e-4, err_msg=f"{name} o")
        np.testing.assert_allclose(rec.alpha[:k], ref.alpha[:k], atol=1e-6, err_msg=name)
        # over the first 0.5 s, every signal to 1e-4 relative
        k = per_s // 2
        for f in ("pos", "o", "load", "feedback"):
            np.testing.assert_allclose(
                getattr(rec, f)[:k], getattr(ref, f)[:k], rtol=1e-4, atol=1e-5,
                err_msg=f"{name}: {f}",
            )  # fmt: skip


def test_body_variants_differ_and_structure_changes_are_refused(closed_loop):
    """The as-written body's lighter legs and position servos give another trajectory; a
    RobotSet only stacks variants of one MJX structure."""
    a, b = closed_loop["adaptive"][0], closed_loop["as_written"][0]
    assert not np.allclose(a.pos[:TICKS_PER_S], b.pos[:TICKS_PER_S], atol=1e-3)
    with pytest.raises(ValueError, match="one leg count"):
        robots.RobotSet((robots.load_robot(4), robots.load_robot(6)))
    from mujoco import mjx

    with pytest.raises(ValueError, match="static MJX field"):
        ro.stack_models([mjx.put_model(robots.load_robot(n).mj_model) for n in (4, 6)])


def test_record_stride_subsamples_the_same_trajectory(closed_loop, single):
    """record_every=STRIDE keeps every STRIDE-th frame of the same trajectory (first second):
    the strided single-trial program against the batch's every frame."""
    third, every = single["adaptive"], closed_loop["adaptive"][0]
    assert third.pos.shape == (SINGLE_SECONDS * TICKS_PER_S // STRIDE, 3)
    k = TICKS_PER_S // STRIDE
    # Different loop structure, same arithmetic: equal up to float32 round-off over 1 s.
    np.testing.assert_allclose(
        third.pos[:k], every.pos[STRIDE - 1 : TICKS_PER_S : STRIDE], atol=1e-4
    )
    np.testing.assert_allclose(
        third.alpha[:k], every.alpha[STRIDE - 1 : TICKS_PER_S : STRIDE], atol=1e-5
    )
    end = SINGLE_SECONDS * TICKS_PER_S
    np.testing.assert_array_equal(third.active, every.active[STRIDE - 1 : end : STRIDE])


def test_alpha_is_finite_bounded_and_settles(closed_loop):
    rec, _ = closed_loop["adaptive"]
    p = ctl.default_params()
    # e <= 1 + noise, so alpha can never exceed the steady state of a unit error by much.
    bound = ctl.steady_state_alpha(1.5, p)
    assert np.all(rec.alpha >= 0) and np.all(rec.alpha < bound)
    per_second = rec.alpha.reshape(30, TICKS_PER_S, N_LEGS).mean(1)  # (s, L)
    late_drift = np.abs(per_second[-5:].mean(0) - per_second[-10:-5].mean(0))
    assert np.all(late_drift < 0.25 * per_second[-5:].mean(0)), "alpha still drifting"


# --- The gait ---------------------------------------------------------------------------------


def test_adaptive_legs_leave_phase_and_lock(closed_loop):
    rec, met = closed_loop["adaptive"]
    theta = _theta(rec)
    # From the identical in-phase start, relative phases leave zero...
    rel_end = np.angle(np.exp(1j * (theta[-81:, :1] - theta[-81:])))
    assert np.max(np.abs(np.mean(rel_end, axis=0))) > np.radians(30)
    # ...and lock into a (non-trivial) pattern that holds for 3 s.
    assert np.isfinite(met["gait_time"]) and met["gait_time"] < 25.0
    assert np.min(met["rel_strength_pre"]) > 0.9


def _walks_forward(rec, met):
    """Walking forward: along the body's own heading (it may turn while it walks)."""
    assert met["walk_speed_end"] > 0.05, "walking speed over the last 3 s [m/s]"
    step = np.diff(rec.pos[:, :2], axis=0)
    heading = np.stack([np.cos(rec.yaw[1:]), np.sin(rec.yaw[1:])], axis=-1)
    assert np.sum(step * heading) > 1.0, "distance walked along the heading over 30 s [m]"


def test_as_written_robot_walks_forward(closed_loop):
    """The sign convention makes the as-written model walk forward once its gait forms."""
    _walks_forward(*closed_loop["as_written"])


def test_adaptive_robot_walks_forward(closed_loop):
    """... and the default model (at the converged physics every one of 32 intact trials of
    the convergence study walked forward, REPORT.md §4)."""
    _walks_forward(*closed_loop["adaptive"])


def test_without_feedback_legs_stay_in_phase(closed_loop):
    rec, met = closed_loop["none"]
    np.testing.assert_array_equal(rec.alpha, 0.0)
    # Identical controllers with no input stay identical, bit for bit.
    np.testing.assert_array_equal(rec.o, np.broadcast_to(rec.o[:, :1], rec.o.shape))
    assert not np.isfinite(met["gait_time"])
    assert gaits.GAIT_CLASSES[int(met["gait_class_end"])] == "in_phase"


@pytest.mark.parametrize("name", ["adaptive", "as_written"])
def test_forward_model_expects_contact_when_foot_is_down(closed_loop, name):
    rec, _ = closed_loop[name]
    late = slice(10 * TICKS_PER_S, None)
    g, c = rec.expected[late], rec.contact[late]
    # More often 1 than 0 while the foot is down: the sign convention is right (the opposite
    # one makes G = 1 while the command lifts the leg, i.e. mostly in the air). By the study's
    # definition G is also 1 while a lifted leg is being lowered (the second half of swing),
    # and the lab's velocity servos lag the command (time constant 2 / maxVel = 0.19 s), so a
    # foot is still down when its lift command starts, where G = 0: with them G is 1 in about
    # 0.7 of the stance records (REPORT.md), not in nearly all.
    assert g[c].mean() > 0.6, "G is high while the foot is measured on the ground"
    if name == "as_written":
        # With the as-written position servos, which follow the command closely, G is not
        # *less* likely with contact; with the lab's servos it is (the lag above).
        assert g[c].mean() >= g[~c].mean()


def test_swing_moves_foot_forward_stance_backward(closed_loop):
    rec, _ = closed_loop["adaptive"]
    robot = closed_loop["_robot"]
    late = slice(10 * TICKS_PER_S, None)
    tc = rec.qpos[late][:, robot.members[0].leg_qpos_adr[:, 0]]  # (T, L) [rad], + = forward
    dtc = np.diff(tc, axis=0)
    c = rec.contact[late][1:]  # measured: the foot is on the ground
    assert dtc[~c].mean() > 0, "TC moves the foot forward while it is in the air (swing)"
    assert dtc[c].mean() < 0, "TC moves the foot backward while it is on the ground (stance)"


# --- Amputation -------------------------------------------------------------------------------


@pytest.mark.parametrize("name, legs", [("lift", "L1,R2"), ("fix", "L3")])
def test_disabled_legs_freeze(closed_loop, name, legs):
    rec, met = closed_loop[name]
    robot = closed_loop["_robot"]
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
    settle = first + TICKS_PER_S  # one second for the servos to reach the posture
    if name == "lift":
        want = ctl.command_to_angle(jnp.asarray(lp.LIFT_COMMAND), robot.members[0].joint_ranges)
        np.testing.assert_allclose(q[settle:], np.broadcast_to(want, q[settle:].shape), atol=0.1)
        # A lifted foot stays clear of the ground (it may brush it when the body rolls
        # toward the missing legs).
        touching = rec.contact[settle:, idx].mean()
        assert touching < 0.05, f"lifted feet touch the ground {touching:.1%} of the time"
    else:
        # Fixed in place: the joints hold still within the servo's compliance under load. The
        # lab's velocity servo yields until power tanh(|e|) carries the load: a 10-20 N m stance
        # torque on its 163 N m gives |e| <= atanh(0.12) x half the 150-degree range = 0.16
        # rad, so the joint's range of motion stays within twice that, 0.32 rad.
        assert np.ptp(q[settle:], axis=0).max() < 0.32
    # The remaining legs still run and their learners keep adapting.
    rest = [i for i in range(N_LEGS) if i not in idx]
    assert np.ptp(rec.alpha[after][:, rest], axis=0).min() > 0
    assert np.isfinite(met["speed_end"])


# --- The physics timestep ---------------------------------------------------------------------
# The default physics (explicit servo scheme, 64 substeps per 1/27 s tick: dt = 0.579 ms) meets
# the convergence criterion of docs/model.md §4.1 (32 trials per robot, sweeps/convergence.py).
# This check repeats it small: the same intact trials on the C engine at the default step and
# at half of it, with tolerances wider than the criterion's for the smaller sample.
CONVERGENCE_TRIALS = 12
CONVERGENCE_SECONDS = 20.0
DUTY_TOL = 0.03  # mean duty factor (criterion: 0.02 at 32 trials)
SPEED_TOL = 0.08  # [m/s] mean walking speed (criterion: 0.05)
FORMED_TOL_S = 1.5  # [s] median gait-formed time (criterion: 1.0)


def test_default_timestep():
    assert lp.Settings.substeps == 64 and lp.Settings.servo_scheme == "explicit"
    assert lp.Settings().timestep == pytest.approx(1 / (27 * 64))


@pytest.fixture(scope="module")
def default_and_fine():
    """Metrics of CONVERGENCE_TRIALS intact trials (the study's randomization) of the default
    6-legged robot on the C engine, at the default step and at half of it."""
    from mjx_legs.core import engines
    from mjx_legs.study import presets, provenance
    from mjx_legs.study import table as tb

    study = presets.with_trials(presets.preset("paper", "intact", robots=(N_LEGS,)),
                                CONVERGENCE_TRIALS)  # fmt: skip
    rows = tb.expand(study, N_LEGS)
    robot = robots.load_set(N_LEGS, rows.bodies)
    params = jax.tree.map(np.asarray, rows.params())
    keys = provenance.trial_keys(study.seed, rows.trial)
    out = []
    for substeps in (lp.Settings.substeps, 2 * lp.Settings.substeps):
        settings = lp.Settings(seconds=CONVERGENCE_SECONDS, substeps=substeps)
        rec = engines.get("c").run_trials(robot, settings, params, keys)
        met = engines.record_metrics(settings)(rec, params.disabled, params.amputation_time)
        out.append(jax.tree.map(np.asarray, met))
    return out


@pytest.mark.slow
def test_the_default_physics_converges(default_and_fine):
    default, fine = default_and_fine
    duty = default["duty_end"].mean() - fine["duty_end"].mean()
    assert abs(duty) <= DUTY_TOL, (default["duty_end"].mean(1), fine["duty_end"].mean(1))
    speed = default["walk_speed_end"].mean() - fine["walk_speed_end"].mean()
    assert abs(speed) <= SPEED_TOL, (default["walk_speed_end"], fine["walk_speed_end"])
    assert np.isfinite(default["gait_time"]).all() and np.isfinite(fine["gait_time"]).all()
    formed = np.median(default["gait_time"]) - np.median(fine["gait_time"])
    assert abs(formed) <= FORMED_TOL_S, (default["gait_time"], fine["gait_time"])
