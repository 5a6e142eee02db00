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


def np_servo_torque(target, q, qd, span, s, implicit: bool = True) -> np.ndarray:
    """The velocity servo's actuator command [N m], numpy (float64) twin of
    :func:`mjx_legs.core.rollout.servo_torque`.

    target, q [rad], qd [rad/s]: (..., 3) per joint TC, CTr, FTi; span: (3,) [rad] each
    joint's range; s: anything with ``max_vel``, ``power``, ``vel_gain`` and ``damp`` (numbers
    or arrays broadcastable against q: a Body, or a ServoParams of numpy leaves); implicit: the
    servo scheme (see :data:`mjx_legs.core.rollout.SERVO_SCHEMES`).
    """
    # np.minimum / np.maximum rather than np.clip: the same values, at a fraction of np.clip's
    # per-call cost on these small arrays (the C engine calls this every physics step).
    err = target - q
    v = np.minimum(np.maximum(0.5 * s.max_vel * err, -s.max_vel), s.max_vel)
    limit = s.power * np.tanh(np.abs(2.0 * err / span) + s.damp)
    tau = np.minimum(np.maximum(s.vel_gain * (v - qd), -limit), limit)
    return tau + s.vel_gain * qd if implicit else tau


def servo_command(
    body: Body, ranges: np.ndarray, target: np.ndarray, q: np.ndarray, qd: np.ndarray
) -> np.ndarray:
    """Host-side (numpy) actuator commands of one body's leg servos under the explicit scheme
    (the models' own damping, the default step), as used to settle and calibrate models.

    target, q [rad], qd [rad/s]: (..., 3) per joint TC, CTr, FTi; ranges: (3, 2) [rad].
    A position servo takes the target angle; the lab's velocity servo a torque
    (:func:`np_servo_torque`).
    """
    target = np.broadcast_to(np.asarray(target, float), np.shape(q))
    if body.servo == "position":
        return target.copy()
    return np_servo_torque(target, q, qd, ranges[:, 1] - ranges[:, 0], body, implicit=False)


def hold(m: mujoco.MjModel, d: mujoco.MjData, robot: Robot, target: np.ndarray, seconds: float):
    """Step the C engine for ``seconds`` with every leg's servos holding ``target`` (3,) [rad]."""
    for _ in range(int(round(seconds / m.opt.timestep))):
        d.ctrl[robot.leg_actuators] = servo_command(
            robot.spec, robot.joint_ranges, target, d.qpos[robot.leg_qpos_adr],
            d.qvel[robot.leg_dof_adr],
        )  # fmt: skip
        mujoco.mj_step(m, d)
