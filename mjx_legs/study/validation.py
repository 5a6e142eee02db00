"""Validation of a study: every value by its declaration, then the rules that relate fields.

:func:`validate` checks a :class:`mjx_legs.study.spec.Study` on the host, before anything is
traced or compiled: each field of the study and of every group by the one generic checker of
its declaration (:func:`check_value`, :func:`mjx_legs.study.schema.check`), then each rule of
:data:`RULES` (named after what it asks for) on every group and robot. Every error is a
:class:`mjx_legs.study.schema.StudyError` naming the field, the value and what is allowed
(:func:`fail`). Study files are validated as they are read (:mod:`mjx_legs.study.studyfile`).
"""

from __future__ import annotations

from collections.abc import Mapping

from mjx_legs.core import engines, models, robots
from mjx_legs.study import patterns, schema
from mjx_legs.study.schema import Invalid, StudyError
from mjx_legs.study.spec import Group, Study
from mjx_legs.study.values import INTACT_ALPHA


def fail(where: str, field: str, value, allowed: str):
    raise StudyError(f"{where}.{field} = {value!r}: {allowed}")


def check_value(where: str, cls, name: str, value) -> None:
    """The generic check of one field's value (its declaration); StudyError naming it."""
    try:
        schema.check(schema.meta(cls, name), value)
    except Invalid as e:
        fail(where, name, e.value, e.allowed)


def validate(study: Study, source: str = "<study>") -> Study:
    """Check every field of ``study`` and every rule (:data:`RULES`) on every robot; returns it
    unchanged.

    Raises :class:`StudyError` naming the field, the value and what is allowed. Host-only: no
    JAX tracing or compilation happens here.
    """
    where = f"{source}: study"
    for name, _ in schema.fields(Study):
        check_value(where, Study, name, getattr(study, name))
    physics = engines.get(study.engine).physics  # the C engine steps its own physics
    if study.physics not in physics:
        allowed = " or ".join(repr(p) for p in physics)
        fail(where, "physics", study.physics, f"{allowed} with engine {study.engine!r}")
    if not isinstance(study.groups, tuple | list) or not study.groups:
        fail(where, "groups", study.groups, "a non-empty tuple of Group")
    for i, g in enumerate(study.groups):
        gw = f"{source}: group[{i}]"
        if not isinstance(g, Group):
            raise StudyError(f"{gw}: must be a Group, got {g!r}")
        for name, _ in schema.fields(Group):
            check_value(gw, Group, name, getattr(g, name))
    for i, g in enumerate(study.groups):
        for rule in RULES:
            rule(g, study, f"{source}: group[{i}]")
    return study


# The rules that relate several fields, each named after what it asks for.


def unique_group_names(g: Group, study: Study, where: str) -> None:
    if [h.name for h in study.groups].count(g.name) > 1:
        fail(where, "name", g.name, "unique among the groups of a study")


def trials_given(g: Group, study: Study, where: str) -> None:
    if g.trials is None and patterns.parse(g.amputation) in ("none", "random"):
        fail(where, "trials", None, "required (an integer >= 1) for amputation 'none' or 'random'")


def fixed_needs_alpha(g: Group, study: Study, where: str) -> None:
    if g.mode == "fixed" and g.alpha_fixed is None:
        fail(
            where, "alpha_fixed", None,
            f"required for mode 'fixed': a number >= 0, a table, or {INTACT_ALPHA!r}",
        )  # fmt: skip


def alpha_for_every_robot(g: Group, study: Study, where: str) -> None:
    if isinstance(g.alpha_fixed, Mapping):
        for n in study.robots:
            if n not in g.alpha_fixed:
                fail(
                    where,
                    "alpha_fixed",
                    dict(g.alpha_fixed),
                    f"a value for every robot (missing {n})",
                )


def amputation_before_end(g: Group, study: Study, where: str) -> None:
    if g.amputates and g.amputation_time >= study.seconds:
        fail(
            where, "amputation_time", g.amputation_time,
            f"before the end of the trial (seconds = {study.seconds})",
        )  # fmt: skip


def max_amputated_half(g: Group, study: Study, where: str) -> None:
    for n in study.robots:
        if g.max_amputated is not None and g.max_amputated > n // 2:
            fail(
                where, "max_amputated", g.max_amputated,
                f"at most half the legs ({n // 2}) of the {n}-legged robot",
            )  # fmt: skip


def patterns_fit_robots(g: Group, study: Study, where: str) -> None:
    rule = patterns.parse(g.amputation)
    if isinstance(rule, tuple):
        for n in study.robots:
            for p in rule:
                try:
                    robots.parse_legs(p, n)
                except ValueError as e:
                    raise StudyError(f"{where}.amputation = {p!r} on {n} legs: {e}") from None


def layout_fits_robots(g: Group, study: Study, where: str) -> None:
    layout = models.resolve(g.model).pairs_per_segment
    for n in study.robots:
        try:
            robots.segment_pairs(n, layout)
        except ValueError as e:
            raise StudyError(f"{where}.model = {g.model!r} on {n} legs: {e}") from None


def one_layout_per_program(g: Group, study: Study, where: str) -> None:
    # Every group of a robot runs in one compiled MJX program, which holds one kinematic tree.
    if engines.get(study.engine).mixed_layouts:
        return
    first = study.groups[0].model
    for n in study.robots:
        mine, theirs = (
            robots.segment_pairs(n, models.resolve(m).pairs_per_segment) for m in (g.model, first)
        )
        if mine != theirs:
            fail(
                where, "model", g.model,
                f"the segment layout of group[0]'s model {first!r} on {n} legs ({theirs} pair(s) "
                f"per segment, not {mine}): one MJX program holds one layout; run the models in "
                'separate studies, or on the C engine (engine = "c")',
            )  # fmt: skip


RULES = (
    unique_group_names,
    trials_given,
    fixed_needs_alpha,
    alpha_for_every_robot,
    amputation_before_end,
    max_amputated_half,
    patterns_fit_robots,
    layout_fits_robots,
    one_layout_per_program,
)
