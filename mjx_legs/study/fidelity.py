"""The fidelity ablation's cells and studies: which modelling ingredient makes or breaks gaits.

From "as_written" (the model as first implemented) one lab ingredient is added at a time;
from "lab" (lab-faithful in every ingredient) one is left out at a time. Ingredients are the
sensing map, the body ingredients of :mod:`mjx_legs.core.robots` (legs, servo, contact,
body_joint) and the physics timestep; a last cell is the default model. Every cell is an
intact, adaptive trial group at the study's learner rates. Cells of one timestep form one
study (one compiled program per robot: the body variants are stacked, sensing is traced), so
the ablation compiles two programs per robot.

This module defines the cells and their studies; :mod:`mjx_legs.analysis.fidelity` turns the
results files into the ablation table, :mod:`mjx_legs.presentation.fidelity` into figures.
``sweeps/fidelity.py`` runs it.
"""

from __future__ import annotations

import dataclasses

from mjx_legs.core import rollout as ro
from mjx_legs.study.spec import Group, Study, StudyError, validate

# Substeps per 1/27 s tick: as first written and the default (4.63 ms), and the nearest to the
# lab's 0.01 s (9.26 ms).
AS_WRITTEN_SUBSTEPS = 8
LAB_SUBSTEPS = 4
INGREDIENTS = (*ro.MODEL_INGREDIENTS, "timestep")


@dataclasses.dataclass(frozen=True)
class Cell:
    """One cell of the ablation: a group name, the model it runs and its substeps."""

    name: str
    model: str
    substeps: int


def cells() -> tuple[Cell, ...]:
    """The ablation's cells in table order: as_written, +each ingredient, lab, -each, and
    the default (the lab's model with the study's body joints at the default timestep)."""
    out = [Cell("as_written", "as_written", AS_WRITTEN_SUBSTEPS)]
    for i in INGREDIENTS:
        if i == "timestep":
            out.append(Cell("add-timestep", "as_written", LAB_SUBSTEPS))
        else:
            out.append(Cell(f"add-{i}", f"as_written+{i}", AS_WRITTEN_SUBSTEPS))
    out.append(Cell("lab", "lab", LAB_SUBSTEPS))
    for i in INGREDIENTS:
        if i == "timestep":
            out.append(Cell("drop-timestep", "lab", AS_WRITTEN_SUBSTEPS))
        else:
            out.append(Cell(f"drop-{i}", f"lab-{i}", LAB_SUBSTEPS))
    out.append(Cell("default", ro.DEFAULT_MODEL, ro.Settings.substeps))
    return tuple(out)


PRESETS = {
    # CPU: the 4-legged robot, 2 trials per cell, 8 s (two programs).
    "quick": dict(robots=(4,), trials=2, seconds=8.0, save_series=1),
    # GPU: the four robots, 64 trials per cell, 30 s.
    "paper": dict(robots=(4, 6, 8, 20), trials=64, seconds=30.0, save_series=2),
}


def studies(
    preset: str = "quick",
    *,
    robots: tuple[int, ...] | None = None,
    trials: int | None = None,
    seconds: float | None = None,
    seed: int = 0,
) -> list[Study]:
    """The ablation's studies (one per substeps value), validated."""
    if preset not in PRESETS:
        raise StudyError(f"fidelity preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    p = dict(PRESETS[preset])
    p["robots"] = robots or p["robots"]
    p["trials"] = trials or p["trials"]
    p["seconds"] = seconds or p["seconds"]
    out = []
    for substeps in (AS_WRITTEN_SUBSTEPS, LAB_SUBSTEPS):
        groups = tuple(
            Group(name=c.name, trials=p["trials"], model=c.model)
            for c in cells()
            if c.substeps == substeps
        )
        study = Study(
            name=f"fidelity-substeps{substeps}",
            kind="fidelity",
            groups=groups,
            robots=tuple(p["robots"]),
            seed=seed,
            seconds=p["seconds"],
            substeps=substeps,
            save_series=p["save_series"],
        )
        out.append(validate(study, "fidelity"))
    return out
