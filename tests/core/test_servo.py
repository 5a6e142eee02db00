"""mjx_legs.core.servo: the host-side servo law, the JAX one (the MJX rollout's), and the lab's
limits."""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_legs.core import bodies, robots
from mjx_legs.core.servo import ServoParams, servo_command, servo_torque


def test_servo_command_matches_rollout_servo_torque():
    """The host-side servo law (settling models) is the rollout's explicit one, and the
    velocity servo obeys the lab's limits: commanded speed <= maxVel, torque <= power
    tanh(|e| + damp)."""
    body = bodies.LAB_BODY
    ranges = robots.load_robot(6, "lab").joint_ranges
    rng = np.random.default_rng(0)
    target, q = rng.uniform(-1, 1, (50, 3)), rng.uniform(-1, 1, (50, 3))
    qd = rng.normal(0, 5, (50, 3))
    ref = servo_command(body, ranges, target, q, qd)
    servo = ServoParams.of(body)
    span = jnp.asarray(ranges[:, 1] - ranges[:, 0], jnp.float32)
    explicit = lambda *a: servo_torque(*a, implicit=False)  # noqa: E731  the models' scheme
    got = jax.vmap(explicit, in_axes=(0, 0, 0, None, None))(target, q, qd, span, servo)
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-4)
    # the torque obeys the lab's force limit
    net = ref
    limit = body.power * np.tanh(
        np.abs(2 * (target - q) / (ranges[:, 1] - ranges[:, 0])) + body.damp
    )
    assert np.all(np.abs(net) <= limit + 1e-9)
    # small error, zero velocity: the servo asks for max_vel / 2 * error, within its limit
    small = servo_command(body, ranges, np.full(3, 0.01), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(small, body.vel_gain * 0.5 * body.max_vel * 0.01, rtol=1e-9)
    # under the implicit scheme the command adds vel_gain * qd, which the damping takes back
    implicit = jax.vmap(servo_torque, in_axes=(0, 0, 0, None, None))(target, q, qd, span, servo)
    np.testing.assert_allclose(implicit, ref + body.vel_gain * qd, rtol=1e-5, atol=1e-3)
    # a position servo takes the target angle
    aw = bodies.AS_WRITTEN_BODY
    np.testing.assert_array_equal(servo_command(aw, ranges, target, q, qd), target)
