"""The closed loop that every engine shares: its settings, its trials, its record, and
everything of a tick but the physics step.

A trial is a :class:`TrialParams` (traced numbers: learner mode and rates, sensing map, noise,
amputation, friction, initial jitter) and a JAX key, run under static :class:`Settings`
(horizon, substeps, solver, servo scheme, what to record); it yields a :class:`Record`, one
frame every ``settings.record_every`` controller ticks. Each engine
(:mod:`mjx_legs.core.engines`) steps its own physics on the model of :func:`physics_model` and
calls the same controller side, :func:`make_loop`:

- ``init``: the trial's initial pose (its body variant's stand pose, joint and heading jitter
  drawn from its key) and controllers (in phase, alpha = 0);
- ``control``, once per tick of 1/27 s after the physics: sensing (each foot's touch force ->
  a noisy reading -> the CPG's feedback and the error's load, :mod:`mjx_legs.core.sensing`),
  then control (every leg's controller ticks independently, ``vmap`` over legs, and issues new
  joint targets; legs disabled by an amputation keep their frozen state and a fixed posture).

The MJX engine (:mod:`mjx_legs.core.rollout`) traces both inside its compiled program; the C
engine (:mod:`mjx_legs.core.cengine`) jits them on the host, vmapped over its trials. Both
draw the initial pose and the sensor noise from the same per-trial keys.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_legs.core import controller as ctl
from mjx_legs.core import robots as rb
from mjx_legs.core import sensing as sn
from mjx_legs.core.robots import Robot, RobotSet
from mjx_legs.core.servo import ServoParams

CONTACT_THRESHOLD = 0.05

# The posture a leg disabled in "lift" mode holds, in normalized commands: TC centred, CTr
# fully up, FTi fully folded. The foot then clears the floor even with the belly on the ground.
LIFT_COMMAND = (0.0, 1.0, 1.0)


class AmputationMode:
    """How a disabled leg is held (a traced number in :class:`TrialParams`)."""

    LIFT = 0  # lifted clear of the ground and held
    FIX = 1  # fixed in place: joint targets frozen at their value at the amputation time

    NAMES = ("lift", "fix")


# How a velocity servo's gain K enters the integration (a numerical scheme, not a model:
# docs/model.md §4). "implicit": K is joint damping, which MuJoCo's Euler integrator treats
# implicitly (stable at any step, but the joint then moves as if its inertia were I + h K, and
# the constraint solver does not see that); "explicit": K is part of the actuator torque
# (exact in the limit h -> 0, stable only for h well below I / K).
SERVO_SCHEMES = ("implicit", "explicit")

# The physics step of the closed loop: MJX's JAX physics, or MuJoCo Warp run by MJX through
# JAX's FFI (GPU kernels; needs the warp-lang package, the "warp" extra).
PHYSICS = ("jax", "warp")

# MuJoCo Warp's dense mass matrix stops at this many degrees of freedom (mujoco_warp io.py).
WARP_DENSE_NV_MAX = 60

JACOBIANS = {
    "auto": mujoco.mjtJacobian.mjJAC_AUTO,
    "dense": mujoco.mjtJacobian.mjJAC_DENSE,
    "sparse": mujoco.mjtJacobian.mjJAC_SPARSE,
}


@dataclasses.dataclass(frozen=True)
class Settings:
    """Static settings: changing one compiles a new program.

    seconds: simulated time per trial [s]; the controller runs round(seconds * 27) ticks.
    substeps: physics steps per controller tick (timestep = 1 / (27 * substeps) s). 64
      (0.579 ms): with the explicit servo scheme the coarsest step whose results meet the
      convergence criterion of docs/model.md §4 (tests/core/test_rollout.py checks it against
      128); 4 (9.26 ms) is the nearest to the lab's 0.01 s.
    record_every: controller ticks per recorded frame (1 records at 27 Hz).
    solver_iterations, ls_iterations: MJX Newton solver and line-search iterations.
    record_qpos: also record the full ``qpos`` (for rendering videos).
    unroll: physics substeps per iteration of the compiled substep loop (``lax.scan``'s
      ``unroll``; 1 = a rolled loop). Changes speed and compile time, not the result.
    servo_scheme: how a velocity servo's gain is integrated, one of SERVO_SCHEMES (see there);
      position servos are the same under both.
    physics: the MJX engine's physics step, one of PHYSICS: "jax" (MJX's JAX physics) or
      "warp" (MuJoCo Warp through MJX, :func:`mjx_legs.core.warp_physics.make_warp_tick`; needs
      warp-lang). The same equations; Warp's kernels differ in round-off and sum contacts with
      atomics (not bit-reproducible on GPU).
    jacobian: "auto", "dense" or "sparse": MuJoCo's ``opt.jacobian``, which MJX reads as the
      mass-matrix layout (auto: sparse from nv >= 60, i.e. the 20-legged robot, else dense).
      Changes speed and round-off, not the equations. Default "dense": every robot here has
      nv <= 74, small enough for dense code, which runs the 20-legged closed loop faster on
      the GPU and compiles it sooner than auto's sparse code, at a small cost on CPU
      (BENCHMARKS.md, the dense mass matrix). The smaller robots are dense under auto too.
      MuJoCo Warp has no dense code above nv = WARP_DENSE_NV_MAX (60): under
      ``physics="warp"`` "dense" means "auto" there (the 20-legged robot runs sparse).
    """

    seconds: float = 30.0
    substeps: int = 64
    record_every: int = 1
    solver_iterations: int = 3
    ls_iterations: int = 6
    record_qpos: bool = False
    unroll: int = 1
    jacobian: str = "dense"
    servo_scheme: str = "explicit"
    physics: str = "jax"

    def __post_init__(self):
        if self.physics not in PHYSICS:
            raise ValueError(f"physics must be one of {', '.join(PHYSICS)}, got {self.physics!r}")
        if self.servo_scheme not in SERVO_SCHEMES:
            raise ValueError(
                f"servo_scheme must be one of {', '.join(SERVO_SCHEMES)}, got {self.servo_scheme!r}"
            )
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

    controller: learner mode and rates (see :class:`mjx_legs.core.controller.ControllerParams`).
    sensing: the load signals' map (see :class:`mjx_legs.core.sensing.SensingParams`).
    body: index of the trial's body variant in the rollout's RobotSet (a whole number).
    noise_std: std of the Gaussian noise on each foot-load reading (the study: 0.1).
    disabled: (L,) 1.0 for legs disabled at ``amputation_time`` [s], else 0.0 (with no leg
    disabled, ``amputation_time`` only sets the window of the metric ``alpha_cut``).
    amputation_mode: :class:`AmputationMode` (0 lift, 1 fix).
    friction: factor on every geom's sliding friction (1.0 = model's value).
    joint_jitter: std [rad] of a random offset added to each leg joint's initial angle.
    yaw_jitter: std [rad] of a random initial heading.
    """

    controller: ctl.ControllerParams
    disabled: jax.Array
    sensing: sn.SensingParams = sn.LAB
    body: jax.Array | float = 0.0
    noise_std: jax.Array | float = 0.1
    amputation_time: jax.Array | float = 15.0
    amputation_mode: jax.Array | float = AmputationMode.LIFT
    friction: jax.Array | float = 1.0
    joint_jitter: jax.Array | float = 0.0
    yaw_jitter: jax.Array | float = 0.0


def default_params(robot: Robot | RobotSet, **overrides) -> TrialParams:
    """An intact, adaptive trial with the study's parameters (float32 leaves)."""
    n_legs = robot.n_legs
    p = TrialParams(controller=ctl.default_params(), disabled=np.zeros(n_legs))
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
    feedback: (T, L) F as fed to the CPG (mjx_legs.core.sensing).
    load: (T, L) F as fed to the forward model's error (mjx_legs.core.sensing).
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
    feedback: jax.Array
    load: jax.Array
    f_pred: jax.Array
    error: jax.Array
    expected: jax.Array
    contact: jax.Array
    active: jax.Array
    qpos: jax.Array


def physics_model(robot: Robot, settings: Settings) -> mujoco.MjModel:
    """The robot's MjModel with the settings' timestep, solver iterations and servo scheme.

    Under the "implicit" scheme a velocity servo's gain becomes the leg joints' damping, which
    MuJoCo integrates implicitly (the models themselves carry only the joints' own damping:
    :func:`mjx_legs.core.servo.servo_torque` applies the gain under the "explicit" scheme).
    """
    m = mujoco.MjModel.from_xml_string(robot.xml)
    m.opt.timestep = settings.timestep
    m.opt.iterations = settings.solver_iterations
    m.opt.ls_iterations = settings.ls_iterations
    m.opt.jacobian = JACOBIANS[settings.jacobian]
    if settings.physics == "warp" and m.nv > WARP_DENSE_NV_MAX and settings.jacobian == "dense":
        m.opt.jacobian = JACOBIANS["auto"]  # Warp has no dense code this size (Settings)
    spec = robot.spec
    if spec.servo == "velocity" and settings.servo_scheme == "implicit":
        m.dof_damping[robot.leg_dof_adr.ravel()] += spec.vel_gain
    # The stand keyframe differs between body variants (soft feet stand lower) and MJX keeps
    # keyframes as static fields; the loop's init reads robot.stand_qpos instead.
    m.key_qpos[:] = 0.0
    return m


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControlState:
    """The controllers' side of one trial between ticks (leading axis L: legs).

    legs: per-leg controller state; buffers: (L, sensing.MAX_WINDOW) the load filters;
    targets: (L, 3) [rad] the joint targets held through the next tick's physics.
    """

    legs: ctl.LegState
    buffers: jax.Array
    targets: jax.Array


@dataclasses.dataclass(frozen=True)
class Loop:
    """Everything of the closed loop but the physics, shared by both engines.

    ``init(params, key) -> (qpos (nq,), ControlState, noise_key)``: the trial's initial pose
    (its variant's stand pose, jittered and turned by the trial's key) and controllers.
    ``control(params, noise_key, k, force, state) -> (state, frame)``: tick ``k``'s sensing and
    control from the feet's touch forces ``force`` (L,) [N] after its physics; ``frame`` holds
    the Record fields of the controllers (o, alpha, feedback, load, f_pred, error, expected,
    contact, active). Both are pure, for one trial; the MJX rollout traces them inside its
    loop, the C engine jits them vmapped over its trials.
    """

    ranges: np.ndarray  # (3, 2) [rad] joint ranges TC, CTr, FTi
    servos: ServoParams  # stacked over the variants: leading axis B
    init: Callable
    control: Callable


def make_loop(robot: Robot | RobotSet, settings: Settings) -> Loop:
    """The controller side of ``robot``'s closed loop under ``settings`` (see :class:`Loop`).
    Raises ``ValueError`` naming the variants if they differ in segment layout."""
    rset = rb.robot_set(robot)
    rset.one_layout("one closed loop")
    members = rset.members
    first = members[0]
    stack = lambda xs: jnp.stack([jnp.asarray(x, jnp.float32) for x in xs])  # noqa: E731
    stand_qpos = stack([r.stand_qpos for r in members])  # (B, nq)
    weights = stack([r.weight_per_leg for r in members])  # (B,)
    servos = jax.tree.map(lambda *xs: np.stack(xs), *[ServoParams.of(r.spec) for r in members])
    n_legs = first.n_legs
    leg_qadr = jnp.asarray(first.leg_qpos_adr)  # (L, 3)
    ranges = jnp.asarray(first.joint_ranges, jnp.float32)  # (3, 2)
    lift_target = ctl.command_to_angle(jnp.asarray(LIFT_COMMAND), ranges)  # (3,)
    dt = settings.control_dt
    leg_step = jax.vmap(ctl.leg_step, in_axes=(0, 0, 0, None))
    sense = jax.vmap(sn.sense, in_axes=(0, 0, None))

    def init(params: TrialParams, key: jax.Array):
        noise_key, init_key = jax.random.split(key)
        k_joint, k_yaw = jax.random.split(init_key)
        body = jnp.asarray(params.body, jnp.int32)
        qpos = (
            stand_qpos[body]
            .at[leg_qadr]
            .add(params.joint_jitter * jax.random.normal(k_joint, leg_qadr.shape))
        )
        yaw = params.yaw_jitter * jax.random.normal(k_yaw)
        qpos = qpos.at[3:7].set(jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)]))
        legs = jax.vmap(lambda _: ctl.init_leg_state())(jnp.arange(n_legs))
        buffers = jnp.tile(sn.init_buffer(), (n_legs, 1))  # (L, MAX_WINDOW)
        targets = ctl.command_to_angle(
            jax.vmap(lambda s: ctl.motor_commands(s.o, s.psi, params.controller.lift_sign)[1])(
                legs
            ),
            ranges,
        )  # (L, 3) the neutral posture
        return qpos, ControlState(legs, buffers, targets), noise_key

    def control(params: TrialParams, noise_key: jax.Array, k, force: jax.Array, state):
        legs, buffers, targets = state.legs, state.buffers, state.targets
        weight = weights[jnp.asarray(params.body, jnp.int32)]
        t = (k + 1) * dt
        # sensing
        noise = jax.random.normal(jax.random.fold_in(noise_key, k), (n_legs,))
        x = sn.reading(force, weight, params.sensing) + params.noise_std * noise
        new_buffers, feedback, load = sense(buffers, x, params.sensing)
        # control, one independent controller per leg
        new_legs, cmd, sig = leg_step(legs, feedback, load, params.controller)
        active = ~((params.disabled > 0.5) & (t >= params.amputation_time))
        keep = lambda new, old: jnp.where(  # noqa: E731
            active.reshape(active.shape + (1,) * (new.ndim - 1)), new, old
        )
        legs = jax.tree.map(keep, new_legs, legs)
        buffers = keep(new_buffers, buffers)
        held = jnp.where(params.amputation_mode < 0.5, lift_target[None, :], targets)
        targets = jnp.where(active[:, None], ctl.command_to_angle(cmd, ranges), held)
        frame = dict(
            o=legs.o,
            alpha=sig.alpha,
            feedback=feedback,
            load=load,
            f_pred=legs.f_pred,
            error=sig.error,
            expected=sig.expected,
            contact=force > CONTACT_THRESHOLD * weight,
            active=active,
        )
        return ControlState(legs, buffers, targets), frame

    return Loop(np.asarray(first.joint_ranges), servos, init, control)
