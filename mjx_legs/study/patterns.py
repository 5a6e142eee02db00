"""Amputation patterns: the one parser of amputation rules, and the patterns of a group.

A group's ``amputation`` is a rule: one of :data:`KINDS` ("none", "random", "all") or explicit
patterns, each a list of leg names ("L1,R3"). Explicit patterns are written as a list
(``["L1,R3", "L2"]`` in a study file) or as one string with ``;`` between patterns (``"L1,R3;L2"``,
in a study file or after ``--amputation``); :func:`parse` is the one place that reads that
string, for the study files, their validation and the command line alike. The legs of one
pattern are read by :func:`mjx_legs.core.robots.parse_legs`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from mjx_legs.core import robots

if TYPE_CHECKING:
    from mjx_legs.study.spec import Group

KINDS = ("none", "random", "all")  # amputation rules that are not explicit patterns
SEPARATOR = ";"  # between the patterns of one string: "L1,R3;L2"


def parse(amputation: str | Sequence[str]) -> str | tuple[str, ...]:
    """An amputation rule: a kind of KINDS as it is, else the explicit patterns as a tuple.

    ``"random"`` -> ``"random"``; ``"L1,R3;L2"`` -> ``("L1,R3", "L2")`` (empty patterns between
    separators are dropped); a list or tuple of patterns -> the same patterns as a tuple.
    Legs are not checked here (see :func:`legs`).
    """
    if isinstance(amputation, str):
        if amputation in KINDS:
            return amputation
        return tuple(p for p in amputation.split(SEPARATOR) if p.strip())
    return tuple(amputation)


def amputates(amputation: str | Sequence[str]) -> bool:
    """Whether a group with this rule loses legs: every rule but "none" (each of its trials then
    has at least one disabled leg, the one per-trial encoding of an amputation)."""
    return parse(amputation) != "none"


def legs(amputation: str | Sequence[str], n_legs: int) -> list[tuple[int, ...]]:
    """Leg indices of each explicit pattern of ``amputation`` on ``n_legs`` legs, validated
    (``ValueError`` naming the leg, from :func:`mjx_legs.core.robots.parse_legs`)."""
    rule = parse(amputation)
    if isinstance(rule, str):
        raise ValueError(f"amputation {rule!r} is a rule, not a list of patterns")
    return [robots.parse_legs(p, n_legs) for p in rule]


def pattern_name(legs: Sequence[int], n_legs: int) -> str:
    """Leg indices -> ``"L1,R3"`` (empty string for no leg)."""
    names = robots.leg_names(n_legs)
    return ",".join(names[i] for i in sorted(legs))


def all_patterns(n_legs: int, max_legs: int) -> list[tuple[int, ...]]:
    """Every pattern of 1..max_legs legs, by size then lexicographically.

    4 legs, k = 2: 10 patterns; 6 legs, k = 2: 21; 6 legs, k = 3: 41.
    """
    return [c for k in range(1, max_legs + 1) for c in itertools.combinations(range(n_legs), k)]


def random_patterns(
    rng: np.random.Generator, n_legs: int, n: int, max_legs: int
) -> list[tuple[int, ...]]:
    """``n`` patterns as in the study: count uniform in 1..max_legs, then that many legs."""
    out = []
    for _ in range(n):
        k = int(rng.integers(1, max_legs + 1))
        out.append(tuple(sorted(int(i) for i in rng.choice(n_legs, size=k, replace=False))))
    return out


def group_patterns(g: Group, n_legs: int, rng: np.random.Generator) -> list[tuple[int, ...]] | None:
    """The patterns of a group on ``n_legs`` legs, one per trial (None: no amputation)."""
    k = g.max_amputated or n_legs // 2
    rule = parse(g.amputation)
    if not amputates(rule):
        return None
    if rule == "random":
        return random_patterns(rng, n_legs, g.trials, k)
    if rule == "all":
        base = all_patterns(n_legs, k)
    else:
        base = legs(rule, n_legs)
    n = g.trials or len(base)
    return [base[i % len(base)] for i in range(n)]
