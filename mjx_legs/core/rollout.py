"""The MJX engine: the closed loop in JAX, physics included, as one pure ``rollout(params, key)``.

``make_rollout(robot, settings)`` is the MJX engine's rollout factory. ``settings`` are
static (horizon, substeps, solver, what to record); :class:`mjx_legs.core.loop.TrialParams`
are traced, so one compiled program runs every learner mode, rate, amputation pattern and
noise level, and ``jax.jit(jax.vmap(rollout))`` runs a whole batch of trials
(:mod:`mjx_legs.core.engines` runs it as the engine "mjx"; the study program adds the
metrics, :mod:`mjx_legs.core.trial`).

One controller tick (1/27 s):

1. physics: ``substeps`` MJX steps with the joint targets of the previous tick held (a
   velocity servo recomputes its torque from the joint state at every step:
   :func:`mjx_legs.core.servo.servo_torque`);
2. sensing and control: the loop every engine shares (:func:`mjx_legs.core.loop.make_loop`),
   traced into the same program: each foot's touch force -> a noisy reading -> the CPG's
   feedback and the error's load, then every leg's controller ticks and issues new joint
   targets;
3. record: the root segment's position and heading, and the controllers' frame, one
   :class:`mjx_legs.core.loop.Record` frame every ``settings.record_every`` ticks.

Body variants of one leg count (a :class:`mjx_legs.core.robots.RobotSet`) share one program: their
MJX models are stacked along the fields that differ (:func:`stack_models`), and each trial picks
its own (``TrialParams.body``).

The physics step is MJX's JAX physics (``Settings.physics = "jax"``) or MuJoCo Warp through MJX
(``"warp"``, :mod:`mjx_legs.core.warp_physics`): the same model, substeps and servo law, the rest
of the loop the same JAX code in the same compiled program.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from mjx_legs.core import robots as rb
from mjx_legs.core import warp_physics
from mjx_legs.core.loop import Record, Settings, TrialParams, make_loop, physics_model
from mjx_legs.core.robots import Robot, RobotSet
from mjx_legs.core.servo import servo_torque


def _static_difference(a, b, path: str = "model") -> str | None:
    """The first static (non-traced) field in which two MJX models differ, or None."""
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            if found := _static_difference(
                getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}"
            ):
                return found
        return None
    if isinstance(a, jax.Array):
        return None
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return None if np.array_equal(a, b) else path
    if isinstance(a, tuple | list):  # MJX-Warp keeps some static fields as tuples of arrays
        if not isinstance(b, tuple | list) or len(a) != len(b):
            return path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if found := _static_difference(x, y, f"{path}[{i}]"):
                return found
        return None
    return None if a == b else path


def stack_models(models: list) -> Callable[[jax.Array], object]:
    """MJX models of body variants -> ``pick(i)``, the model of variant ``i`` (traced ok).

    Fields equal in every model are shared; fields that differ are stacked along a new
    leading axis and indexed per trial. Raises ``ValueError`` when the models differ in
    structure (static MJX fields), which one compiled program cannot hold.
    """
    leaves, trees = zip(*(jax.tree.flatten(m) for m in models), strict=True)
    for m in models[1:]:
        if field := _static_difference(models[0], m):
            raise ValueError(
                f"body variants differ in the static MJX field {field}: they cannot share one "
                "compiled program"
            )
    shared = [
        all(np.array_equal(np.asarray(xs[0]), np.asarray(x)) for x in xs[1:])
        for xs in zip(*leaves, strict=True)
    ]
    fields = [
        xs[0] if same else jnp.stack(xs)
        for xs, same in zip(zip(*leaves, strict=True), shared, strict=True)
    ]

    def pick(i: jax.Array):
        return jax.tree.unflatten(
            trees[0], [x if same else x[i] for x, same in zip(fields, shared, strict=True)]
        )

    return pick


def make_rollout(
    robot: Robot | RobotSet, settings: Settings, device: jax.Device | None = None
) -> Callable[[TrialParams, jax.Array], Record]:
    """The closed-loop trial of ``robot`` under ``settings``: ``rollout(params, key) -> Record``.

    ``robot`` is one robot or a :class:`RobotSet` of body variants (``params.body`` picks one).
    Pure and traceable: ``jax.jit(jax.vmap(rollout))`` runs a batch of trials. The MJX model
    the rollout closes over lives on ``device``, by default this process's first local device
    (``jax.devices()[0]`` would be process 0's device under ``jax.distributed``). Raises
    ``ValueError`` naming the variants if they differ in segment layout (kinematic tree).
    """
    rset = rb.robot_set(robot)
    rset.one_layout()
    members = rset.members
    first = members[0]
    device = device or jax.local_devices()[0]
    warp = settings.physics == "warp"
    if warp:
        warp_physics.require_warp()
    mj_models = [physics_model(r, settings) for r in members]
    if warp:
        models = warp_physics.put_models(mj_models, device)
    else:
        models = [mjx.put_model(m, device=device, impl="jax") for m in mj_models]
    pick_model = stack_models(models)
    loop = make_loop(robot, settings)
    servos = jax.tree.map(jnp.asarray, loop.servos)
    touch_adr = jnp.asarray(first.touch_adr)
    act = jnp.asarray(first.leg_actuators)  # (L, 3)
    leg_qadr = jnp.asarray(first.leg_qpos_adr)  # (L, 3)
    leg_dadr = jnp.asarray(first.leg_dof_adr)  # (L, 3)
    ranges = jnp.asarray(loop.ranges, jnp.float32)
    span = ranges[:, 1] - ranges[:, 0]
    root = first.root_body
    implicit = settings.servo_scheme == "implicit"
    torque = jax.vmap(
        lambda tg, q, qd, sp, sv: servo_torque(tg, q, qd, sp, sv, implicit),
        in_axes=(0, 0, 0, None, None),
    )

    def physics(model, data, targets, servo):
        def substep(d, _):
            # Position servos take the target angle; velocity servos a torque from the state.
            vel = torque(targets, d.qpos[leg_qadr], d.qvel[leg_dadr], span, servo)
            ctrl = jnp.where(servo.velocity > 0.5, vel, targets)
            return mjx.step(model, d.replace(ctrl=d.ctrl.at[act].set(ctrl))), None

        data, _ = jax.lax.scan(substep, data, None, settings.substeps, unroll=settings.unroll)
        return data

    step_tick = warp_physics.make_warp_tick(mj_models[0], physics) if warp else physics

    def rollout(params: TrialParams, key: jax.Array) -> Record:
        body = jnp.asarray(params.body, jnp.int32)
        # per-trial physics: the body variant, ground friction
        model = pick_model(body)
        model = model.replace(geom_friction=model.geom_friction.at[:, 0].multiply(params.friction))
        servo = jax.tree.map(lambda x: x[body], servos)
        # initial state: neutral stance, controllers in phase with alpha = 0. No mjx.forward
        # here: the first mjx.step computes everything from qpos, qvel and ctrl, and a forward
        # pass in the loop's initial carry would compile a second physics.
        qpos, state, noise_key = loop.init(params, key)
        if warp:
            data = warp_physics.WarpState.initial(mj_models[0], qpos)
        else:
            data = mjx.make_data(model).replace(qpos=qpos)

        def tick(carry, k):
            data, state = carry
            data = step_tick(model, data, state.targets, servo)
            state, frame = loop.control(params, noise_key, k, data.sensordata[touch_adr], state)
            xmat = data.xmat[root]
            frame = Record(
                pos=data.xpos[root],
                yaw=jnp.arctan2(xmat[1, 0], xmat[0, 0]),
                up_z=xmat[2, 2],
                qpos=data.qpos if settings.record_qpos else jnp.zeros((0,), data.qpos.dtype),
                **frame,
            )
            return (data, state), frame

        def block(carry, b):
            # One frame per block of `record_every` ticks: the block's last tick. Earlier ticks'
            # frames are dropped inside the loop, so memory does not grow with record_every.
            first = b * settings.record_every
            if settings.record_every > 1:
                carry = jax.lax.fori_loop(
                    first, first + settings.record_every - 1, lambda k, c: tick(c, k)[0], carry
                )
            return tick(carry, first + settings.record_every - 1)

        (data, _), record = jax.lax.scan(block, (data, state), jnp.arange(settings.n_records))
        return warp_physics.check_warp_overflow(data.overflow, record) if warp else record

    return rollout
