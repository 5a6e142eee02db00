"""Body variants: the physical numbers that differ between versions of one robot, and their names.

:class:`Body` holds them (masses, servo kind and gains, foot contact softness, the passive
inter-segment joints). Two bodies are written out: AS_WRITTEN_BODY, the body as first written
here, and LAB_BODY, the lab's robot (sources in docs/model.md). A variant is named by a base,
"as_written" or "lab", and "+ingredient" / "-ingredient" terms that take or drop groups of the
lab's values (BODY_INGREDIENTS): :func:`parse_body` turns a name into its :class:`Body`,
:func:`body_name` a set of ingredients into its canonical name. Every variant has the same
kinematic tree (:mod:`mjx_legs.core.mjcf`), so variants of one leg count run side by side in one
compiled program.
"""

from __future__ import annotations

import dataclasses
import math
import re

SERVO_KINDS = ("position", "velocity")


@dataclasses.dataclass(frozen=True)
class Body:
    """The physical parameters that differ between body variants (docs/model.md: sources).

    Every variant has the same kinematic tree, joints, actuators and sensors, so variants of
    one leg count differ only in numbers and run side by side in one compiled program
    (:func:`mjx_legs.core.rollout.make_rollout` with a :class:`mjx_legs.core.robots.RobotSet`).

    Masses [kg]: segment (box), shoulder (a link rigidly fixed to the segment at each leg,
    ``shoulder_length`` [m] long, which moves the leg outward), coxa, femur, tibia, foot.
    servo: "position" (MuJoCo position servo: ``kp`` [N m/rad], torque limit ``force_limit``
    [N m], joint damping ``leg_damping`` [N m s/rad]) or "velocity" (the lab's velocity servo:
    commanded velocity ``max_vel / 2 * (target - angle)`` [rad/s], clipped to ``max_vel``,
    tracked with gain ``vel_gain`` [N m s/rad] and at most ``power * tanh(|e| + damp)`` [N m],
    e = the angle error over half the joint range; ``damp`` per joint TC, CTr, FTi).
    foot_timeconst: MuJoCo solref time constant [s] of foot contacts (0.02: MuJoCo's default,
    stiff; larger: softer). body_stiffness [N m/rad], body_damping [N m s/rad], body_range
    [rad]: the passive inter-segment joints (pitch and yaw); body_yaw_range [rad], if set, the
    range of the yaw axis alone (None: body_range).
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
    body_yaw_range: float | None = None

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
    # Calibrated (mjcf.calibrate_foot_timeconst) so a standing 6-legged lab robot presses each
    # foot in by its load / LAB_CONTACT_STIFFNESS.
    foot_timeconst=0.153,
    body_stiffness=700.0,
    body_damping=10.0,
    body_range=0.03,
)

# The turning ablation (REPORT.md §8): the default body with the inter-segment joints' yaw axis
# held within +-0.001 rad (locked; a range of 0 would turn MuJoCo's limit off), pitch as before.
YAW_LOCK_RANGE = 0.001
LAB_YAW_LOCKED_BODY = dataclasses.replace(LAB_BODY, body_yaw_range=YAW_LOCK_RANGE)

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
            f"unknown body ingredient {sorted(unknown)[0]!r}; "
            f"allowed: {', '.join(BODY_INGREDIENTS)}"
        )
    fields = {f: getattr(LAB_BODY, f) for i in ingredients for f in BODY_INGREDIENTS[i]}
    return dataclasses.replace(AS_WRITTEN_BODY, **fields)


# --- Body variants by name --------------------------------------------------------------------
# "as_written" or "lab", optionally followed by "+ingredient" (take the lab's value) or
# "-ingredient" (keep the as-written value) terms, e.g. "as_written+servo", "lab-contact".
BODY_BASES = ("as_written", "lab")
# The default body, chosen by the rule in docs/model.md §8 (the study's text first, the lab's
# code second): the study gives no numbers for the body, so every number is the lab's,
# the inter-segment joint's stops at about +-0.03 rad included.
DEFAULT_BODY = "lab"


def parse_ingredients(
    name: str, allowed: tuple[str, ...], kind: str, registered: tuple[str, ...] = BODY_BASES
) -> frozenset[str]:
    """The lab ingredients a name switches on: "as_written" (none) or "lab" (all of ``allowed``),
    then "+ingredient" / "-ingredient" terms. Raises ValueError naming the ``kind`` and value
    (and the ``registered`` names, which the caller also accepts)."""
    parts = re.split(r"([+-])", str(name))
    base, terms = parts[0], list(zip(parts[1::2], parts[2::2], strict=True))
    if base not in BODY_BASES:
        raise ValueError(
            f"unknown {kind} {name!r}: one of {', '.join(registered)}, or "
            f"{' or '.join(BODY_BASES)} followed by +ingredient or -ingredient terms "
            f"({', '.join(allowed)})"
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


def body_ingredients(name: str, registered: tuple[str, ...] = BODY_BASES) -> frozenset[str]:
    """The lab ingredients of a body variant name (raises ValueError naming what is wrong and
    the ``registered`` names the caller also accepts)."""
    return parse_ingredients(name, tuple(BODY_INGREDIENTS), "body", registered)


def body_name(ingredients: frozenset[str] | set[str]) -> str:
    """The canonical name of a set of body ingredients: the shorter of "as_written+..." and
    "lab-..." (ingredients in BODY_INGREDIENTS order), so equal bodies share one name."""
    on = [i for i in BODY_INGREDIENTS if i in ingredients]
    off = [i for i in BODY_INGREDIENTS if i not in ingredients]
    plus = "as_written" + "".join(f"+{i}" for i in on)
    minus = "lab" + "".join(f"-{i}" for i in off)
    return minus if len(off) < len(on) else plus


def parse_body(name: str, registered: tuple[str, ...] = BODY_BASES) -> Body:
    """The :class:`Body` of a variant name such as "lab", "as_written+servo" or "lab-contact"."""
    return body_of(body_ingredients(name, registered))
