"""The closed loop: per-leg controllers + MuJoCo MJX physics, as one pure ``rollout(params, key)``.

``make_rollout(robot, settings)`` is the single rollout factory of mjx_legs. ``settings`` are
static (horizon, substeps, solver, what to record); ``TrialParams`` are traced, so one
compiled program runs every learner mode, rate, amputation pattern and noise level, and
``jax.jit(jax.vmap(rollout))`` runs a whole batch of trials.

One controller tick (1/27 s):

1. physics: ``substeps`` MJX steps with the joint targets of the previous tick held (a
   velocity servo recomputes its torque from the joint state at every step: servo_torque);
2. sensing: each foot's touch force -> a noisy reading -> the CPG's feedback and the error's
   load (:mod:`mjx_legs.core.sensing`);
3. control: every leg's controller ticks independently (``vmap`` over legs) and issues new
   joint targets; legs disabled by an amputation keep their frozen state and a fixed posture.

Body variants of one leg count (a :class:`mjx_legs.core.robots.RobotSet`) share one program: their
MJX models are stacked along the fields that differ, and each trial picks its own
(``TrialParams.body``).

The physics step is MJX's JAX physics (``Settings.physics = "jax"``) or MuJoCo Warp through MJX
(``"warp"``, :func:`make_warp_tick`): the same model, substeps and servo law, the rest of the
loop the same JAX code in the same compiled program.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import math
import threading
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_legs.core import bodies
from mjx_legs.core import controller as ctl
from mjx_legs.core import robots as rb
from mjx_legs.core import sensing as sn
from mjx_legs.core.robots import Robot, RobotSet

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
    physics: the physics step, one of PHYSICS: "jax" (MJX's JAX physics) or "warp" (MuJoCo
      Warp through MJX, :func:`make_warp_tick`; needs warp-lang). The same equations; Warp's
      kernels differ in round-off and sum contacts with atomics (not bit-reproducible on GPU).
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


# --- Servos -----------------------------------------------------------------------------------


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
    def of(cls, body: bodies.Body) -> ServoParams:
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
    :func:`servo_torque` applies the gain under the "explicit" scheme).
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
    # keyframes as static fields; the rollout reads robot.stand_qpos instead.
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


# --- MuJoCo Warp physics ------------------------------------------------------------------------

# MuJoCo Warp's per-trial overflow flags (mujoco_warp OverflowType) that mean lost contacts or
# constraint rows: every flag but ITERATIONS (512) and LS_ITERATIONS (1024), which say that the
# solver stopped at its iteration limit, as MJX's JAX physics does at the same limit unreported.
WARP_SOLVER_LIMIT_FLAGS = 512 | 1024
# MJX builds Warp's Model and Data on the host under warp.ScopedDevice("cpu"), which sets Warp's
# process-wide default device: one at a time when programs are traced on several threads.
_WARP_HOST = threading.Lock()


def warp_installed() -> bool:
    """Whether the warp-lang package (MuJoCo Warp's kernels) can be imported."""
    return importlib.util.find_spec("warp") is not None


def require_warp() -> None:
    """Raise a RuntimeError saying how to install warp-lang, unless it is installed."""
    if not warp_installed():
        raise RuntimeError(
            "physics='warp' needs the warp-lang package (MuJoCo Warp's kernels), which is not "
            "installed: pip install 'mjx_legs[warp]' (warp-lang==1.18.0), or use physics='jax'"
        )


def warp_capacity(m: mujoco.MjModel) -> tuple[int, int]:
    """(contacts, constraint rows) one trial of ``m`` can need at most: the sizes MJX's JAX
    physics allocates (every contact of every collision pair, every constraint row), which
    MuJoCo Warp's collision functions and constraints do not exceed."""
    d = jax.eval_shape(lambda: mjx.make_data(m, impl="jax"))
    return d._impl.contact.dist.shape[0], d._impl.efc_J.shape[0]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WarpState:
    """One trial's physics between ticks under ``physics="warp"`` (see :func:`make_warp_tick`).

    MuJoCo's state (qpos, qvel, act, ctrl, qacc_warmstart, time), what the loop reads after a
    tick (sensordata, xpos, xmat: as in MJX's Data), and overflow: MuJoCo Warp's overflow flags
    of every step so far, solver-limit flags left out (int32; 0: nothing lost).
    """

    qpos: jax.Array
    qvel: jax.Array
    act: jax.Array
    ctrl: jax.Array
    qacc_warmstart: jax.Array
    time: jax.Array
    sensordata: jax.Array
    xpos: jax.Array
    xmat: jax.Array
    overflow: jax.Array

    @classmethod
    def initial(cls, m: mujoco.MjModel, qpos: jax.Array) -> WarpState:
        z = lambda *shape: jnp.zeros(shape, jnp.float32)  # noqa: E731
        return cls(
            qpos=qpos,
            qvel=z(m.nv),
            act=z(m.na),
            ctrl=z(m.nu),
            qacc_warmstart=z(m.nv),
            time=z(),
            sensordata=z(m.nsensordata),
            xpos=z(m.nbody, 3),
            xmat=z(m.nbody, 3, 3),
            overflow=jnp.zeros((), jnp.int32),
        )


def _staged(x: np.ndarray) -> jax.Array:
    """A host array as a value of the program being traced: a uniform one as a fill, so that
    the program holds no constant of its size."""
    flat = x.reshape(-1)
    if flat.size and (flat == flat[0]).all():
        return jnp.full(x.shape, flat[0], x.dtype)
    return jnp.asarray(x)


def make_warp_tick(m: mujoco.MjModel, physics: Callable) -> Callable:
    """``tick(model, state, targets, servo) -> state``: one tick's ``physics`` on MuJoCo Warp.

    m: the trials' MjModel (body variants share its sizes); physics(model, data, targets,
    servo) -> data: the tick's substeps over ``mjx.step``; model: the trial's MJX-Warp model;
    state: its :class:`WarpState`.

    MJX-Warp's Data holds the contacts of all trials of a batch (Warp's "worlds") in one buffer
    whose size ``naconmax`` is static, so a Data made before the batch size is known cannot hold
    a batch's contacts. The tick is therefore a ``custom_vmap``: under ``vmap`` it learns the
    batch size B and makes a Data of B trials with room for B times the most contacts one trial
    can have and for its most constraint rows (:func:`warp_capacity`: no trial can run out),
    writes the trials' state into it, runs the substeps (``mjx.step`` vmapped over the trials)
    and returns the new states. Unbatched, it runs one trial. ``vmap`` of ``vmap`` is not
    supported.
    """
    ncon, nefc = warp_capacity(m)
    hosts: dict[int, object] = {}  # batch -> a Data of numpy arrays

    def data_for(batch: int):
        if batch not in hosts:
            with _WARP_HOST, jax.ensure_compile_time_eval():
                d = mjx.make_data(m, impl="warp", naconmax=batch * ncon, njmax=nefc)
            hosts[batch] = jax.tree.map(np.asarray, d)
        return jax.tree.map(_staged, hosts[batch])

    def one(d0, model, state: WarpState, targets, servo) -> WarpState:
        d = d0.replace(
            qpos=state.qpos,
            qvel=state.qvel,
            act=state.act,
            ctrl=state.ctrl,
            qacc_warmstart=state.qacc_warmstart,
            time=state.time,
        )
        d = physics(model, d, targets, servo)
        lost = d._impl.overflow.astype(jnp.int32) & ~WARP_SOLVER_LIMIT_FLAGS
        return WarpState(
            qpos=d.qpos,
            qvel=d.qvel,
            act=d.act,
            ctrl=d.ctrl,
            qacc_warmstart=d.qacc_warmstart,
            time=d.time,
            sensordata=d.sensordata,
            xpos=d.xpos,
            xmat=d.xmat,
            overflow=state.overflow | lost,
        )

    @jax.custom_batching.custom_vmap
    def tick(model, state, targets, servo):
        return one(data_for(1), model, state, targets, servo)

    @tick.def_vmap
    def _tick_batched(axis_size, in_batched, model, state, targets, servo):
        axes = jax.tree.map(lambda b: 0 if b else None, tuple(in_batched))
        d0 = data_for(axis_size)
        out = jax.vmap(lambda *a: one(d0, *a), in_axes=axes)(model, state, targets, servo)
        return out, jax.tree.map(lambda _: True, out)

    return tick


def _raise_on_warp_overflow(overflow: np.ndarray) -> np.ndarray:
    """Host side of :func:`check_warp_overflow`: raise naming the trials that lost contacts."""
    flags = np.atleast_1d(np.asarray(overflow))
    bad = np.flatnonzero(flags)
    if bad.size:
        from mujoco.mjx.third_party.mujoco_warp import OverflowType

        names = sorted({f.name for i in bad for f in OverflowType if f and flags[i] & f})
        raise RuntimeError(
            f"MuJoCo Warp ran out of contact or constraint capacity ({', '.join(names)}) in "
            f"trial(s) {bad[:20].tolist()} of this batch of {flags.size} (index in the batch): "
            "their contacts or constraint rows were dropped, so their results are void"
        )
    return np.ones(np.shape(overflow), bool)


def check_warp_overflow(overflow: jax.Array, record: Record) -> Record:
    """``record``, after a host check that raises naming every trial of the batch whose Warp
    physics overflowed (``overflow`` != 0): dropped contacts are an error, never a result."""
    ok = jax.pure_callback(
        _raise_on_warp_overflow,
        jax.ShapeDtypeStruct(overflow.shape, jnp.bool_),
        overflow,
        vmap_method="expand_dims",
    )
    return dataclasses.replace(record, pos=jnp.where(ok, record.pos, jnp.nan))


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
        require_warp()
    mj_models = [physics_model(r, settings) for r in members]
    with _WARP_HOST if warp else contextlib.nullcontext():
        models = [mjx.put_model(m, device=device, impl=settings.physics) for m in mj_models]
    if warp:
        # Warp's kernels print each overflow of each trial and step: only the capacity ones, not
        # the solver's iteration limit, which the study's 3 iterations reach at most steps.
        from mujoco.mjx.third_party.mujoco_warp import OverflowType

        warn = int(OverflowType.ALL) & ~WARP_SOLVER_LIMIT_FLAGS
        models = [
            m.replace(opt=m.opt.replace(_impl=m.opt._impl.replace(warn_overflow=warn)))
            for m in models
        ]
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

    step_tick = make_warp_tick(mj_models[0], physics) if warp else physics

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
            data = WarpState.initial(mj_models[0], qpos)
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
        return check_warp_overflow(data.overflow, record) if warp else record

    return rollout
