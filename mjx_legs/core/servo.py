"""The leg servos on the host: the actuator command of each servo kind, and holding a posture in
the C engine.

:func:`servo_command` is the numpy twin of :func:`mjx_legs.core.rollout.servo_torque` (the
tests check one against the other); :func:`hold` steps a MuJoCo model with every leg holding one
posture, which settles a standing robot when its model is generated
(:func:`mjx_legs.core.mjcf.generate_mjcf`) and calibrates the lab's foot contacts.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from mjx_legs.core.bodies import Body

if TYPE_CHECKING:
    from mjx_legs.core.robots import Robot


def servo_command(
    body: Body, ranges: np.ndarray, target: np.ndarray, q: np.ndarray, qd: np.ndarray
) -> np.ndarray:
    """Host-side (numpy) actuator commands of leg servos, for the C engine.

    target, q [rad], qd [rad/s]: (..., 3) per joint TC, CTr, FTi; ranges: (3, 2) [rad].
    A position servo takes the target angle; the lab's velocity servo a torque (the law of
    :func:`mjx_legs.core.rollout.servo_torque`, which the tests check against this one).
    """
    target = np.broadcast_to(np.asarray(target, float), np.shape(q))
    if body.servo == "position":
        return target.copy()
    span = ranges[:, 1] - ranges[:, 0]
    err = target - q
    v = np.clip(0.5 * body.max_vel * err, -body.max_vel, body.max_vel)
    limit = body.power * np.tanh(np.abs(2.0 * err / span) + np.asarray(body.damp))
    return np.clip(body.vel_gain * (v - qd), -limit, limit) + body.vel_gain * qd


def hold(m: mujoco.MjModel, d: mujoco.MjData, robot: Robot, target: np.ndarray, seconds: float):
    """Step the C engine for ``seconds`` with every leg's servos holding ``target`` (3,) [rad]."""
    for _ in range(int(round(seconds / m.opt.timestep))):
        d.ctrl[robot.leg_actuators] = servo_command(
            robot.spec, robot.joint_ranges, target, d.qpos[robot.leg_qpos_adr],
            d.qvel[robot.leg_dof_adr],
        )  # fmt: skip
        mujoco.mj_step(m, d)
