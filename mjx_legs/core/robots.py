"""A robot as the rest of mjx_legs sees it: its legs' names, the ids the controller needs, and
the committed models it loads.

Legs are ordered ``[L1, ..., Lk, R1, ..., Rk]`` with index 1 the front-most leg
(:func:`leg_names`; :func:`parse_legs` reads names such as ``"L1,R3"``). A robot's segment
layout is its pairs of legs per segment, 1 or 2 (:func:`segment_pairs`: the default, or a
model's choice). :class:`Robot` is one model (MJCF text, body variant, layout) with the names
resolved to MuJoCo ids once on the host; :class:`RobotSet` is the variants of one leg count
that run side by side. :func:`load_robot` / :func:`load_set` read the committed models of
``models/`` and generate the others (:mod:`mjx_legs.core.mjcf`; the bodies in
:mod:`mjx_legs.core.bodies`).
``python -m mjx_legs.core.robots`` regenerates the committed models.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import pathlib

import mujoco
import numpy as np

from mjx_legs.core import models
from mjx_legs.core.bodies import DEFAULT_BODY, Body

MODELS_DIR = pathlib.Path(__file__).resolve().parents[2] / "models"
JOINTS = ("TC", "CTr", "FTi")
STUDY_ROBOTS = (4, 6, 8, 20)
# Written to models/ (a test checks they match): the default there, the others below it.
COMMITTED_BODIES = (DEFAULT_BODY, "as_written", "lab-body_joint")
# (leg count, pairs per segment) of the default body written to models/ besides the default
# layouts: the morphology ablation's 8 legs as 2 x 2 and 20 legs as 10 x 1 (docs/model.md §3.1).
COMMITTED_LAYOUTS = ((8, 2), (20, 1))


# --- Legs -------------------------------------------------------------------------------------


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


def segment_pairs(n_legs: int, pairs_per_segment: int | None = None) -> int:
    """The pairs of legs per segment of an ``n_legs`` robot: ``pairs_per_segment`` (1 or 2), or
    if None the default layout: one pair per segment (4, 6, 8 legs), two for 20 legs as in the
    study, and two for the other leg counts >= 12 with an even number of pairs (a shorter chain).

    Raises ``ValueError`` naming the value for a layout that does not divide the leg pairs.
    """
    pairs = validate_leg_count(n_legs) // 2
    if pairs_per_segment is None:
        return 2 if (n_legs >= 12 and pairs % 2 == 0) else 1
    if (
        isinstance(pairs_per_segment, bool)
        or pairs_per_segment not in models.LAYOUTS
        or pairs % pairs_per_segment
    ):
        raise ValueError(
            f"pairs_per_segment={pairs_per_segment!r} does not divide the {pairs} leg pairs of a "
            f"{n_legs}-legged robot; allowed: 1 or 2 (2 only for an even number of pairs)"
        )
    return int(pairs_per_segment)


# --- The robot --------------------------------------------------------------------------------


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


@dataclasses.dataclass(frozen=True)
class Robot:
    """A robot, its MJCF and the ids the controller needs, resolved once on the host.

    Hashable and static: it may be closed over by jitted code. Arrays are numpy.
    body: the body variant's name (:func:`mjx_legs.core.models.spec`); spec: its numbers,
    carried with the robot (to the C engine's worker processes too). The segment layout is in
    the MJCF (:attr:`pairs_per_segment`, :attr:`n_segments`).
    """

    n_legs: int
    xml: str = dataclasses.field(repr=False)
    body: str = DEFAULT_BODY
    spec: Body = dataclasses.field(default=None, repr=False)  # type: ignore[assignment]

    def __post_init__(self):
        if self.spec is None:
            object.__setattr__(self, "spec", models.spec(self.body))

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

    @property
    def pairs_per_segment(self) -> int:
        """Pairs of legs per segment (1 or 2), read from the model."""
        return self.n_legs // 2 // self.n_segments

    @property
    def variant(self) -> tuple[str, int]:
        """(body, pairs_per_segment): what tells the members of a :class:`RobotSet` apart."""
        return self.body, self.pairs_per_segment

    @property
    def label(self) -> str:
        """The body's name, with the layout when it is not the default (for messages)."""
        if self.pairs_per_segment == segment_pairs(self.n_legs):
            return self.body
        p = self.pairs_per_segment
        return f"{self.body} ({self.n_segments} segments x {p} pair{'s' * (p > 1)})"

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
    """Variants of one leg count (body and segment layout) that run side by side.

    members: the variants, in the order a trial's body index refers to. One compiled MJX
    program holds only members of one layout, i.e. one kinematic tree (:meth:`one_layout`);
    the C engine runs any mix (:func:`mjx_legs.core.cengine.run_trials`).
    """

    members: tuple[Robot, ...]

    def __post_init__(self):
        if not self.members or len({r.n_legs for r in self.members}) != 1:
            raise ValueError("a RobotSet needs one or more robots of one leg count")
        if len({r.variant for r in self.members}) != len(self.members):
            raise ValueError(f"variants named twice in {[r.label for r in self.members]}")

    @property
    def variants(self) -> tuple[tuple[str, int], ...]:
        return tuple(r.variant for r in self.members)

    def layouts(self) -> dict[int, tuple[int, ...]]:
        """{pairs per segment: indices of the members with that layout}, in member order."""
        out: dict[int, list[int]] = {}
        for i, r in enumerate(self.members):
            out.setdefault(r.pairs_per_segment, []).append(i)
        return {p: tuple(ix) for p, ix in out.items()}

    def one_layout(self, what: str = "one compiled program") -> None:
        """Raise ``ValueError`` naming the members unless they all share one segment layout
        (one kinematic tree), as ``what`` needs."""
        if len(self.layouts()) > 1:
            raise ValueError(
                f"{what} holds robots of one segment layout only; the {self.n_legs}-legged "
                f"variants {', '.join(r.label for r in self.members)} differ in theirs: run "
                'them in separate studies, or on the C engine (engine = "c")'
            )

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


# --- Loading ----------------------------------------------------------------------------------


def model_path(
    n_legs: int, body: str = DEFAULT_BODY, pairs_per_segment: int | None = None
) -> pathlib.Path:
    """The model file of an ``n_legs`` robot with body variant ``body`` and ``pairs_per_segment``
    (None: the default layout): ``legs<n>.xml``, or ``legs<n>-pairs<p>.xml`` for another layout,
    in ``models/`` for the default body and ``models/<body>/`` for the others. Committed for
    STUDY_ROBOTS x COMMITTED_BODIES and COMMITTED_LAYOUTS."""
    sub = MODELS_DIR if body == DEFAULT_BODY else MODELS_DIR / body
    pairs = segment_pairs(n_legs, pairs_per_segment)
    if pairs == segment_pairs(n_legs):
        return sub / f"legs{n_legs}.xml"
    return sub / f"legs{n_legs}-pairs{pairs}.xml"


def load_robot(
    n_legs: int, body: str = DEFAULT_BODY, pairs_per_segment: int | None = None
) -> Robot:
    """The committed model of an ``n_legs`` robot with body variant ``body`` and
    ``pairs_per_segment`` pairs of legs per segment (None: the default layout), generated on
    the fly for other leg counts, variants and layouts.

    Raises ``ValueError`` naming the value for a leg count that is odd or < 4, an unknown
    body variant, or a layout that does not divide the leg pairs.
    """
    validate_leg_count(n_legs)
    spec = models.spec(body)
    path = model_path(n_legs, body, pairs_per_segment)
    if path.exists():
        xml = path.read_text()
    else:
        # mjcf builds its models with this module's names and Robot: imported when needed.
        from mjx_legs.core import mjcf

        xml = mjcf.generate_mjcf(n_legs, body, pairs_per_segment)
    return Robot(n_legs=n_legs, xml=xml, body=body, spec=spec)


def load_set(n_legs: int, variants) -> RobotSet:
    """The variants ``variants`` (in that order) of the ``n_legs`` robot as one set: each a body
    name (the default layout) or a (body, pairs_per_segment) pair."""
    items = [(v, None) if isinstance(v, str) else tuple(v) for v in variants]
    return RobotSet(tuple(load_robot(n_legs, b, p) for b, p in items))


if __name__ == "__main__":
    from mjx_legs.core import mjcf

    for path in mjcf.write_models():
        print("wrote", path)
