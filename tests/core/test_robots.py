"""mjx_legs.core.robots: loading the study's robots, refusing others, standing, and MJX
physics against the MuJoCo C engine on the same models."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_legs.core import mjcf, robots
from mjx_legs.core.robots import STUDY_ROBOTS
from mjx_legs.core.servo import hold


@pytest.mark.parametrize("bad", [3, 5, 0, -4, 2, 7.0, "6", True])
def test_bad_leg_counts_are_refused(bad):
    with pytest.raises(ValueError, match="leg count"):
        robots.load_robot(bad)


@pytest.mark.parametrize(
    "n, body, pairs",
    [(n, b, None) for b in robots.COMMITTED_BODIES for n in STUDY_ROBOTS]
    + [(n, robots.DEFAULT_BODY, p) for n, p in robots.COMMITTED_LAYOUTS],
)
def test_stands_stably_in_neutral_posture(n, body, pairs):
    r = robots.load_robot(n, body, pairs)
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
