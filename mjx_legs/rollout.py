"""The closed loop: per-leg controllers + MuJoCo MJX physics, as one pure ``rollout(params, key)``.

``make_rollout(robot, settings)`` is the single rollout factory of mjx_legs. ``settings`` are
static (horizon, substeps, solver, what to record); ``TrialParams`` are traced, so one
compiled program runs every learner mode, rate, amputation pattern and noise level, and
``jax.jit(jax.vmap(rollout))`` runs a whole batch of trials.

One controller tick (1/27 s):

1. physics: ``substeps`` MJX steps with the joint targets of the previous tick held;
2. sensing: each foot's touch sensor, normalized by the robot's weight per leg, clipped to
   [0, 1], plus Gaussian noise (SPEC §1) -> ``F``;
3. control: every leg's controller ticks independently (``vmap`` over legs) and issues new
   joint targets; legs disabled by an amputation keep their frozen state and a fixed posture.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_legs import controller as ctl
from mjx_legs.robots import Robot

# A foot counts as "on the ground" (for duty factors and gait diagrams) when its touch sensor
# reads more than this fraction of the weight per leg; below it the foot is only grazing.
CONTACT_THRESHOLD = 0.05

# The posture a leg disabled in "lift" mode holds, in normalized commands: TC centred, CTr
# fully up, FTi fully folded. The foot then clears the floor even with the belly on the ground.
LIFT_COMMAND = (0.0, 1.0, 1.0)


class AmputationMode:
    """How a disabled leg is held (a traced number in :class:`TrialParams`)."""

    LIFT = 0  # lifted clear of the ground and held
    FIX = 1  # fixed in place: joint targets frozen at their value at the amputation time

    NAMES = ("lift", "fix")


JACOBIANS = {
    "auto": mujoco.mjtJacobian.mjJAC_AUTO,
    "dense": mujoco.mjtJacobian.mjJAC_DENSE,
    "sparse": mujoco.mjtJacobian.mjJAC_SPARSE,
}


@dataclasses.dataclass(frozen=True)
class Settings:
    """Static settings: changing one compiles a new program.

    seconds: simulated time per trial [s]; the controller runs round(seconds * 27) ticks.
    substeps: physics steps per controller tick (timestep = 1 / (27 * substeps) s).
    record_every: controller ticks per recorded frame (1 records at 27 Hz).
    solver_iterations, ls_iterations: MJX Newton solver and line-search iterations.
    record_qpos: also record the full ``qpos`` (for rendering videos).
    unroll: physics substeps per iteration of the compiled substep loop (``lax.scan``'s
      ``unroll``; 1 = a rolled loop). Changes speed and compile time, not the result.
    jacobian: "auto", "dense" or "sparse": MuJoCo's ``opt.jacobian``, which MJX reads as the
      mass-matrix layout (auto: sparse from nv >= 60, i.e. the 20-legged robot, else dense).
      Changes speed and round-off, not the equations. Default "dense": every robot here has
      nv <= 74, and on an H200 the dense 20-legged closed loop ran 3.0x as fast as auto's
      sparse one and compiled in 0.54x the time (BENCHMARKS.md); on the 2-core CPU its step
      is 6 % slower. The smaller robots are dense under auto too.
    """

    seconds: float = 30.0
    substeps: int = 8
    record_every: int = 1
    solver_iterations: int = 3
    ls_iterations: int = 6
    record_qpos: bool = False
    unroll: int = 1
    jacobian: str = "dense"

    def __post_init__(self):
        if self.jacobian not in JACOBIANS:
            raise ValueError(
                f"jacobian must be one of {', '.join(JACOBIANS)}, got {self.jacobian!r}"
            )
        if not (self.seconds > 0 and math.isfinite(self.seconds)):
            raise ValueError(f"seconds must be a positive number, got {self.seconds!r}")
        for name in ("substeps", "record_every", "solver_iterations", "ls_iterations", "unroll"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")

    @property
    def control_dt(self) -> float:
        return 1.0 / ctl.CONTROL_HZ

    @property
    def timestep(self) -> float:
        return self.control_dt / self.substeps

    @property
    def n_records(self) -> int:
        return max(1, round(self.seconds * ctl.CONTROL_HZ) // self.record_every)

    @property
    def n_ticks(self) -> int:
        return self.n_records * self.record_every

    @property
    def record_dt(self) -> float:
        return self.record_every * self.control_dt

    def record_times(self) -> np.ndarray:
        """(T,) [s] the time of each recorded frame (end of its tick)."""
        return (np.arange(self.n_records) + 1) * self.record_dt


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrialParams:
    """Traced parameters of one trial. Leaves are scalars except ``disabled`` (L,).

    controller: learner mode and rates (see :class:`mjx_legs.controller.ControllerParams`).
    noise_std: std of the Gaussian noise on each normalized foot-load reading (SPEC: 0.1).
    disabled: (L,) 1.0 for legs disabled at ``amputation_time`` [s], else 0.0.
    amputation_mode: :class:`AmputationMode` (0 lift, 1 fix).
    friction: factor on every geom's sliding friction (1.0 = model's value).
    joint_jitter: std [rad] of a random offset added to each leg joint's initial angle.
    yaw_jitter: std [rad] of a random initial heading.
    load_unit: the foot force [in units of the weight per leg] that reads as F = 1 before
      clipping to [0, 1]. SPEC §1's example is 1 (force / weight per leg).
    """

    controller: ctl.ControllerParams
    disabled: jax.Array
    noise_std: jax.Array | float = 0.1
    amputation_time: jax.Array | float = 15.0
    amputation_mode: jax.Array | float = AmputationMode.LIFT
    friction: jax.Array | float = 1.0
    joint_jitter: jax.Array | float = 0.0
    yaw_jitter: jax.Array | float = 0.0
    load_unit: jax.Array | float = 1.0


def default_params(robot: Robot, **overrides) -> TrialParams:
    """An intact, adaptive trial with the study's parameters (float32 leaves)."""
    p = TrialParams(controller=ctl.default_params(), disabled=np.zeros(robot.n_legs))
    p = dataclasses.replace(p, **overrides)
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), p)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Record:
    """What one trial records, one frame every ``settings.record_every`` ticks.

    Shapes for one trial (a vmapped rollout adds a leading trial axis); times are
    ``settings.record_times()``.

    pos: (T, 3) [m] world position of the middle (root) segment.
    yaw: (T,) [rad] heading of the root segment (angle of its +x axis about world z).
    up_z: (T,) z component of the root segment's up axis (1 upright, < 0 upside down).
    o: (T, L, 2) CPG outputs.
    alpha: (T, L) feedback strength in effect during the tick.
    load: (T, L) F, noisy normalized foot load fed to CPG and learner.
    f_pred: (T, L) F', forward-model prediction (for the next tick).
    error: (T, L) e.
    expected: (T, L) G, 1 when the CTr command holds or lowers the leg.
    contact: (T, L) bool, noise-free foot load > CONTACT_THRESHOLD.
    active: (T, L) bool, the leg's controller is running (not amputated).
    qpos: (T, nq) joint positions, or an empty (T, 0) array unless ``record_qpos``.
    """

    pos: jax.Array
    yaw: jax.Array
    up_z: jax.Array
    o: jax.Array
    alpha: jax.Array
    load: jax.Array
    f_pred: jax.Array
    error: jax.Array
    expected: jax.Array
    contact: jax.Array
    active: jax.Array
    qpos: jax.Array


def physics_model(robot: Robot, settings: Settings) -> mujoco.MjModel:
    """The robot's MjModel with the settings' timestep and solver iterations."""
    m = mujoco.MjModel.from_xml_string(robot.xml)
    m.opt.timestep = settings.timestep
    m.opt.iterations = settings.solver_iterations
    m.opt.ls_iterations = settings.ls_iterations
    m.opt.jacobian = JACOBIANS[settings.jacobian]
    return m


def make_rollout(
    robot: Robot, settings: Settings, device: jax.Device | None = None
) -> Callable[[TrialParams, jax.Array], Record]:
    """The closed-loop trial of ``robot`` under ``settings``: ``rollout(params, key) -> Record``.

    Pure and traceable: ``jax.jit(jax.vmap(rollout))`` runs a batch of trials. The MJX model
    the rollout closes over lives on ``device``, by default this process's first local device
    (``jax.devices()[0]`` would be process 0's device under ``jax.distributed``).
    """
    m = physics_model(robot, settings)
    mx = mjx.put_model(m, device=device or jax.local_devices()[0])
    n_legs = robot.n_legs
    touch_adr = jnp.asarray(robot.touch_adr)
    act = jnp.asarray(robot.leg_actuators)  # (L, 3)
    leg_qadr = jnp.asarray(robot.leg_qpos_adr)  # (L, 3)
    ranges = jnp.asarray(robot.joint_ranges, jnp.float32)  # (3, 2)
    stand_qpos = jnp.asarray(robot.stand_qpos, jnp.float32)
    root = robot.root_body
    weight = robot.weight_per_leg
    lift_target = ctl.command_to_angle(jnp.asarray(LIFT_COMMAND), ranges)  # (3,)
    dt = settings.control_dt
    leg_step = jax.vmap(ctl.leg_step, in_axes=(0, 0, None))

    def physics(model, data, targets):
        data = data.replace(ctrl=data.ctrl.at[act].set(targets))
        data, _ = jax.lax.scan(
            lambda d, _: (mjx.step(model, d), None),
            data,
            None,
            settings.substeps,
            unroll=settings.unroll,
        )
        return data

    def rollout(params: TrialParams, key: jax.Array) -> Record:
        noise_key, init_key = jax.random.split(key)
        k_joint, k_yaw = jax.random.split(init_key)

        # --- per-trial physics variation ----------------------------------------------------
        friction = mx.geom_friction.at[:, 0].multiply(params.friction)
        model = mx.replace(geom_friction=friction)

        # --- initial state: neutral stance, controllers in phase with alpha = 0 --------------
        qpos = stand_qpos.at[leg_qadr].add(
            params.joint_jitter * jax.random.normal(k_joint, leg_qadr.shape)
        )
        yaw = params.yaw_jitter * jax.random.normal(k_yaw)
        qpos = qpos.at[3:7].set(jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)]))
        data = mjx.make_data(model).replace(qpos=qpos)
        data = mjx.forward(model, data)
        legs = jax.vmap(lambda _: ctl.init_leg_state())(jnp.arange(n_legs))
        targets = ctl.command_to_angle(
            jax.vmap(lambda s: ctl.motor_commands(s.o, s.psi, params.controller.lift_sign)[1])(
                legs
            ),
            ranges,
        )  # (L, 3) the neutral posture
        disabled = params.disabled > 0.5
        lift = params.amputation_mode < 0.5

        def tick(carry, k):
            data, legs, targets = carry
            # 1. physics with last tick's targets
            data = physics(model, data, targets)
            t = (k + 1) * dt
            # 2. sensing
            force = data.sensordata[touch_adr]
            clean = jnp.clip(force / (weight * params.load_unit), 0.0, 1.0)
            noise = jax.random.normal(jax.random.fold_in(noise_key, k), (n_legs,))
            load = clean + params.noise_std * noise
            # 3. control, one independent controller per leg
            new_legs, cmd, sig = leg_step(legs, load, params.controller)
            active = ~(disabled & (t >= params.amputation_time))
            legs = jax.tree.map(
                lambda new, old: jnp.where(
                    active.reshape(active.shape + (1,) * (new.ndim - 1)), new, old
                ),
                new_legs,
                legs,
            )
            held = jnp.where(lift, lift_target[None, :], targets)
            targets = jnp.where(active[:, None], ctl.command_to_angle(cmd, ranges), held)
            xmat = data.xmat[root]
            frame = Record(
                pos=data.xpos[root],
                yaw=jnp.arctan2(xmat[1, 0], xmat[0, 0]),
                up_z=xmat[2, 2],
                o=legs.o,
                alpha=sig.alpha,
                load=load,
                f_pred=legs.f_pred,
                error=sig.error,
                expected=sig.expected,
                contact=force > CONTACT_THRESHOLD * weight,
                active=active,
                qpos=data.qpos if settings.record_qpos else jnp.zeros((0,), data.qpos.dtype),
            )
            return (data, legs, targets), frame

        def block(carry, b):
            # One frame per block of `record_every` ticks: the block's last tick. Earlier ticks'
            # frames are dropped inside the loop, so memory does not grow with record_every.
            first = b * settings.record_every
            if settings.record_every > 1:
                carry = jax.lax.fori_loop(
                    first, first + settings.record_every - 1, lambda k, c: tick(c, k)[0], carry
                )
            return tick(carry, first + settings.record_every - 1)

        _, record = jax.lax.scan(block, (data, legs, targets), jnp.arange(settings.n_records))
        return record

    return rollout
