"""Robot models: generator, committed files, standing, and MJX against the MuJoCo C engine."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_legs.core import bodies, mjcf, robots
from mjx_legs.core.robots import STUDY_ROBOTS
from mjx_legs.core.servo import hold, servo_command


@pytest.mark.parametrize("body", robots.COMMITTED_BODIES)
@pytest.mark.parametrize("n", STUDY_ROBOTS)
def test_committed_model_matches_generator(n, body):
    assert robots.model_path(n, body).read_text() == mjcf.generate_mjcf(n, body), (
        f"{robots.model_path(n, body)} is stale: run `python -m mjx_legs.core.robots` to regenerate"
    )


def test_body_variant_names():
    assert bodies.body_ingredients("as_written") == frozenset()
    assert bodies.body_ingredients("lab") == frozenset(bodies.BODY_INGREDIENTS)
    assert bodies.body_ingredients("lab-servo-contact") == {"legs", "body_joint"}
    assert bodies.body_ingredients("as_written+servo") == {"servo"}
    # canonical names: one name per set of ingredients
    for name in ("as_written+legs+servo+contact", "lab-body_joint"):
        assert bodies.body_name(bodies.body_ingredients(name)) == "lab-body_joint"
    assert bodies.body_name(set()) == "as_written" and bodies.body_name({"servo"}) == (
        "as_written+servo"
    )
    for bad, match in (("labx", "must start with"), ("lab-wheels", "unknown body ingredient")):
        with pytest.raises(ValueError, match=match):
            robots.load_robot(6, bad)


def test_lab_body_follows_the_lab_code():
    """The lab's masses and servo (millipede.cpp): ~0.95 kg links, 0.2 kg feet, ~163 N m."""
    lab = bodies.LAB_BODY
    for f in ("shoulder_mass", "coxa_mass", "femur_mass", "tibia_mass"):
        assert getattr(lab, f) == pytest.approx(0.95, abs=0.01), f
    assert lab.foot_mass == 0.2 and lab.servo == "velocity"
    assert lab.max_vel == pytest.approx(1.7 * 1.961 * np.pi, rel=1e-3)
    assert lab.power == pytest.approx(163, abs=1)
    # a lab leg (shoulder, three links, foot) outweighs a 3 kg trunk segment
    leg = lab.shoulder_mass + lab.coxa_mass + lab.femur_mass + lab.tibia_mass + lab.foot_mass
    assert leg > lab.segment_mass
    r = robots.load_robot(6, "lab")
    assert r.total_mass == pytest.approx(3 * 3.0 + 6 * leg, rel=1e-6)


def test_soft_contact_calibration():
    """The lab body's foot solref gives the lab's ~2000 N/m contact on a standing robot."""
    tc = mjcf.calibrate_foot_timeconst(4, "lab")
    assert tc == pytest.approx(bodies.LAB_BODY.foot_timeconst, rel=0.02)


def test_servo_command_matches_rollout_servo_torque():
    """The host-side servo law (C engine) is the rollout's, and the velocity servo obeys the
    lab's limits: commanded speed <= maxVel, torque <= power tanh(|e| + damp)."""
    from mjx_legs.core import rollout as ro

    body = bodies.LAB_BODY
    ranges = robots.load_robot(6, "lab").joint_ranges
    rng = np.random.default_rng(0)
    target, q = rng.uniform(-1, 1, (50, 3)), rng.uniform(-1, 1, (50, 3))
    qd = rng.normal(0, 5, (50, 3))
    ref = servo_command(body, ranges, target, q, qd)
    servo = ro.ServoParams.of(body)
    span = jnp.asarray(ranges[:, 1] - ranges[:, 0], jnp.float32)
    got = jax.vmap(ro.servo_torque, in_axes=(0, 0, 0, None, None))(target, q, qd, span, servo)
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-4)
    # net torque once the implicit damping takes vel_gain * qd back
    net = ref - body.vel_gain * qd
    limit = body.power * np.tanh(
        np.abs(2 * (target - q) / (ranges[:, 1] - ranges[:, 0])) + body.damp
    )
    assert np.all(np.abs(net) <= limit + 1e-9)
    # small error, zero velocity: the servo asks for max_vel / 2 * error, within its limit
    small = servo_command(body, ranges, np.full(3, 0.01), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(small, body.vel_gain * 0.5 * body.max_vel * 0.01, rtol=1e-9)
    # a position servo takes the target angle
    aw = bodies.AS_WRITTEN_BODY
    np.testing.assert_array_equal(servo_command(aw, ranges, target, q, qd), target)


@pytest.mark.parametrize(
    "n, segments, pairs, nu", [(4, 2, 1, 12), (6, 3, 1, 18), (8, 4, 1, 24), (20, 5, 2, 60)]
)
def test_layouts_of_the_study(n, segments, pairs, nu):
    lay = mjcf.layout(n)
    assert (lay.n_segments, lay.pairs_per_segment) == (segments, pairs)
    r = robots.load_robot(n)
    m = r.mj_model
    assert m.nu == nu == 3 * n
    assert r.n_segments == segments
    assert r.leg_names[0] == "L1" and r.leg_names[n // 2] == "R1"
    # 2-DOF passive body joints, one per neighbouring pair of segments, all limited to 0.3 rad.
    body_joints = [j for j in range(m.njnt) if m.joint(j).name.startswith("seg")]
    assert len(body_joints) == 2 * (segments - 1)
    np.testing.assert_allclose(m.jnt_range[body_joints], [[-0.3, 0.3]] * len(body_joints))
    assert m.nsensor == n  # one touch sensor per foot


@pytest.mark.parametrize("n", STUDY_ROBOTS)
def test_leg_one_is_the_front_leg(n):
    r = robots.load_robot(n)
    m, d = r.mj_model, mujoco.MjData(r.mj_model)
    d.qpos[:] = r.stand_qpos
    mujoco.mj_kinematics(m, d)
    for side in "LR":
        x = [d.xpos[m.body(f"{side}{i}_coxa").id][0] for i in range(1, n // 2 + 1)]
        assert np.all(np.diff(x) < 0), f"{side} legs must be numbered front (+x) to back"
    y = d.xpos[m.body("L1_coxa").id][1], d.xpos[m.body("R1_coxa").id][1]
    assert y[0] > 0 > y[1], "L legs on the +y side"


def test_twenty_legged_tree_is_shallow():
    # Rooted at the middle segment: depth 3 segments + 3 leg links, not 5 + 3.
    m = robots.load_robot(20).mj_model
    depth = np.zeros(m.nbody, int)
    for b in range(1, m.nbody):
        depth[b] = depth[m.body_parentid[b]] + 1
    assert depth.max() == 6


def test_only_feet_and_segments_touch_the_floor():
    m = robots.load_robot(6).mj_model
    for g in range(m.ngeom):
        name = m.geom(g).name
        colliding = bool(m.geom_contype[g] or m.geom_conaffinity[g])
        assert colliding == (name == "floor" or name.endswith("_foot") or name.startswith("seg"))
    # feet never collide with each other or with segments: only the floor has conaffinity
    assert [m.geom(g).name for g in range(m.ngeom) if m.geom_conaffinity[g]] == ["floor"]


@pytest.mark.parametrize("bad", [3, 5, 0, -4, 2, 7.0, "6", True])
def test_bad_leg_counts_are_refused(bad):
    with pytest.raises(ValueError, match="leg count"):
        robots.load_robot(bad)


@pytest.mark.parametrize("body", robots.COMMITTED_BODIES)
@pytest.mark.parametrize("n", STUDY_ROBOTS)
def test_stands_stably_in_neutral_posture(n, body):
    r = robots.load_robot(n, body)
    m = r.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = r.stand_qpos
    z0 = d.qpos[2]
    hold(m, d, r, mjcf.neutral_joint_angles(), 3.0)
    load = d.sensordata[r.touch_adr] / r.weight_per_leg
    assert abs(d.qpos[2] - z0) < 0.01, "the body sank or rose while standing"
    assert d.xmat[r.root_body][8] > 0.999, "the body tilted while standing"
    assert np.all(np.abs(d.qvel) < 1e-3), "still moving after 3 s"
    np.testing.assert_allclose(load, 1.0, atol=0.1, err_msg="each foot carries its share")


def _mjx_vs_c(n, steps=100):
    """Step one robot with the same control sequence in MJX and in the C engine."""
    r = robots.load_robot(n)
    m = r.mj_model
    rng = np.random.default_rng(n)
    # A walking-like command: every leg swings and lifts with its own random phase.
    t = np.arange(steps) * m.opt.timestep
    ph = rng.uniform(0, 2 * np.pi, r.n_legs)
    cmd = np.zeros((steps, m.nu))
    for leg, (a_tc, a_ctr, a_fti) in enumerate(r.leg_actuators):
        w = 2 * np.pi * 1.4 * t + ph[leg]
        cmd[:, a_tc] = 0.6 * np.sin(w)
        cmd[:, a_ctr] = mjcf.NEUTRAL_CTR + 0.4 * np.maximum(np.cos(w), 0)
        cmd[:, a_fti] = mjcf.NEUTRAL_FTI + 0.3 * np.maximum(np.cos(w), 0)

    d = mujoco.MjData(m)
    d.qpos[:] = r.stand_qpos
    c_qpos, c_touch = [], []
    for k in range(steps):
        d.ctrl[:] = cmd[k]
        mujoco.mj_step(m, d)
        c_qpos.append(d.qpos.copy())
        c_touch.append(d.sensordata[r.touch_adr].copy())

    mx = mjx.put_model(m)
    dx = mjx.make_data(mx).replace(qpos=jnp.asarray(r.stand_qpos))

    def step(dx, u):
        dx = mjx.step(mx, dx.replace(ctrl=u))
        return dx, (dx.qpos, dx.sensordata[r.touch_adr])

    _, (j_qpos, j_touch) = jax.jit(lambda dx, c: jax.lax.scan(step, dx, c))(
        dx, jnp.asarray(cmd, jnp.float32)
    )
    return r, np.array(c_qpos), np.array(c_touch), np.asarray(j_qpos), np.asarray(j_touch)


@pytest.mark.parametrize("n", STUDY_ROBOTS)
def test_mjx_matches_c_engine(n):
    # 100 steps (0.46 s) of a walking-like command. MJX runs in float32 with a fixed number
    # of solver iterations, the C engine in float64 to convergence: small differences in
    # contact forces are expected, positions agree to millimetres.
    r, c_qpos, c_touch, j_qpos, j_touch = _mjx_vs_c(n)
    np.testing.assert_allclose(j_qpos[:, :3], c_qpos[:, :3], atol=3e-3, err_msg="root position [m]")
    legs = r.leg_qpos_adr.ravel()
    np.testing.assert_allclose(
        j_qpos[:, legs], c_qpos[:, legs], atol=2e-2, err_msg="leg joints [rad]"
    )
    scale = r.weight_per_leg
    err = np.abs(j_touch - c_touch) / scale
    assert np.mean(err) < 0.05, (
        f"mean foot-load difference {np.mean(err):.3f} of the weight per leg"
    )
    assert np.all(np.isfinite(j_qpos))
