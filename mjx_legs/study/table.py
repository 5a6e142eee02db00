"""A study expanded to trials: one :class:`TrialTable` per robot, host-side numpy only.

:func:`expand` turns a study into a flat table for one robot: one row per trial, groups one
after the other. Host-side random draws (amputation patterns, friction) come from a numpy
Generator seeded by ``(study seed, leg count, group index)`` (:func:`group_rng`), so a group's
draws never depend on the size of the other groups. Each row keeps its study seed and its
global trial index, from which its JAX key is derived
(:func:`mjx_legs.study.provenance.trial_key`), never from a chunk index.

The columns are derived from the schema (:data:`COLUMNS`): ``trial``, then every column that a
parameter of :class:`mjx_legs.study.spec.Study` or :class:`mjx_legs.study.spec.Group` declares
(``columns`` of :func:`mjx_legs.study.schema.param`). A field's first column holds its value,
broadcast to its trials, unless the expansion derives it (:func:`_derived`: rates after the
learner mode, the friction draw, the amputation's ``disabled``/``pattern``/``n_amputated``, the
model's ``body``/``sensing``/``pairs_per_segment``). The program's inputs
(:meth:`TrialTable.params`) are the columns named after fields of
:class:`mjx_legs.core.loop.TrialParams` and :class:`mjx_legs.core.controller.ControllerParams`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import numpy as np

from mjx_legs.core import controller as ctl
from mjx_legs.core import loop as lp
from mjx_legs.core import models, robots
from mjx_legs.study import patterns, schema
from mjx_legs.study.spec import (
    AMPUTATION_MODES,
    RATE_FIELDS,
    Group,
    Study,
    alpha_for,
    check_resolved,
)
from mjx_legs.study.validation import fail

# Every per-trial column, in order: the trial index, then the columns the schema declares.
COLUMNS = ("trial",) + tuple(
    c for cls in (Study, Group) for _, m in schema.fields(cls) for c in m.columns
)
# The field (cls, name) that declares each column (trial: none).
COLUMN_FIELDS = {
    c: (cls, name) for cls in (Study, Group) for name, m in schema.fields(cls) for c in m.columns
}
_DTYPES = {float: np.float32, int: np.int64}  # a field's type -> its column's (others: str)
# Controller fields a study does not vary (no column): the study's values of ControllerParams.
_CONSTANT_CONTROLLER_FIELDS = tuple(
    f.name for f in dataclasses.fields(ctl.ControllerParams) if f.name not in COLUMNS
)


class _Rows:
    """The methods of :class:`TrialTable` (its fields are generated from :data:`COLUMNS`)."""

    def __len__(self) -> int:
        return len(self.trial)

    def columns(self) -> dict[str, np.ndarray]:
        """Every per-trial array by name (not n_legs), in COLUMNS order."""
        return {c: getattr(self, c) for c in COLUMNS}

    def units(self) -> dict[str, str]:
        """{column: unit} of the columns whose declaring field has a unit (its first column)."""
        out = {}
        for c, (cls, name) in COLUMN_FIELDS.items():
            m = schema.meta(cls, name)
            if m.columns[0] == c and m.unit != schema.NO_UNIT:
                out[c] = m.unit
        return out

    def take(self, index: np.ndarray) -> TrialTable:
        """The rows ``index`` (1-D int array)."""
        return dataclasses.replace(self, **{k: v[index] for k, v in self.columns().items()})

    def replace(self, **columns) -> TrialTable:
        return dataclasses.replace(self, **columns)

    @property
    def variants(self) -> tuple[tuple[str, int], ...]:
        """The (body, pairs_per_segment) variants of the table, in order of first appearance:
        the program's RobotSet (:func:`mjx_legs.core.robots.load_set`), indexed by each row's
        body index (:meth:`params`)."""
        return tuple(dict.fromkeys(self._row_variants()))

    @property
    def bodies(self) -> tuple[str, ...]:
        """The body of each of :attr:`variants`."""
        return tuple(b for b, _ in self.variants)

    def _row_variants(self) -> list[tuple[str, int]]:
        return [(str(b), int(p)) for b, p in zip(self.body, self.pairs_per_segment, strict=True)]

    def params(self, index: np.ndarray | None = None) -> lp.TrialParams:
        """Traced parameters of the rows ``index`` (all rows if None): float32 leaves (n,).

        Each TrialParams and ControllerParams field is the column of its name, except those
        derived here: the body index, the sensing map, and the amputation's time and mode,
        which rows without a disabled leg get as +inf and 0 (lift), as the program always had
        them (its metrics read "no disabled leg" as no amputation either way).
        """
        body_index = np.array([self.variants.index(v) for v in self._row_variants()])
        if index is not None:
            body_index = body_index[index]
        t = self if index is None else self.take(index)
        n = len(t)
        f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
        cols = t.columns()
        base = ctl.ControllerParams()
        controller = ctl.ControllerParams(
            **{k: f32(cols[k]) for k in (*RATE_FIELDS, "learn", "alpha_fixed")},
            **{k: f32(np.full(n, getattr(base, k))) for k in _CONSTANT_CONTROLLER_FIELDS},
        )
        amputated = t.n_amputated > 0
        mode = [AMPUTATION_MODES.index(str(m)) for m in t.amputation_mode]
        derived = {
            "controller": controller,
            "body": f32(body_index),
            "sensing": jax.tree.map(
                lambda *xs: f32(xs), *[models.sensing_params(str(name)) for name in t.sensing]
            ),
            # the group's setting also where no leg is disabled (an intact trial's alpha_cut
            # window); without a disabled leg it changes nothing else
            "amputation_time": f32(t.amputation_time),
            "amputation_mode": f32(np.where(amputated, mode, 0)),
        }
        return lp.TrialParams(
            **{
                f.name: derived[f.name] if f.name in derived else f32(cols[f.name])
                for f in dataclasses.fields(lp.TrialParams)
            }
        )


TrialTable = dataclasses.make_dataclass(
    "TrialTable",
    [("n_legs", int)] + [(c, np.ndarray) for c in COLUMNS],
    bases=(_Rows,),
    frozen=True,
    module=__name__,
)
TrialTable.__doc__ = """Every trial of a study on one robot: arrays with a leading trial axis (N,).

Fields: ``n_legs`` and one array per name of :data:`COLUMNS`: ``trial`` (N,) int, the global
trial index; then each parameter's columns (mjx_legs/study/spec.py says what each field is):
seed (int); group, mode, amputation_mode, model (str); the effective controller values a_slow,
a_fast, b_slow, b_fast, alpha_fixed, learn after :func:`mjx_legs.core.controller.mode_params`,
noise_std, friction (the draw), joint_jitter [rad], yaw_jitter [rad], amputation_time [s]
(float32); ``disabled`` (N, L) bool, the one encoding of an amputation (no leg: none), with its
``pattern`` ("L1,R3", "" for none) and ``n_amputated`` (int); ``body`` and ``sensing`` (str), the
body variant and sensing map the model names (:func:`mjx_legs.core.models.resolve`), and
``pairs_per_segment`` (int), its segment layout on this robot
(:func:`mjx_legs.core.robots.segment_pairs`).
"""


def concat_tables(tables: Sequence[TrialTable]) -> TrialTable:
    """The rows of several studies' tables on one robot, one table after another.

    Each row keeps its own ``trial`` (index within its study) and ``seed``, so it gets the same
    JAX key and parameters as when its study runs alone (mjx_legs.study.run runs such a table as
    one batch of trials).
    """
    if len({t.n_legs for t in tables}) != 1:
        raise ValueError("tables of different robots cannot be joined")
    cols = {k: np.concatenate([t.columns()[k] for t in tables]) for k in COLUMNS}
    return TrialTable(n_legs=tables[0].n_legs, **cols)


def group_rng(seed: int, n_legs: int, group_index: int) -> np.random.Generator:
    """The host-side Generator of one group on one robot (patterns, friction)."""
    return np.random.default_rng([seed, n_legs, group_index])


def expand(study: Study, n_legs: int) -> TrialTable:
    """All trials of ``study`` on the ``n_legs`` robot, groups in order (host only, no JAX)."""
    if n_legs not in study.robots:
        fail("<study>", "robots", n_legs, f"one of the study's robots {list(study.robots)}")
    check_resolved(study)
    parts = [_expand_group(study, g, gi, n_legs) for gi, g in enumerate(study.groups)]
    cols = {k: np.concatenate([p[k] for p in parts]) for k in COLUMNS[1:]}
    cols["trial"] = np.arange(len(cols["group"]))
    return TrialTable(n_legs=n_legs, **cols)


def _expand_group(study: Study, g: Group, gi: int, n_legs: int) -> dict[str, np.ndarray]:
    """The columns of one group's trials: derived (:func:`_derived`), else the field's value."""
    rng = group_rng(study.seed, n_legs, gi)
    pats = patterns.group_patterns(g, n_legs, rng)  # first draws: the patterns, then friction
    n = g.trials if pats is None else len(pats)
    cols = _derived(study, g, n_legs, n, pats, rng)
    for c in COLUMNS[1:]:
        if c not in cols:
            cls, name = COLUMN_FIELDS[c]
            value = getattr(study if cls is Study else g, name)
            m = schema.meta(cls, name)
            cols[c] = (
                np.full(n, value, _DTYPES[m.type]) if m.type in _DTYPES else np.array([value] * n)
            )
    return cols


def _derived(study, g: Group, n_legs: int, n: int, pats, rng) -> dict[str, np.ndarray]:
    """The columns the expansion computes: effective controller values (the learner mode),
    the friction draw, the amputation's disabled legs and what follows from them, and the
    model's body, sensing and segment layout on this robot."""
    rates = {k: getattr(g, k) for k in RATE_FIELDS}
    cp = ctl.mode_params(g.mode, alpha_for(g, n_legs) or 0.0, **rates)
    disabled = np.zeros((n, n_legs), bool)
    for i, p in enumerate(pats or ()):
        disabled[i, list(p)] = True
    lo, hi = study.friction
    model = models.resolve(g.model)
    full = lambda v, dtype=np.float32: np.full(n, v, dtype)  # noqa: E731
    return {
        **{k: full(getattr(cp, k)) for k in (*RATE_FIELDS, "alpha_fixed", "learn")},
        "friction": rng.uniform(lo, hi, n).astype(np.float32),
        "disabled": disabled,
        "pattern": np.array([patterns.pattern_name(np.flatnonzero(d), n_legs) for d in disabled]),
        "n_amputated": disabled.sum(axis=1).astype(np.int64),
        "body": np.array([model.body] * n),
        "sensing": np.array([model.sensing] * n),
        "pairs_per_segment": full(robots.segment_pairs(n_legs, model.pairs_per_segment), np.int64),
    }


def series_trials(study: Study, table: TrialTable) -> np.ndarray:
    """Global indices of the trials whose time series are saved: the first N of each group."""
    if study.save_series < 0:
        return table.trial.copy()
    keep = [table.trial[table.group == g.name][: study.save_series] for g in study.groups]
    return np.sort(np.concatenate(keep)).astype(np.int64)
