"""Segmented multi-legged robots: one MJCF generator for any even leg count >= 4.

Every robot is a row of box segments joined by passive, limited 2-DOF (pitch + yaw) joints.
Each segment carries one or two left/right pairs of legs; every leg has three
position-servoed hinges:

- TC  (thorax-coxa): about the body's vertical axis; positive swings the foot forward.
- CTr (coxa-trochanter): about the body's long axis; positive lifts the femur.
- FTi (femur-tibia): knee; the angle between femur and tibia, positive folds the tibia down.

Legs are ordered ``[L1, ..., Lk, R1, ..., Rk]`` with index 1 the front-most leg, ``+x`` is
forward and ``+y`` is left. Only feet and segment boxes collide, and only with the floor.

Sizes follow the reference robot of SPEC §2, with one documented change: the segment box is
0.12 m tall instead of 0.25 m so that its belly clears the floor by about 0.1 m in stance
(length 0.31 m, width 0.22 m and mass 3 kg are kept).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import pathlib

import mujoco
import numpy as np

MODELS_DIR = pathlib.Path(__file__).resolve().parent.parent / "models"

# --- Reference geometry (SPEC §2) [m, kg] -------------------------------------------------
SEGMENT_SIZE = (0.31, 0.22, 0.12)  # length, width, height (height reduced, see module doc)
SEGMENT_MASS = 3.0
SEGMENT_GAP = 0.04  # free space between neighbouring boxes, where the passive joint sits
COXA, FEMUR, TIBIA = 0.043, 0.074, 0.142  # link lengths
COXA_RADIUS, FEMUR_RADIUS, TIBIA_RADIUS = 0.021, 0.019, 0.016
FOOT_RADIUS = 0.019
# 1 kg per leg, split by link length (the foot is a small point mass at the tip).
COXA_MASS, FEMUR_MASS, TIBIA_MASS, FOOT_MASS = 0.15, 0.30, 0.45, 0.10
TOUCH_SITE_RADIUS = 1.5 * FOOT_RADIUS  # the touch sensor reads contacts inside this sphere

# --- Joint ranges of the reference robot (SPEC §1) [deg] ----------------------------------
TC_RANGE = (-70.0, 70.0)
CTR_RANGE = (-75.0, 75.0)
FTI_RANGE = (20.0, 130.0)

# --- Passive body joints ------------------------------------------------------------------
BODY_JOINT_RANGE = 0.3  # [rad], SPEC §2
# Not given by the study: a soft spring keeps the chain straight when unloaded, damping
# removes the ringing of a 3 kg box on a spring. Chosen so a segment sags < 0.05 rad.
BODY_JOINT_STIFFNESS = 30.0  # [N m / rad]
BODY_JOINT_DAMPING = 2.0  # [N m s / rad]

# --- Servos -------------------------------------------------------------------------------
# "Strong position servos" (SPEC §2). kp: a stance leg carrying a third of the 6-legged
# robot's weight deflects about 0.03 rad. Joint damping (integrated implicitly by MuJoCo)
# gives a damping ratio near 0.7; armature keeps the stiff servo stable at dt = 4.6 ms.
# The torque limit is about 4x what a stance leg needs to carry its share of the weight
# (2.6 N m on CTr). With 30 N m the commanded 30-degree CTr steps at swing onset kicked the
# whole robot off the ground (body height 0.10-0.25 m, feet loaded in only a third of the
# commanded stance); 10 N m keeps it walking rather than hopping (measured on 6 legs, 30 s).
SERVO_KP = 100.0  # [N m / rad]
SERVO_FORCE_LIMIT = 10.0  # [N m]
LEG_JOINT_DAMPING = 2.0  # [N m s / rad]
LEG_JOINT_ARMATURE = 0.01  # [kg m^2]

# --- Neutral (stance) posture used as the initial pose [rad] -------------------------------
# The posture the controller commands at its start (o = 0: TC 0, CTr and FTi in stance).
NEUTRAL_TC = 0.0
NEUTRAL_CTR = math.radians(-30.0)
NEUTRAL_FTI = math.radians(64.0)

FLOOR_FRICTION = 1.0
TIMESTEP = 1.0 / 216.0  # [s] 8 physics steps per 27 Hz controller step (settings may change it)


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


def _leg_xml(name: str, x: float, side: int, indent: str) -> str:
    """One leg attached at ``x`` on the side ``side`` (+1 left, -1 right) of a segment."""
    w = SEGMENT_SIZE[1] / 2
    s = side
    i = indent
    # Axes are mirrored so that each joint's positive direction means the same on both sides.
    return f"""{i}<body name="{name}_coxa" pos="{_f(x, s * w, 0)}">
{i}  <joint name="{name}_TC" class="leg" axis="{_f(0, 0, -s)}"/>
{i}  <geom class="limb" fromto="{_f(0, 0, 0, 0, s * COXA, 0)}" size="{COXA_RADIUS}" mass="{COXA_MASS}"/>
{i}  <body name="{name}_femur" pos="{_f(0, s * COXA, 0)}">
{i}    <joint name="{name}_CTr" class="leg" axis="{_f(s, 0, 0)}"/>
{i}    <geom class="limb" fromto="{_f(0, 0, 0, 0, s * FEMUR, 0)}" size="{FEMUR_RADIUS}" mass="{FEMUR_MASS}"/>
{i}    <body name="{name}_tibia" pos="{_f(0, s * FEMUR, 0)}">
{i}      <joint name="{name}_FTi" class="leg" axis="{_f(-s, 0, 0)}"/>
{i}      <geom class="limb" fromto="{_f(0, 0, 0, 0, s * TIBIA, 0)}" size="{TIBIA_RADIUS}" mass="{TIBIA_MASS}"/>
{i}      <geom name="{name}_foot" class="foot" pos="{_f(0, s * TIBIA, 0)}" size="{FOOT_RADIUS}" mass="{FOOT_MASS}"/>
{i}      <site name="{name}_foot" pos="{_f(0, s * TIBIA, 0)}" size="{TOUCH_SITE_RADIUS}"/>
{i}    </body>
{i}  </body>
{i}</body>
"""


def _segment_xml(lay: Layout, seg: int, parent: int | None, depth: int) -> str:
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
    out = head + f'{i}  <geom name="seg{seg}" class="segment"/>\n'
    if parent is None:
        out += f'{i}  <site name="imu" pos="0 0 0" size="0.01"/>\n'
    if lay.pairs_per_segment == 1:
        xs = [0.0]
    else:
        xs = [length / 4, -length / 4]
    for p, x in enumerate(xs):
        leg = seg * lay.pairs_per_segment + p + 1
        out += _leg_xml(f"L{leg}", x, +1, i + "  ")
        out += _leg_xml(f"R{leg}", x, -1, i + "  ")
    children = []
    if seg <= root and seg - 1 >= 0:
        children.append(seg - 1)
    if seg >= root and seg + 1 < lay.n_segments:
        children.append(seg + 1)
    for c in children:
        out += _segment_xml(lay, c, seg, depth + 1)
    return out + f"{i}</body>\n"


def _xml(lay: Layout, key_qpos: np.ndarray | None) -> str:
    half = [v / 2 for v in SEGMENT_SIZE]
    names = leg_names(lay.n_legs)
    tc, ctr, fti = (np.radians(r) for r in (TC_RANGE, CTR_RANGE, FTI_RANGE))
    body = _segment_xml(lay, lay.n_segments // 2, None, 2)
    acts = "".join(
        f'    <position name="{n}_{j}" joint="{n}_{j}" ctrlrange="{_f(*rng)}"/>\n'
        for n in names
        for j, rng in (("TC", tc), ("CTr", ctr), ("FTi", fti))
    )
    sensors = "".join(f'    <touch name="{n}_touch" site="{n}_foot"/>\n' for n in names)
    key = ""
    if key_qpos is not None:
        key = f'  <keyframe>\n    <key name="stand" qpos="{_f(*key_qpos)}"/>\n  </keyframe>\n'
    return f"""<!-- Generated by mjx_legs.robots (do not edit): {lay.n_legs} legs, {lay.n_segments} segments x {lay.pairs_per_segment} pair(s). -->
<mujoco model="legs{lay.n_legs}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP:.10g}" iterations="3" ls_iterations="6" solver="Newton" cone="pyramidal"/>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.55 0.6 0.7 1"/>
    <default class="segment">
      <geom type="box" size="{_f(*half)}" mass="{SEGMENT_MASS}" contype="1" rgba="0.3 0.45 0.7 1"/>
    </default>
    <default class="limb">
      <geom type="capsule"/>
    </default>
    <default class="foot">
      <geom type="sphere" contype="1" rgba="0.9 0.6 0.2 1"/>
    </default>
    <default class="leg">
      <!-- Leg joints carry no limit constraint: the servo's clamped ctrlrange keeps them in range. -->
      <joint type="hinge" damping="{LEG_JOINT_DAMPING}" armature="{LEG_JOINT_ARMATURE}"/>
    </default>
    <default class="body">
      <joint type="hinge" range="{_f(-BODY_JOINT_RANGE, BODY_JOINT_RANGE)}" stiffness="{BODY_JOINT_STIFFNESS}" damping="{BODY_JOINT_DAMPING}"/>
    </default>
    <position kp="{SERVO_KP}" forcerange="{_f(-SERVO_FORCE_LIMIT, SERVO_FORCE_LIMIT)}"/>
    <site type="sphere" rgba="0 0 0 0"/>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" conaffinity="1" friction="{FLOOR_FRICTION} 0.005 0.0001" rgba="0.8 0.8 0.8 1"/>
{body}  </worldbody>
  <actuator>
{acts}  </actuator>
  <sensor>
{sensors}  </sensor>
{key}</mujoco>
"""


def neutral_joint_angles() -> np.ndarray:
    """(3,) [rad] TC, CTr, FTi of the neutral stance posture."""
    return np.array([NEUTRAL_TC, NEUTRAL_CTR, NEUTRAL_FTI])


def generate_mjcf(n_legs: int, pairs_per_segment: int | None = None) -> str:
    """The MJCF text of an ``n_legs`` robot standing in its neutral posture (keyframe "stand")."""
    lay = layout(n_legs, pairs_per_segment)
    # Build once without a keyframe to find the root height that puts the feet on the floor.
    m = mujoco.MjModel.from_xml_string(_xml(lay, None))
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
    return _xml(lay, qpos)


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


def model_path(n_legs: int) -> pathlib.Path:
    return MODELS_DIR / f"legs{n_legs}.xml"


def write_models(directory: pathlib.Path = MODELS_DIR) -> list[pathlib.Path]:
    """Regenerate the committed models of the study's robots."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for n in STUDY_ROBOTS:
        p = directory / f"legs{n}.xml"
        p.write_text(generate_mjcf(n))
        paths.append(p)
    return paths


# ------------------------------------------------------------------------------------------
# The robot as the rest of mjx_legs sees it
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Robot:
    """A robot, its MJCF and the ids the controller needs, resolved once on the host.

    Hashable and static: it may be closed over by jitted code. Arrays are numpy.
    """

    n_legs: int
    xml: str = dataclasses.field(repr=False)

    @property
    def leg_names(self) -> tuple[str, ...]:
        return leg_names(self.n_legs)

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
        """[N] the robot's weight shared equally by all legs: the unit of foot load F."""
        return self.total_mass * float(-self.mj_model.opt.gravity[2]) / self.n_legs

    @functools.cached_property
    def joint_ranges(self) -> np.ndarray:
        """(3, 2) [rad] servo command range of TC, CTr, FTi (same for every leg)."""
        m = self.mj_model
        return np.array(m.actuator_ctrlrange[self.leg_actuators[0]])


def load_robot(n_legs: int) -> Robot:
    """The committed model of an ``n_legs`` robot (generated on the fly for other counts).

    Raises ``ValueError`` naming the value for a leg count that is odd or < 4.
    """
    validate_leg_count(n_legs)
    path = model_path(n_legs)
    xml = path.read_text() if path.exists() else generate_mjcf(n_legs)
    return Robot(n_legs=n_legs, xml=xml)


if __name__ == "__main__":
    for path in write_models():
        print("wrote", path)
