"""The fidelity ablation's cells and studies: which modelling ingredient makes or breaks gaits.

From "as_written" (the model as first implemented) one lab ingredient is added at a time;
from "lab" (lab-faithful in every ingredient, the default model) one is left out at a time.
Ingredients are the sensing map and the body ingredients of :mod:`mjx_legs.core.bodies`
(legs, servo, contact, body_joint). Every cell is an intact, adaptive trial group at the
study's learner rates, and every cell runs the default physics (servo scheme and step: the
timestep is a discretization, judged by the convergence study of docs/model.md §4, not an
ingredient). The cells form one study: one compiled program per robot on MJX (the body
variants are stacked, sensing is traced), or the C engine.

This module defines the cells and their study; :mod:`mjx_legs.analysis.fidelity` turns the
results files into the ablation table, :mod:`mjx_legs.presentation.fidelity` into figures.
``sweeps/fidelity.py`` runs it.
"""

from __future__ import annotations

import dataclasses

from mjx_legs.core import models
from mjx_legs.study.schema import StudyError
from mjx_legs.study.spec import Group, Study
from mjx_legs.study.validation import validate

INGREDIENTS = models.INGREDIENTS


@dataclasses.dataclass(frozen=True)
class Cell:
    """One cell of the ablation: a group name and the model it runs."""

    name: str
    model: str


def cells() -> tuple[Cell, ...]:
    """The ablation's cells in table order: as_written, +each ingredient, lab (the default
    model), -each ingredient."""
    out = [Cell("as_written", "as_written")]
    out += [Cell(f"add-{i}", f"as_written+{i}") for i in INGREDIENTS]
    out.append(Cell("lab", "lab"))
    out += [Cell(f"drop-{i}", f"lab-{i}") for i in INGREDIENTS]
    return tuple(out)


PRESETS = {
    # A smoke run: the 4-legged robot, 2 trials per cell, 8 s, on the C engine.
    "quick": dict(robots=(4,), trials=2, seconds=8.0, save_series=1, engine="c"),
    # The CPU ablation: 4 and 6 legs, 16 trials per cell, 30 s, on the C engine.
    "cpu": dict(robots=(4, 6), trials=16, seconds=30.0, save_series=2, engine="c"),
    # GPU: the four robots, 64 trials per cell, 30 s, on MJX.
    "paper": dict(robots=(4, 6, 8, 20), trials=64, seconds=30.0, save_series=2, engine="mjx"),
}


def studies(
    preset: str = "quick",
    *,
    robots: tuple[int, ...] | None = None,
    trials: int | None = None,
    seconds: float | None = None,
    seed: int = 0,
    engine: str | None = None,
) -> list[Study]:
    """The ablation's study (a list of one), validated; ``engine`` overrides the preset's."""
    if preset not in PRESETS:
        raise StudyError(f"fidelity preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    p = dict(PRESETS[preset])
    p["robots"] = robots or p["robots"]
    p["trials"] = trials or p["trials"]
    p["seconds"] = seconds or p["seconds"]
    groups = tuple(Group(name=c.name, trials=p["trials"], model=c.model) for c in cells())
    study = Study(
        name="fidelity",
        kind="fidelity",
        groups=groups,
        robots=tuple(p["robots"]),
        seed=seed,
        seconds=p["seconds"],
        save_series=p["save_series"],
        engine=engine or p["engine"],
    )
    return [validate(study, "fidelity")]
