"""The turning ablation's cells and studies: which ingredient of a trial makes the robots turn.

Every cell is the intact adaptive study of the default model with one source of left-right
asymmetry taken away (or, for ``fixed_alpha``, the learner's transient): the initial pose and
heading jitter, the sensor noise, the per-trial friction, the body joints' yaw freedom; and
``symmetric``, a start with none of the random ingredients, whose trials are all the same
mirror-symmetric trial. Every cell has the same seed, so trial i of each cell has the same JAX
key: cells differ only in what they take away. All legs already start from one CPG state
(docs/model.md §1), so the CPGs' initial state needs no cell of its own. One study per cell
(the randomization is a study-level setting); ``sweeps/turning.py`` runs them on the C engine
and :mod:`mjx_legs.analysis.fidelity` tabulates them (one group per cell).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from mjx_legs.study.schema import StudyError
from mjx_legs.study.spec import Group, Study, override
from mjx_legs.study.validation import validate

# [1] the fixed baseline's alpha per robot: the mean converged alpha of the intact paper-scale
# runs on the C engine (docs/report/paper/baselines-trials.csv, column alpha_fixed).
FIXED_ALPHA = {4: 0.0258435, 6: 0.0303752, 8: 0.0307214, 20: 0.0328282}


@dataclasses.dataclass(frozen=True)
class Cell:
    """One cell: its name, what it is, and the Study and Group fields it sets."""

    name: str
    doc: str
    study: Mapping[str, object] = dataclasses.field(default_factory=dict)
    group: Mapping[str, object] = dataclasses.field(default_factory=dict)
    deterministic: bool = False  # every trial the same: run DETERMINISTIC_TRIALS of them


NO_POSE = {"joint_jitter": 0.0, "yaw_jitter": 0.0}
NO_FRICTION = {"friction": (1.0, 1.0)}
CELLS = (
    Cell("default", "the intact study as it is"),
    Cell("no_pose_jitter", "no initial joint or heading jitter", study=NO_POSE),
    Cell("no_noise", "no sensor noise", group={"noise_std": 0.0}),
    Cell("fixed_friction", "the same ground friction in every trial", study=NO_FRICTION),
    Cell("yaw_locked", "the inter-segment joints' yaw locked", group={"model": "lab_yawlock"}),
    Cell("noise_only", "sensor noise the only random ingredient", study=NO_POSE | NO_FRICTION),
    Cell(
        "symmetric",
        "no random ingredient: a mirror-symmetric start and loop",
        study=NO_POSE | NO_FRICTION,
        group={"noise_std": 0.0},
        deterministic=True,
    ),  # fmt: skip
    Cell(
        "fixed_alpha", "alpha fixed at its converged value from the start", group={"mode": "fixed"}
    ),
)
DETERMINISTIC_TRIALS = 4  # the same trial repeated: shows it is one trial, at little cost


def studies(
    robots: tuple[int, ...] = (4, 6), trials: int = 32, seconds: float = 30.0, seed: int = 0
) -> list[Study]:
    """The ablation's studies, one per cell (named ``turning-<cell>``, one group named after
    the cell), validated, on the C engine, every trial's series saved."""
    if missing := [n for n in robots if n not in FIXED_ALPHA]:
        raise StudyError(
            f"turning ablation: robots = {missing}: the fixed_alpha cell has a value for "
            f"{', '.join(map(str, FIXED_ALPHA))} legs only"
        )
    out = []
    for c in CELLS:
        group = dict(c.group)
        if group.get("mode") == "fixed":
            group["alpha_fixed"] = {n: FIXED_ALPHA[n] for n in robots}
        n = DETERMINISTIC_TRIALS if c.deterministic else trials
        base = Study(
            name=f"turning-{c.name}",
            kind="intact",
            groups=(Group(name=c.name, trials=n),),
            robots=tuple(robots),
            seed=seed,
            seconds=seconds,
            engine="c",
            save_series=-1,
        )
        out.append(validate(override(base, dict(c.study), group), f"turning cell {c.name}"))
    return out
