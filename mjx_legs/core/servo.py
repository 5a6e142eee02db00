"""The leg servos: the actuator command of each servo kind, in JAX for the MJX engine and in
numpy for the C engine, and holding a posture on the host.

:class:`ServoParams` are one body variant's servo numbers; :func:`servo_torque` is the lab's
velocity servo in JAX (the MJX rollout recomputes it at every physics step) and
:func:`np_servo_torque` its numpy (float64) twin, which the C engine calls (the tests check one
against the other). :func:`servo_command` gives the host-side command of either servo kind;
:func:`hold` steps a MuJoCo model with every leg holding one posture, which settles a standing
robot when its model is generated (:func:`mjx_legs.core.mjcf.generate_mjcf`) and calibrates the
lab's foot contacts.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_legs.core.bodies import Body

if TYPE_CHECKING:
    from mjx_legs.core.robots import Robot


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ServoParams:
    """One body variant's servo numbers (see :class:`mjx_legs.core.bodies.Body`), float32.

    velocity: 1 for the lab's velocity servo, 0 for a MuJoCo position servo.
    max_vel [rad/s], power [N m], vel_gain [N m s/rad]: (); damp: (3,) per joint TC, CTr, FTi.
    """

    velocity: jax.Array
    max_vel: jax.Array
    power: jax.Array
    vel_gain: jax.Array
    damp: jax.Array

    @classmethod
    def of(cls, body: Body) -> ServoParams:
        f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
        return cls(
            velocity=f32(body.servo == "velocity"),
            max_vel=f32(body.max_vel),
            power=f32(body.power),
            vel_gain=f32(body.vel_gain),
            damp=f32(body.damp),
        )


def servo_torque(
    target: jax.Array,
    q: jax.Array,
    qd: jax.Array,
    span: jax.Array,
    s: ServoParams,
    implicit: bool = True,
) -> jax.Array:
    """The lab's velocity servo (LpzRobots OneAxisServoVel) for the joints of one leg.

    target, q [rad], qd [rad/s], span [rad] (each joint's range): (3,). The servo commands the
    velocity ``max_vel / 2 * (target - q)`` (clipped to +-max_vel) and reaches it with gain
    ``vel_gain`` and at most ``power * tanh(|e| + damp)`` [N m], e = 2 (target - q) / span.
    Returns the actuator command [N m]. ``implicit`` (the servo scheme, static): the velocity
    gain is the joints' damping, integrated implicitly by MuJoCo, so the command is the
    clipped torque plus ``vel_gain * qd``, which the damping takes back; otherwise the command
    is the clipped torque itself.
    """
    v = jnp.clip(0.5 * s.max_vel * (target - q), -s.max_vel, s.max_vel)
    limit = s.power * jnp.tanh(jnp.abs(2.0 * (target - q) / span) + s.damp)
    tau = jnp.clip(s.vel_gain * (v - qd), -limit, limit)
    return tau + s.vel_gain * qd if implicit else tau


def np_servo_torque(target, q, qd, span, s, implicit: bool = True) -> np.ndarray:
    """The velocity servo's actuator command [N m], numpy (float64) twin of :func:`servo_torque`.

    target, q [rad], qd [rad/s]: (..., 3) per joint TC, CTr, FTi; span: (3,) [rad] each
    joint's range; s: anything with ``max_vel``, ``power``, ``vel_gain`` and ``damp`` (numbers
    or arrays broadcastable against q: a Body, or a ServoParams of numpy leaves); implicit: the
    servo scheme (see :data:`mjx_legs.core.loop.SERVO_SCHEMES`).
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
