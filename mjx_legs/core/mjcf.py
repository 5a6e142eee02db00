"""Segmented multi-legged robots as MJCF: one generator for any even leg count >= 4.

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
width 0.22 m and mass 3 kg are kept). Body variants (:mod:`mjx_legs.core.bodies`) differ in
masses, servos, contact softness and body joints only. :func:`generate_mjcf` writes the model
standing in its neutral posture (keyframe "stand", settled in the C engine on soft contacts);
:func:`write_models` regenerates the committed ``models/`` (``python -m mjx_legs.core.robots``).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import mujoco
import numpy as np

from mjx_legs.core import models
from mjx_legs.core.bodies import DEFAULT_BODY, LAB_CONTACT_STIFFNESS, Body
from mjx_legs.core.robots import (
    COMMITTED_BODIES,
    COMMITTED_LAYOUTS,
    JOINTS,
    MODELS_DIR,
    STUDY_ROBOTS,
    Robot,
    leg_names,
    model_path,
    segment_pairs,
)
from mjx_legs.core.servo import hold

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
# [s] written into the MJCF: the default physics step (27 Hz ticks of 64 substeps, the
# converged setting of docs/model.md §4); loop.Settings sets the one a rollout uses.
TIMESTEP = 1.0 / (27 * 64)


@dataclasses.dataclass(frozen=True)
class Layout:
    """How legs are distributed on the body."""

    n_legs: int
    n_segments: int
    pairs_per_segment: int


def layout(n_legs: int, pairs_per_segment: int | None = None) -> Layout:
    """The body layout of an ``n_legs`` robot with ``pairs_per_segment`` pairs of legs per
    segment (None: the default, :func:`mjx_legs.core.robots.segment_pairs`: one pair per segment
    for 4, 6 and 8 legs, 5 segments with 2 pairs each for the study's 20-legged robot).
    """
    pairs = segment_pairs(n_legs, pairs_per_segment)
    return Layout(n_legs, n_legs // 2 // pairs, pairs)


# --- MJCF text --------------------------------------------------------------------------------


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
        yaw_range = ""
        if body.body_yaw_range is not None:
            yaw_range = f' range="{_f(-body.body_yaw_range, body.body_yaw_range)}"'
        # The joint sits in the gap, on the face toward the parent.
        jx = math.copysign(pitch / 2, -dx)
        head = (
            f'{i}<body name="seg{seg}" pos="{_f(dx, 0, 0)}">\n'
            f'{i}  <joint name="seg{seg}_pitch" class="body" pos="{_f(jx, 0, 0)}" axis="0 1 0"/>\n'
            f'{i}  <joint name="seg{seg}_yaw" class="body" pos="{_f(jx, 0, 0)}" axis="0 0 1"'
            f"{yaw_range}/>\n"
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
# its velocity gain included (the explicit scheme, docs/model.md §4; under the implicit one
# loop.physics_model moves the gain into the joints' damping).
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
    """[N m s/rad] damping of each leg joint: its own, friction-like damping (the velocity
    servo's gain is in the servo's torque)."""
    return body.leg_damping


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


# --- The standing model -----------------------------------------------------------------------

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
    """The MJCF text of an ``n_legs`` robot with body variant ``body``
    (:func:`mjx_legs.core.models.spec`; default DEFAULT_BODY) and ``pairs_per_segment`` pairs of
    legs per segment (:func:`layout`; None: the default layout), standing in its neutral
    posture (keyframe "stand")."""
    body = body or DEFAULT_BODY
    lay = layout(n_legs, pairs_per_segment)
    spec = models.spec(body)
    # Build once without a keyframe to find the root height that puts the feet on the floor.
    bare = Robot(n_legs, _xml(lay, None, spec, body), body, spec)
    m = bare.mj_model
    d = mujoco.MjData(m)
    qpos = m.qpos0.copy()
    qpos[bare.leg_qpos_adr] = neutral_joint_angles()[None, :]
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_foot") for n in leg_names(n_legs)]
    lowest = float(np.min(d.geom_xpos[feet, 2]))
    # Feet start just touching the floor (1 mm above, so the first step settles them gently).
    qpos[2] = -lowest + FOOT_RADIUS + 1e-3
    # On soft contacts, at the height where the standing robot settles.
    robot = Robot(n_legs, _xml(lay, qpos, spec, body), body, spec)
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    hold(m, d, robot, neutral_joint_angles(), SETTLE_S)
    if qpos[2] - d.qpos[2] > SETTLE_MIN:
        qpos[2] = round(float(d.qpos[2]), 4)
    return _xml(lay, qpos, spec, body)


def write_models(directory: pathlib.Path = MODELS_DIR) -> list[pathlib.Path]:
    """Regenerate the committed models (:func:`mjx_legs.core.robots.model_path`, with
    ``directory`` for models/): every committed body on the study's robots, then the default
    body's other committed layouts."""
    which = [(n, body, None) for body in COMMITTED_BODIES for n in STUDY_ROBOTS]
    which += [(n, DEFAULT_BODY, pairs) for n, pairs in COMMITTED_LAYOUTS]
    paths = []
    for n, body, pairs in which:
        p = directory / model_path(n, body, pairs).relative_to(MODELS_DIR)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(generate_mjcf(n, body, pairs))
        paths.append(p)
    return paths


def calibrate_foot_timeconst(
    n_legs: int = 6, body: str = "lab", stiffness: float = LAB_CONTACT_STIFFNESS
) -> float:
    """The foot solref time constant [s] at which the standing robot presses its feet in by
    load / ``stiffness`` (C engine, bisection on log time constant). Used to set LAB_BODY."""
    spec = models.spec(body)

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
