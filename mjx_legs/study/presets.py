"""Ready studies: the quick and paper presets of the intact, amputation and baselines studies.

:func:`preset` builds one (docs/model.md §5 sizes for "paper", CPU-sized for "quick");
:func:`with_fixed_alpha` fills the baselines' "intact" alpha placeholder once it is measured
(:func:`mjx_legs.study.run.fixed_alpha_reference`); :func:`trial_study_base` is the one-group
study of ``mjx-legs walk`` and ``video``. The fidelity ablation's studies are in
:mod:`mjx_legs.study.fidelity`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from mjx_legs.core import robots
from mjx_legs.study.spec import Group, Study, override
from mjx_legs.study.validation import fail
from mjx_legs.study.values import INTACT_ALPHA

KINDS = ("intact", "amputation", "baselines")
PRESETS = ("quick", "paper")
# quick: the 6-legged robot, 30 s trials, sized for a laptop CPU (minutes per sweep, compile
# included; BENCHMARKS.md).
QUICK_ROBOTS = (6,)
QUICK_TRIALS = {"intact": 32, "amputation": 32, "baselines": 8}
# paper: docs/model.md §5 sizes (baselines: 200 trials per mode, like the intact study).
PAPER_TRIALS = {"intact": 200, "amputation": 500, "baselines": 200}
BASELINE_MODES = ("adaptive", "fixed", "slow_only", "fast_only", "none")
# Trials of the intact run that sets the baselines' fixed alpha when no intact results are
# given (quick: enough for a mean over 16 x 6 legs; paper: the intact study's size).
REFERENCE_TRIALS = {"quick": 16, "paper": 200}


def preset(name: str, kind: str, **overrides) -> Study:
    """A ready study: ``name`` in PRESETS, ``kind`` in KINDS; ``overrides`` replace Study fields.

    Baselines' "fixed" group gets ``alpha_fixed = "intact"``: fill it with
    :func:`with_fixed_alpha` (the baselines sweep measures it from intact results).
    """
    if name not in PRESETS:
        fail("preset", "name", name, f"one of {', '.join(PRESETS)}")
    if kind not in KINDS:
        fail("preset", "kind", kind, f"one of {', '.join(KINDS)}")
    quick = name == "quick"
    trials = (QUICK_TRIALS if quick else PAPER_TRIALS)[kind]
    if kind == "intact":
        groups = (Group(name="intact", trials=trials),)
    elif kind == "amputation":
        groups = (Group(name="random", trials=trials, amputation="random"),)
    else:
        groups = tuple(
            Group(name=m, mode=m, trials=trials, alpha_fixed=INTACT_ALPHA if m == "fixed" else None)
            for m in BASELINE_MODES
        )
    fields = dict(
        name=kind,
        kind=kind,
        groups=groups,
        robots=QUICK_ROBOTS if quick else robots.STUDY_ROBOTS,
        seconds=30.0,
    )
    fields.update(overrides)
    return Study(**fields)


def trial_study_base(
    name: str = "walk", top: Mapping | None = None, group: Mapping | None = None
) -> Study:
    """The study of ``mjx-legs walk`` and ``video`` before their options: one group ``name`` of
    one trial with the schema's defaults, ``top`` and ``group`` fields set (spec.override)."""
    return override(Study(name=name, groups=(Group(name=name, trials=1),)), top, group)


def mean_converged_alpha(ds) -> float:
    """The baselines' fixed alpha from intact results (an ``xarray.Dataset`` of
    :mod:`mjx_legs.study.store`): the mean alpha over legs and trials at the end (alpha_end) of
    the trials that did not fail (fell or diverged). Part of the baselines study's definition,
    hence here; the summary tables report the same statistic through this function."""
    ok = ~ds.fell & ~ds.diverged
    if not bool(ok.any()):
        raise ValueError(f"no trial of {ds.attrs.get('study_name')} ran without failing")
    return float(ds.alpha_end.where(ok).mean())


def with_fixed_alpha(study: Study, alpha: Mapping[int, float]) -> Study:
    """``study`` with every "intact" alpha_fixed placeholder set per robot from ``alpha``."""
    groups = tuple(
        dataclasses.replace(g, alpha_fixed=dict(alpha)) if g.alpha_fixed == INTACT_ALPHA else g
        for g in study.groups
    )
    return dataclasses.replace(study, groups=groups)


def with_trials(study: Study, trials: int) -> Study:
    """Every group with ``trials`` trials."""
    groups = tuple(dataclasses.replace(g, trials=trials) for g in study.groups)
    return dataclasses.replace(study, groups=groups)
