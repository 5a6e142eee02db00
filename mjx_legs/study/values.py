"""The study's own kinds of value: what each may be, and how each is read from text and data.

Most parameters are checked by their declaration alone (type, range, choices:
:func:`mjx_legs.study.schema.check`). The few whose values are structured (a name, the list of
robots, a friction range, alpha_fixed, an amputation rule, a model name) name one of the checks
here as their ``check``, and a reader of command-line text (``parse``) or of file data
(``load``) where the generic one would not do; the declarations in :mod:`mjx_legs.study.spec`
reference them. A check raises :class:`mjx_legs.study.schema.Invalid` (the value and what is
allowed), which validation turns into a StudyError naming the field; a text reader's Invalid
becomes an error of its option (:mod:`mjx_legs.study.options`), and the reader of a file's
alpha table raises the StudyError itself, naming the key. The texts of what is allowed and the
placeholder :data:`INTACT_ALPHA` are here with the checks that use them.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

from mjx_legs.core import models, robots
from mjx_legs.study import patterns, schema
from mjx_legs.study.schema import Invalid, StudyError, is_number

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")  # study and group names: file-name safe
INTACT_ALPHA = "intact"  # alpha_fixed placeholder: measured from intact runs before running
ROBOTS_ALLOWED = "even leg counts >= 4, e.g. 4,6,8,20"
NAME_ALLOWED = "letters, digits, '_', '.', '-' (a file-name part)"
AMPUTATION_ALLOWED = "none, random, all, or patterns 'L1,R3;L2' (a list in a study file)"


# --- Checks of one value (schema.check calls them after the type and range) ---------------------


def check_name(v) -> None:
    if not NAME_RE.match(v):
        raise Invalid(v, NAME_ALLOWED)


def check_robots(v) -> None:
    if not isinstance(v, tuple | list) or not v:
        raise Invalid(v, "a non-empty list of leg counts, e.g. [4, 6, 8, 20]")
    for n in v:
        try:
            robots.validate_leg_count(n)
        except ValueError:
            raise Invalid(n, "an even integer leg count >= 4 (the study: 4, 6, 8, 20)") from None
    if len(set(v)) != len(v):
        raise Invalid(list(v), "each leg count at most once")


def check_friction(v) -> None:
    if not (isinstance(v, tuple | list) and len(v) == 2 and all(is_number(x) for x in v)):
        raise Invalid(v, "a range [lo, hi] of friction factors, numbers 0 < lo <= hi")
    lo, hi = v
    if not 0 < lo <= hi < float("inf"):
        raise Invalid(list(v), "a range [lo, hi] with 0 < lo <= hi (finite)")


def check_alpha(v) -> None:
    allowed = f'a number >= 0, a table per robot {{"6" = 0.05, ...}}, or {INTACT_ALPHA!r}'
    if v == INTACT_ALPHA:
        return
    for x in v.values() if isinstance(v, Mapping) else [v]:
        if not (is_number(x) and 0 <= x < float("inf")):
            raise Invalid(x, allowed)


def check_amputation(v) -> None:
    rule = patterns.parse(v) if isinstance(v, str | tuple | list) else v
    if isinstance(rule, str):
        return
    if not isinstance(rule, tuple) or not rule:
        raise Invalid(v, AMPUTATION_ALLOWED)
    for p in rule:
        if not isinstance(p, str) or not p.replace(",", "").strip():
            raise Invalid(p, "a pattern naming at least one leg, like 'L1,R3'")


def check_model(v) -> None:
    try:
        models.resolve(v)
    except ValueError as e:
        raise Invalid(v, str(e)) from None


# --- Reading values from text (command line) and data (files) ---------------------------------


def parse_robots(text: str) -> tuple[int, ...]:
    try:
        return schema.split_numbers(text, int)
    except Invalid:
        raise Invalid(text, ROBOTS_ALLOWED) from None


def parse_pair(text: str) -> tuple[float, ...]:
    return schema.split_numbers(text, float)


def parse_alpha(text: str):
    """``0.05``, ``intact`` or a table per robot ``4=0.05,6=0.04``."""
    if text == INTACT_ALPHA:
        return text
    try:
        if "=" in text:
            return {int(k): float(v) for k, v in (x.split("=") for x in text.split(","))}
        return float(text)
    except ValueError:
        raise Invalid(
            text, f"a number, {INTACT_ALPHA!r}, or a table per robot 4=0.05,6=0.04"
        ) from None


def load_alpha(data, where: str):
    if not isinstance(data, Mapping):
        return data
    out = {}
    for k, v in data.items():
        try:
            out[int(k)] = v
        except (TypeError, ValueError):
            raise StudyError(
                f'{where}.alpha_fixed: key {k!r} is not a leg count (e.g. "6")'
            ) from None
    return out
