"""Segmented multi-legged robots: one MJCF generator for any even leg count >= 4.

Every robot is a row of box segments joined by passive, limited 2-DOF (pitch + yaw) joints.
Each segment carries one or two left/right pairs of legs; every leg has three servoed hinges
(position servos or the lab's velocity servos, by body variant):

- TC  (thorax-coxa): about the body's vertical axis; positive swings the foot forward.
- CTr (coxa-trochanter): about the body's long axis; positive lifts the femur.
- FTi (femur-tibia): knee; the angle between femur and tibia, positive folds the tibia down.

Legs are ordered ``[L1, ..., Lk, R1, ..., Rk]`` with index 1 the front-most leg, ``+x`` is
forward and ``+y`` is left. Only feet and segment boxes collide, and only with the floor.

Sizes follow the lab's robot (docs/model.md), with one change: the segment box is 0.12 m tall
instead of 0.25 m so that its belly clears the floor by about 0.1 m in stance (length 0.31 m,
width 0.22 m and mass 3 kg are kept). Body variants (:class:`Body`, named by
:func:`parse_body`) differ in masses, servos, contact softness and body joints only.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import pathlib
import re

import mujoco
import numpy as np

MODELS_DIR = pathlib.Path(__file__).resolve().parents[2] / "models"

# --- Geometry shared by every body variant [m] ---------------------------------------------
SEGMENT_SIZE = (0.31, 0.22, 0.12)  # length, width, height (height reduced, see module doc)
SEGMENT_GAP = 0.04  # free space between neighbouring boxes, where the passive joint sits
COXA, FEMUR, TIBIA = 0.043, 0.074, 0.142  # link lengths
COXA_RADIUS, FEMUR_RADIUS, TIBIA_RADIUS = 0.021, 0.019, 0.016
FOOT_RADIUS = 0.019
TOUCH_SITE_RADIUS = 1.5 * FOOT_RADIUS  # the touch sensor reads contacts inside this sphere

# --- Joint ranges of the reference robot [deg] --------------------------------------------
TC_RANGE = (-70.0, 70.0)
CTR_RANGE = (-75.0, 75.0)
FTI_RANGE = (20.0, 130.0)

# --- Neutral (stance) posture used as the initial pose [rad] -------------------------------
# The posture the controller commands at its start (o = 0: TC 0, CTr and FTi in stance).
NEUTRAL_TC = 0.0
NEUTRAL_CTR = math.radians(-30.0)
NEUTRAL_FTI = math.radians(64.0)

FLOOR_FRICTION = 1.0
TIMESTEP = 1.0 / 216.0  # [s] written into the MJCF; rollout.Settings sets the one used
SERVO_KINDS = ("position", "velocity")


@dataclasses.dataclass(frozen=True)
class Body:
    """The physical parameters that differ between body variants (docs/model.md: sources).

    Every variant has the same kinematic tree, joints, actuators and sensors, so variants of
    one leg count differ only in numbers and run side by side in one compiled program
    (:func:`mjx_legs.core.rollout.make_rollout` with a :class:`RobotSet`).

    Masses [kg]: segment (box), shoulder (a link rigidly fixed to the segment at each leg,
    ``shoulder_length`` [m] long, which moves the leg outward), coxa, femur, tibia, foot.
    servo: "position" (MuJoCo position servo: ``kp`` [N m/rad], torque limit ``force_limit``
    [N m], joint damping ``leg_damping`` [N m s/rad]) or "velocity" (the lab's velocity servo:
    commanded velocity ``max_vel / 2 * (target - angle)`` [rad/s], clipped to ``max_vel``,
    tracked with gain ``vel_gain`` [N m s/rad] and at most ``power * tanh(|e| + damp)`` [N m],
    e = the angle error over half the joint range; ``damp`` per joint TC, CTr, FTi).
    foot_timeconst: MuJoCo solref time constant [s] of foot contacts (0.02: MuJoCo's default,
    stiff; larger: softer). body_stiffness [N m/rad], body_damping [N m s/rad], body_range
    [rad]: the passive inter-segment joints.
    """

    segment_mass: float = 3.0
    shoulder_mass: float = 0.0
    shoulder_length: float = 0.0
    coxa_mass: float = 0.15
    femur_mass: float = 0.30
    tibia_mass: float = 0.45
    foot_mass: float = 0.10
    servo: str = "position"
    kp: float = 100.0
    force_limit: float = 10.0
    leg_damping: float = 2.0
    leg_armature: float = 0.01
    max_vel: float = 10.0
    power: float = 10.0
    damp: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel_gain: float = 20.0
    foot_timeconst: float = 0.02
    body_stiffness: float = 30.0
    body_damping: float = 2.0
    body_range: float = 0.3

    def __post_init__(self):
        if self.servo not in SERVO_KINDS:
            raise ValueError(f"servo must be one of {SERVO_KINDS}, got {self.servo!r}")


# The body as first written here: ~1 kg legs, stiff MuJoCo contacts, position servos (kp 100,
# 10 N m), soft passive body joints (30 N m/rad, +-0.3 rad).
AS_WRITTEN_BODY = Body()

# The lab's earlier robot code (utils/sim_robots/millipede/millipede.cpp in gorobots_edu):
# 0.95 kg shoulder, coxa, second (femur) and tibia links (the shoulder fixed to the trunk,
# 4.5/43 x 0.53 m long), 0.2 kg feet; OneAxisServoVel servos (maxVel 1.7 x 1.961 pi rad/s,
# gain maxVel / 2, power 10 x 1.962 / (0.035 x 2.2) x coxa length x trunk mass = 163 N m,
# damping 0 on TC and CTr, 0.01 on FTi); soft contacts (about 2000 N/m); the inter-segment
# universal joint held at 0 by a 100 N m velocity servo, i.e. nearly rigid.
_LAB_LINK_MASS = (5.758 / 2.2 - 1.0) * 14.80 / 24 * 19 / 20  # 0.95 kg (millipede.cpp)
LAB_CONTACT_STIFFNESS = 2000.0  # [N/m] soft foot and ground contacts
LAB_BODY = Body(
    shoulder_mass=round(_LAB_LINK_MASS, 3),
    shoulder_length=round(4.5 / 43 * 0.53, 4),
    coxa_mass=round(_LAB_LINK_MASS, 3),
    femur_mass=round(_LAB_LINK_MASS, 3),
    tibia_mass=round(_LAB_LINK_MASS, 3),
    foot_mass=0.2,
    servo="velocity",
    max_vel=round(1.7 * 1.961 * math.pi, 3),
    power=round(10 * 1.962 / (0.035 * 2.2) * (3.5 / 43 * 0.53) * 14.80, 1),
    damp=(0.0, 0.0, 0.01),
    leg_damping=0.0,  # the lab's joints have no damping of their own
    # Calibrated (calibrate_foot_timeconst) so a standing 6-legged lab robot presses each
    # foot in by its load / LAB_CONTACT_STIFFNESS.
    foot_timeconst=0.153,
    body_stiffness=700.0,
    body_damping=10.0,
    body_range=0.03,
)

# Body ingredients: each is a group of LAB_BODY's fields that can replace AS_WRITTEN_BODY's.
BODY_INGREDIENTS = {
    "legs": ("shoulder_mass", "shoulder_length", "coxa_mass", "femur_mass", "tibia_mass",
             "foot_mass"),
    "servo": ("servo", "max_vel", "power", "damp", "vel_gain", "leg_damping"),
    "contact": ("foot_timeconst",),
    "body_joint": ("body_stiffness", "body_damping", "body_range"),
}  # fmt: skip


def body_of(ingredients: frozenset[str] | set[str]) -> Body:
    """AS_WRITTEN_BODY with the lab's values of the named BODY_INGREDIENTS."""
    unknown = set(ingredients) - set(BODY_INGREDIENTS)
    if unknown:
        raise ValueError(
            f"unknown body ingredient {sorted(unknown)[0]!r}; allowed: {', '.join(BODY_INGREDIENTS)}"
        )
    fields = {f: getattr(LAB_BODY, f) for i in ingredients for f in BODY_INGREDIENTS[i]}
    return dataclasses.replace(AS_WRITTEN_BODY, **fields)


@dataclasses.dataclass(frozen=True)
class Layout:
    """How legs are distributed on the body."""

    n_legs: int
    n_segments: int
    pairs_per_segment: int


def layout(n_legs: int, pairs_per_segment: int | None = None) -> Layout:
    """The body layout of an ``n_legs`` robot.

    One pair per segment (4, 6, 8 legs: 2, 3, 4 segments), except the 20-legged robot of the
    study, which has 5 segments with 2 pairs each. Other large leg counts (>= 12 with an even
    number of pairs) also use 2 pairs per segment so that the chain stays short.
    """
    validate_leg_count(n_legs)
    pairs = n_legs // 2
    if pairs_per_segment is None:
        pairs_per_segment = 2 if (n_legs >= 12 and pairs % 2 == 0) else 1
    if pairs_per_segment not in (1, 2) or pairs % pairs_per_segment:
        raise ValueError(
            f"pairs_per_segment={pairs_per_segment} does not divide the {pairs} leg pairs of a "
            f"{n_legs}-legged robot; allowed: 1 or 2 (2 only for an even number of pairs)"
        )
    return Layout(n_legs, pairs // pairs_per_segment, pairs_per_segment)


def validate_leg_count(n_legs: object) -> int:
    if isinstance(n_legs, bool) or not isinstance(n_legs, int | np.integer):
        raise ValueError(f"leg count must be an integer, got {n_legs!r}")
    if n_legs < 4 or n_legs % 2:
        raise ValueError(f"leg count must be even and >= 4 (e.g. 4, 6, 8, 20), got {n_legs}")
    return int(n_legs)


def leg_names(n_legs: int) -> tuple[str, ...]:
    """``('L1', ..., 'Lk', 'R1', ..., 'Rk')``, front to back on each side."""
    k = validate_leg_count(n_legs) // 2
    return tuple(f"L{i}" for i in range(1, k + 1)) + tuple(f"R{i}" for i in range(1, k + 1))


def parse_legs(spec: str | list[str] | tuple[str, ...], n_legs: int) -> tuple[int, ...]:
    """Leg names (``"L1,R3"`` or ``["L1", "R3"]``) -> sorted leg indices, validated.

    Raises ``ValueError`` naming the offending value for an unknown or repeated leg, or for
    more than half of the legs (the study disables at most n_legs / 2).
    """
    names = leg_names(n_legs)
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    items = [str(x).strip().upper() for x in items if str(x).strip()]
    index = []
    for item in items:
        if item not in names:
            raise ValueError(
                f"unknown leg {item!r} for a {n_legs}-legged robot; legs are "
                f"L1..L{n_legs // 2} and R1..R{n_legs // 2}"
            )
        if names.index(item) in index:
            raise ValueError(f"leg {item!r} is named twice in {spec!r}")
        index.append(names.index(item))
    if len(index) > n_legs // 2:
        raise ValueError(
            f"{len(index)} legs to disable ({','.join(items)}) but a {n_legs}-legged robot may "
            f"lose at most {n_legs // 2} (half of its legs)"
        )
    return tuple(sorted(index))


# ------------------------------------------------------------------------------------------
# MJCF generation
# ------------------------------------------------------------------------------------------


def _f(*xs: float) -> str:
    return " ".join(f"{x:.6g}" for x in xs)


def _leg_xml(name: str, x: float, side: int, indent: str, body: Body) -> str:
    """One leg attached at ``x`` on the side ``side`` (+1 left, -1 right) of a segment."""
    w = SEGMENT_SIZE[1] / 2
    s = side
    i = indent
    sh = body.shoulder_length
    # The shoulder is rigid with the segment: it moves the leg outward, and its mass is in
    # the segment's inertial (segment_inertial). Drawn as a sphere of one size in every
    # variant, so that variants share one model structure.
    shoulder = f'{i}<geom class="limb" type="sphere" pos="{_f(x, s * (w + sh / 2), 0)}" size="{COXA_RADIUS}" mass="0"/>\n'
    # Axes are mirrored so that each joint's positive direction means the same on both sides.
    return (
        shoulder
        + f"""{i}<body name="{name}_coxa" pos="{_f(x, s * (w + sh), 0)}">
{i}  <joint name="{name}_TC" class="leg" axis="{_f(0, 0, -s)}" range="{_f(*np.radians(TC_RANGE))}"/>
{i}  <geom class="limb" fromto="{_f(0, 0, 0, 0, s * COXA, 0)}" size="{COXA_RADIUS}" mass="{body.coxa_mass}"/>
{i}  <body name="{name}_femur" pos="{_f(0, s * COXA, 0)}">
{i}    <joint name="{name}_CTr" class="leg" axis="{_f(s, 0, 0)}" range="{_f(*np.radians(CTR_RANGE))}"/>
{i}    <geom class="limb" fromto="{_f(0, 0, 0, 0, s * FEMUR, 0)}" size="{FEMUR_RADIUS}" mass="{body.femur_mass}"/>
{i}    <body name="{name}_tibia" pos="{_f(0, s * FEMUR, 0)}">
{i}      <joint name="{name}_FTi" class="leg" axis="{_f(-s, 0, 0)}" range="{_f(*np.radians(FTI_RANGE))}"/>
{i}      <geom class="limb" fromto="{_f(0, 0, 0, 0, s * TIBIA, 0)}" size="{TIBIA_RADIUS}" mass="{body.tibia_mass}"/>
{i}      <geom name="{name}_foot" class="foot" pos="{_f(0, s * TIBIA, 0)}" size="{FOOT_RADIUS}" mass="{body.foot_mass}"/>
{i}      <site name="{name}_foot" pos="{_f(0, s * TIBIA, 0)}" size="{TOUCH_SITE_RADIUS}"/>
{i}    </body>
{i}  </body>
{i}</body>
"""
    )


def segment_inertia(body: Body, xs: list[float]) -> np.ndarray:
    """(3,) [kg m^2] principal inertia of a segment: the box plus its shoulders (point masses at
    their centres, one pair at each x of ``xs``). Symmetric, so the axes are the segment's."""
    lx, ly, lz = SEGMENT_SIZE
    m = body.segment_mass
    box = m / 12 * np.array([ly**2 + lz**2, lx**2 + lz**2, lx**2 + ly**2])
    y = SEGMENT_SIZE[1] / 2 + body.shoulder_length / 2
    ms = body.shoulder_mass
    pts = sum(2 * ms * np.array([y**2, x**2, x**2 + y**2]) for x in xs)
    return box + pts


def _segment_xml(lay: Layout, seg: int, parent: int | None, depth: int, body: Body) -> str:
    """Segment ``seg`` (0 = front) as a body, with its legs and its children in the chain.

    The tree is rooted at the middle segment and grows forward and backward from it, which
    halves the kinematic depth of long robots (MJX compile time grows with tree depth).
    """
    length = SEGMENT_SIZE[0]
    pitch = length + SEGMENT_GAP
    root = lay.n_segments // 2
    i = "  " * depth
    if parent is None:
        head = f'{i}<body name="seg{seg}" pos="0 0 0">\n{i}  <freejoint name="root"/>\n'
    else:
        dx = (parent - seg) * pitch  # > 0: this segment is in front of (+x of) its parent
        # The joint sits in the gap, on the face toward the parent.
        jx = math.copysign(pitch / 2, -dx)
        head = (
            f'{i}<body name="seg{seg}" pos="{_f(dx, 0, 0)}">\n'
            f'{i}  <joint name="seg{seg}_pitch" class="body" pos="{_f(jx, 0, 0)}" axis="0 1 0"/>\n'
            f'{i}  <joint name="seg{seg}_yaw" class="body" pos="{_f(jx, 0, 0)}" axis="0 0 1"/>\n'
        )
    if lay.pairs_per_segment == 1:
        xs = [0.0]
    else:
        xs = [length / 4, -length / 4]
    inertia = segment_inertia(body, xs)
    out = head + (
        f'{i}  <inertial pos="0 0 0" mass="{body.segment_mass + 2 * len(xs) * body.shoulder_mass:.6g}" '
        f'diaginertia="{_f(*inertia)}"/>\n{i}  <geom name="seg{seg}" class="segment"/>\n'
    )
    if parent is None:
        out += f'{i}  <site name="imu" pos="0 0 0" size="0.01"/>\n'
    for p, x in enumerate(xs):
        leg = seg * lay.pairs_per_segment + p + 1
        out += _leg_xml(f"L{leg}", x, +1, i + "  ", body)
        out += _leg_xml(f"R{leg}", x, -1, i + "  ", body)
    children = []
    if seg <= root and seg - 1 >= 0:
        children.append(seg - 1)
    if seg >= root and seg + 1 < lay.n_segments:
        children.append(seg + 1)
    for c in children:
        out += _segment_xml(lay, c, seg, depth + 1, body)
    return out + f"{i}</body>\n"


# Every servo is a MuJoCo "general" actuator with fixed gain and affine bias, so position and
# velocity servos share one model structure. Position: ctrl = target angle, force = kp (ctrl -
# angle). Velocity: ctrl = a torque the rollout computes every physics step (servo_torque),
# and the servo's velocity gain is joint damping, which MuJoCo's Euler integrator treats
# implicitly: a gain stiff enough to mimic the lab's velocity motor stays stable.
VELOCITY_FORCE_RANGE = 1e4  # [N m] no clamp by MuJoCo: servo_torque applies the limit


def _actuator_defaults(body: Body) -> str:
    if body.servo == "position":
        gain, bias, limit = f"{body.kp}", f"0 {-body.kp} 0", body.force_limit
    else:
        gain, bias, limit = "1", "0 0 0", VELOCITY_FORCE_RANGE
    return (
        f'<general gaintype="fixed" biastype="affine" gainprm="{gain}" biasprm="{bias}" '
        f'ctrllimited="false" forcerange="{_f(-limit, limit)}"/>'
    )


def leg_joint_damping(body: Body) -> float:
    """[N m s/rad] damping of each leg joint: friction-like damping plus a velocity servo's gain."""
    return body.leg_damping + (body.vel_gain if body.servo == "velocity" else 0.0)


def _xml(lay: Layout, key_qpos: np.ndarray | None, body: Body, variant: str) -> str:
    half = [v / 2 for v in SEGMENT_SIZE]
    names = leg_names(lay.n_legs)
    root = _segment_xml(lay, lay.n_segments // 2, None, 2, body)
    acts = "".join(
        f'    <general name="{n}_{j}" joint="{n}_{j}"/>\n' for n in names for j in JOINTS
    )
    sensors = "".join(f'    <touch name="{n}_touch" site="{n}_foot"/>\n' for n in names)
    key = ""
    if key_qpos is not None:
        key = f'  <keyframe>\n    <key name="stand" qpos="{_f(*key_qpos)}"/>\n  </keyframe>\n'
    return f"""<!-- Generated by mjx_legs.robots (do not edit): {lay.n_legs} legs, {lay.n_segments} segments x {lay.pairs_per_segment} pair(s), body "{variant}". -->
<mujoco model="legs{lay.n_legs}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP:.10g}" iterations="3" ls_iterations="6" solver="Newton" cone="pyramidal"/>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.55 0.6 0.7 1"/>
    <default class="segment">
      <geom type="box" size="{_f(*half)}" mass="{body.segment_mass}" contype="1" rgba="0.3 0.45 0.7 1"/>
    </default>
    <default class="limb">
      <geom type="capsule"/>
    </default>
    <default class="foot">
      <!-- priority 1: foot contacts use the foot's solref alone (not a mix with the floor's). -->
      <geom type="sphere" contype="1" priority="1" solref="{body.foot_timeconst:.6g} 1" rgba="0.9 0.6 0.2 1"/>
    </default>
    <default class="leg">
      <!-- Leg joints carry no limit constraint: the servo's command range keeps them in range. -->
      <joint type="hinge" limited="false" damping="{leg_joint_damping(body):.6g}" armature="{body.leg_armature}"/>
    </default>
    <default class="body">
      <joint type="hinge" range="{_f(-body.body_range, body.body_range)}" stiffness="{body.body_stiffness}" damping="{body.body_damping}"/>
    </default>
    {_actuator_defaults(body)}
    <site type="sphere" rgba="0 0 0 0"/>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" conaffinity="1" friction="{FLOOR_FRICTION} 0.005 0.0001" rgba="0.8 0.8 0.8 1"/>
{root}  </worldbody>
  <actuator>
{acts}  </actuator>
  <sensor>
{sensors}  </sensor>
{key}</mujoco>
"""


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


# Feet of a soft-contact body sink into the floor under load (about 2.7 cm on the lab's soft
# contacts, under 3 mm on stiff ones); a robot whose root settles more than this [m] below the
# touching height starts at its settled height instead (no drop at t = 0).
SETTLE_MIN = 0.01
SETTLE_S = 2.0  # [s] of holding the stance posture to find the settled height


def neutral_joint_angles() -> np.ndarray:
    """(3,) [rad] TC, CTr, FTi of the neutral stance posture."""
    return np.array([NEUTRAL_TC, NEUTRAL_CTR, NEUTRAL_FTI])


def generate_mjcf(
    n_legs: int, body: str | None = None, pairs_per_segment: int | None = None
) -> str:
    """The MJCF text of an ``n_legs`` robot with body variant ``body`` (see :func:`parse_body`;
    default DEFAULT_BODY), standing in its neutral posture (keyframe "stand")."""
    body = body or DEFAULT_BODY
    lay = layout(n_legs, pairs_per_segment)
    spec = parse_body(body)
    # Build once without a keyframe to find the root height that puts the feet on the floor.
    m = mujoco.MjModel.from_xml_string(_xml(lay, None, spec, body))
    d = mujoco.MjData(m)
    qpos = m.qpos0.copy()
    idx = _leg_qpos_adr(m, leg_names(n_legs))
    qpos[idx] = neutral_joint_angles()[None, :]
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_foot") for n in leg_names(n_legs)]
    lowest = float(np.min(d.geom_xpos[feet, 2]))
    # Feet start just touching the floor (1 mm above, so the first step settles them gently).
    qpos[2] = -lowest + FOOT_RADIUS + 1e-3
    # On soft contacts, at the height where the standing robot settles.
    robot = Robot(n_legs, _xml(lay, qpos, spec, body), body)
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    hold(m, d, robot, neutral_joint_angles(), SETTLE_S)
    if qpos[2] - d.qpos[2] > SETTLE_MIN:
        qpos[2] = round(float(d.qpos[2]), 4)
    return _xml(lay, qpos, spec, body)


def _leg_qpos_adr(m: mujoco.MjModel, names: tuple[str, ...]) -> np.ndarray:
    """(L, 3) qpos addresses of TC, CTr, FTi for each leg."""
    return np.array(
        [
            [
                m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_{j}")]
                for j in JOINTS
            ]
            for n in names
        ]
    )


JOINTS = ("TC", "CTr", "FTi")
STUDY_ROBOTS = (4, 6, 8, 20)

# --- Body variants by name ------------------------------------------------------------------
# "as_written" or "lab", optionally followed by "+ingredient" (take the lab's value) or
# "-ingredient" (keep the as-written value) terms, e.g. "as_written+servo", "lab-contact".
BODY_BASES = ("as_written", "lab")
# The default body, chosen by the rule in docs/model.md (the study's text first, the lab's
# code second): the lab's body, except the inter-segment joint, which the study describes
# as passive with about +-0.3 rad of travel (the lab's code holds it nearly rigid).
DEFAULT_BODY = "lab-body_joint"
# Written to models/ (a test checks they match): the default there, the others below it.
COMMITTED_BODIES = (DEFAULT_BODY, "as_written", "lab")


def parse_ingredients(name: str, allowed: tuple[str, ...], kind: str) -> frozenset[str]:
    """The lab ingredients a name switches on: "as_written" (none) or "lab" (all of ``allowed``),
    then "+ingredient" / "-ingredient" terms. Raises ValueError naming the ``kind`` and value."""
    parts = re.split(r"([+-])", str(name))
    base, terms = parts[0], list(zip(parts[1::2], parts[2::2], strict=True))
    if base not in BODY_BASES:
        raise ValueError(
            f"unknown {kind} {name!r}: it must start with one of {', '.join(BODY_BASES)}, "
            f"optionally followed by +ingredient or -ingredient ({', '.join(allowed)})"
        )
    out = set(allowed) if base == "lab" else set()
    for sign, ingredient in terms:
        if ingredient not in allowed:
            raise ValueError(
                f"unknown {kind} ingredient {ingredient!r} in {name!r}; allowed: "
                f"{', '.join(allowed)}"
            )
        (out.add if sign == "+" else out.discard)(ingredient)
    return frozenset(out)


def body_ingredients(name: str) -> frozenset[str]:
    """The lab ingredients of a body variant name (raises ValueError naming what is wrong)."""
    return parse_ingredients(name, tuple(BODY_INGREDIENTS), "body")


def body_name(ingredients: frozenset[str] | set[str]) -> str:
    """The canonical name of a set of body ingredients: the shorter of "as_written+..." and
    "lab-..." (ingredients in BODY_INGREDIENTS order), so equal bodies share one name."""
    on = [i for i in BODY_INGREDIENTS if i in ingredients]
    off = [i for i in BODY_INGREDIENTS if i not in ingredients]
    plus = "as_written" + "".join(f"+{i}" for i in on)
    minus = "lab" + "".join(f"-{i}" for i in off)
    return minus if len(off) < len(on) else plus


def parse_body(name: str) -> Body:
    """The :class:`Body` of a variant name such as "lab", "as_written+servo" or "lab-contact"."""
    return body_of(body_ingredients(name))


def model_path(n_legs: int, body: str = DEFAULT_BODY) -> pathlib.Path:
    sub = MODELS_DIR if body == DEFAULT_BODY else MODELS_DIR / body
    return sub / f"legs{n_legs}.xml"


def write_models(directory: pathlib.Path = MODELS_DIR) -> list[pathlib.Path]:
    """Regenerate the committed models: the default body in ``directory``, others below it."""
    paths = []
    for body in COMMITTED_BODIES:
        sub = directory if body == DEFAULT_BODY else directory / body
        sub.mkdir(parents=True, exist_ok=True)
        for n in STUDY_ROBOTS:
            p = sub / f"legs{n}.xml"
            p.write_text(generate_mjcf(n, body))
            paths.append(p)
    return paths


# ------------------------------------------------------------------------------------------
# The robot as the rest of mjx_legs sees it
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Robot:
    """A robot, its MJCF and the ids the controller needs, resolved once on the host.

    Hashable and static: it may be closed over by jitted code. Arrays are numpy.
    body: the body variant's name (:func:`parse_body`).
    """

    n_legs: int
    xml: str = dataclasses.field(repr=False)
    body: str = DEFAULT_BODY

    @property
    def leg_names(self) -> tuple[str, ...]:
        return leg_names(self.n_legs)

    @functools.cached_property
    def spec(self) -> Body:
        return parse_body(self.body)

    @functools.cached_property
    def mj_model(self) -> mujoco.MjModel:
        return mujoco.MjModel.from_xml_string(self.xml)

    @functools.cached_property
    def model_hash(self) -> str:
        return hashlib.sha256(self.xml.encode()).hexdigest()[:16]

    @functools.cached_property
    def leg_qpos_adr(self) -> np.ndarray:
        """(L, 3) qpos addresses of each leg's TC, CTr, FTi."""
        return _leg_qpos_adr(self.mj_model, self.leg_names)

    @functools.cached_property
    def leg_dof_adr(self) -> np.ndarray:
        """(L, 3) qvel addresses of each leg's TC, CTr, FTi."""
        m = self.mj_model
        return np.array(
            [
                [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_{j}")]
                 for j in JOINTS]
                for n in self.leg_names
            ]
        )  # fmt: skip

    @functools.cached_property
    def leg_actuators(self) -> np.ndarray:
        """(L, 3) actuator ids of each leg's TC, CTr, FTi servos."""
        m = self.mj_model
        return np.array(
            [
                [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{n}_{j}") for j in JOINTS]
                for n in self.leg_names
            ]
        )

    @functools.cached_property
    def touch_adr(self) -> np.ndarray:
        """(L,) sensordata addresses of the foot touch sensors."""
        m = self.mj_model
        ids = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{n}_touch") for n in self.leg_names
        ]
        return np.asarray(m.sensor_adr[ids])

    @functools.cached_property
    def root_body(self) -> int:
        return mujoco.mj_name2id(
            self.mj_model, mujoco.mjtObj.mjOBJ_BODY, f"seg{self.n_segments // 2}"
        )

    @functools.cached_property
    def n_segments(self) -> int:
        return sum(
            1
            for b in range(self.mj_model.nbody)
            if (mujoco.mj_id2name(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, b) or "").startswith(
                "seg"
            )
        )

    @functools.cached_property
    def stand_qpos(self) -> np.ndarray:
        """(nq,) the neutral standing pose (keyframe "stand")."""
        m = self.mj_model
        return m.key_qpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "stand")].copy()

    @functools.cached_property
    def total_mass(self) -> float:
        return float(np.sum(self.mj_model.body_mass))

    @property
    def weight_per_leg(self) -> float:
        """[N] the robot's weight shared equally by all legs."""
        return self.total_mass * float(-self.mj_model.opt.gravity[2]) / self.n_legs

    @functools.cached_property
    def joint_ranges(self) -> np.ndarray:
        """(3, 2) [rad] range of TC, CTr, FTi (same for every leg): the servos' command range."""
        m = self.mj_model
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"L1_{j}") for j in JOINTS]
        return np.array(m.jnt_range[joints])


@dataclasses.dataclass(frozen=True)
class RobotSet:
    """Body variants of one leg count that run side by side in one compiled program.

    members: the variants, in the order a trial's body index refers to. All share one
    kinematic structure (checked when the rollout stacks their models).
    """

    members: tuple[Robot, ...]

    def __post_init__(self):
        if not self.members or len({r.n_legs for r in self.members}) != 1:
            raise ValueError("a RobotSet needs one or more robots of one leg count")
        if len({r.body for r in self.members}) != len(self.members):
            raise ValueError(f"body variants named twice in {self.bodies}")

    @property
    def n_legs(self) -> int:
        return self.members[0].n_legs

    @property
    def bodies(self) -> tuple[str, ...]:
        return tuple(r.body for r in self.members)

    @property
    def leg_names(self) -> tuple[str, ...]:
        return leg_names(self.n_legs)

    @property
    def mj_model(self) -> mujoco.MjModel:
        return self.members[0].mj_model

    @functools.cached_property
    def model_hash(self) -> str:
        if len(self.members) == 1:
            return self.members[0].model_hash
        text = "".join(r.model_hash for r in self.members)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def index(self, body: str) -> int:
        return self.bodies.index(body)


def robot_set(robot: Robot | RobotSet) -> RobotSet:
    return robot if isinstance(robot, RobotSet) else RobotSet((robot,))


def load_robot(n_legs: int, body: str = DEFAULT_BODY) -> Robot:
    """The committed model of an ``n_legs`` robot with body variant ``body`` (generated on the
    fly for other leg counts and variants).

    Raises ``ValueError`` naming the value for a leg count that is odd or < 4, or an unknown
    body variant.
    """
    validate_leg_count(n_legs)
    body_ingredients(body)
    path = model_path(n_legs, body)
    xml = path.read_text() if path.exists() else generate_mjcf(n_legs, body)
    return Robot(n_legs=n_legs, xml=xml, body=body)


def load_set(n_legs: int, bodies: tuple[str, ...] | list[str]) -> RobotSet:
    """The body variants ``bodies`` (in that order) of the ``n_legs`` robot as one set."""
    return RobotSet(tuple(load_robot(n_legs, b) for b in bodies))


def calibrate_foot_timeconst(
    n_legs: int = 6, body: str = "lab", stiffness: float = LAB_CONTACT_STIFFNESS
) -> float:
    """The foot solref time constant [s] at which the standing robot presses its feet in by
    load / ``stiffness`` (C engine, bisection on log time constant). Used to set LAB_BODY."""
    spec = parse_body(body)

    def mean_stiffness(tc: float) -> float:
        b = dataclasses.replace(spec, foot_timeconst=tc)
        robot = Robot(n_legs, generate_mjcf(n_legs, body), body)
        robot = dataclasses.replace(robot, xml=_xml(layout(n_legs), robot.stand_qpos, b, body))
        m = robot.mj_model
        d = mujoco.MjData(m)
        d.qpos[:] = robot.stand_qpos
        hold(m, d, robot, neutral_joint_angles(), 3.0)
        feet = {
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_foot") for n in leg_names(n_legs)
        }
        ks, f = [], np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            if {c.geom1, c.geom2} & feet and c.dist < 0:
                mujoco.mj_contactForce(m, d, i, f)
                ks.append(f[0] / -c.dist)
        return float(np.median(ks))

    lo, hi = math.log(0.005), math.log(1.0)
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        # Softer (larger time constant) -> lower stiffness.
        lo, hi = (mid, hi) if mean_stiffness(math.exp(mid)) > stiffness else (lo, mid)
    return math.exp(0.5 * (lo + hi))


if __name__ == "__main__":
    for path in write_models():
        print("wrote", path)
