"""A study expanded to trials: one :class:`TrialTable` per robot, host-side numpy only.

:func:`expand` turns a study into a flat table for one robot: one row per trial, groups one
after the other. Host-side random draws (amputation patterns, friction) come from a numpy
Generator seeded by ``(study seed, leg count, group index)`` (:func:`group_rng`), so a group's
draws never depend on the size of the other groups. Each row keeps its study seed and its
global trial index, from which its JAX key is derived
(:func:`mjx_legs.study.provenance.trial_key`), never from a chunk index.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import numpy as np

from mjx_legs.core import controller as ctl
from mjx_legs.core import rollout as ro
from mjx_legs.core import sensing as sn
from mjx_legs.study import patterns
from mjx_legs.study.spec import (
    AMPUTATION_MODES,
    RATE_FIELDS,
    Group,
    Study,
    alpha_for,
    check_resolved,
    fail,
)


@dataclasses.dataclass(frozen=True)
class TrialTable:
    """Every trial of a study on one robot: numpy arrays with a leading trial axis (N,).

    trial: (N,) int global trial index; seed: (N,) int study seed; group, mode, pattern,
    amputation_mode: (N,) str (pattern "L1,R3" or "", amputation_mode "none" without one);
    a_slow, a_fast, b_slow, b_fast, alpha_fixed, learn: (N,) effective controller values after
    :func:`mjx_legs.core.controller.mode_params`; noise_std, friction, joint_jitter [rad],
    yaw_jitter [rad]: (N,); disabled: (N, L) bool; amputation_time: (N,) [s], +inf without
    an amputation; n_amputated: (N,) int; model, body, sensing: (N,) str, the group's model
    name and the body variant and sensing map it names (:func:`mjx_legs.core.rollout.parse_model`).
    """

    n_legs: int
    trial: np.ndarray
    seed: np.ndarray
    group: np.ndarray
    mode: np.ndarray
    a_slow: np.ndarray
    a_fast: np.ndarray
    b_slow: np.ndarray
    b_fast: np.ndarray
    alpha_fixed: np.ndarray
    learn: np.ndarray
    noise_std: np.ndarray
    friction: np.ndarray
    joint_jitter: np.ndarray
    yaw_jitter: np.ndarray
    disabled: np.ndarray
    amputation_time: np.ndarray
    amputation_mode: np.ndarray
    n_amputated: np.ndarray
    pattern: np.ndarray
    model: np.ndarray
    body: np.ndarray
    sensing: np.ndarray

    def __len__(self) -> int:
        return len(self.trial)

    def columns(self) -> dict[str, np.ndarray]:
        """Every per-trial array by name (not n_legs)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)[1:]}

    def take(self, index: np.ndarray) -> TrialTable:
        """The rows ``index`` (1-D int array)."""
        return dataclasses.replace(self, **{k: v[index] for k, v in self.columns().items()})

    def replace(self, **columns) -> TrialTable:
        return dataclasses.replace(self, **columns)

    @property
    def bodies(self) -> tuple[str, ...]:
        """The body variants of the table, in order of first appearance: the program's
        RobotSet (:func:`mjx_legs.core.robots.load_set`), indexed by each row's body."""
        return tuple(dict.fromkeys(str(b) for b in self.body))

    def params(self, index: np.ndarray | None = None) -> ro.TrialParams:
        """Traced parameters of the rows ``index`` (all rows if None): float32 leaves (n,)."""
        body_index = np.array([self.bodies.index(str(b)) for b in self.body])
        if index is not None:
            body_index = body_index[index]
        t = self if index is None else self.take(index)
        n = len(t)
        f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
        base = ctl.ControllerParams()
        controller = ctl.ControllerParams(
            a_slow=f32(t.a_slow),
            a_fast=f32(t.a_fast),
            b_slow=f32(t.b_slow),
            b_fast=f32(t.b_fast),
            learn=f32(t.learn),
            alpha_fixed=f32(t.alpha_fixed),
            **{k: f32(np.full(n, getattr(base, k))) for k in _CONSTANT_CONTROLLER_FIELDS},
        )
        mode = np.array(
            [AMPUTATION_MODES.index(m) if m != "none" else 0 for m in t.amputation_mode]
        )
        sensing = jax.tree.map(lambda *xs: f32(xs), *[sn.SENSING[str(name)] for name in t.sensing])
        return ro.TrialParams(
            controller=controller,
            sensing=sensing,
            body=f32(body_index),
            disabled=f32(t.disabled),
            noise_std=f32(t.noise_std),
            amputation_time=f32(t.amputation_time),
            amputation_mode=f32(mode),
            friction=f32(t.friction),
            joint_jitter=f32(t.joint_jitter),
            yaw_jitter=f32(t.yaw_jitter),
        )


def concat_tables(tables: Sequence[TrialTable]) -> TrialTable:
    """The rows of several studies' tables on one robot, one table after another.

    Each row keeps its own ``trial`` (index within its study) and ``seed``, so it gets the same
    JAX key and parameters as when its study runs alone (mjx_legs.study.run runs such a table as
    one batch of trials).
    """
    if len({t.n_legs for t in tables}) != 1:
        raise ValueError("tables of different robots cannot be joined")
    cols = {k: np.concatenate([t.columns()[k] for t in tables]) for k in tables[0].columns()}
    return TrialTable(n_legs=tables[0].n_legs, **cols)


# Controller fields a study does not vary: the study's values of ControllerParams.
_CONSTANT_CONTROLLER_FIELDS = ("gamma", "signed_error", "mi", "lift_sign")


def group_rng(seed: int, n_legs: int, group_index: int) -> np.random.Generator:
    """The host-side Generator of one group on one robot (patterns, friction)."""
    return np.random.default_rng([seed, n_legs, group_index])


def expand(study: Study, n_legs: int) -> TrialTable:
    """All trials of ``study`` on the ``n_legs`` robot, groups in order (host only, no JAX)."""
    if n_legs not in study.robots:
        fail("<study>", "robots", n_legs, f"one of the study's robots {list(study.robots)}")
    check_resolved(study)
    parts = [_expand_group(study, g, gi, n_legs) for gi, g in enumerate(study.groups)]
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    cols["trial"] = np.arange(len(cols["group"]))
    return TrialTable(n_legs=n_legs, **cols)


def _expand_group(study: Study, g: Group, gi: int, n_legs: int) -> dict[str, np.ndarray]:
    rng = group_rng(study.seed, n_legs, gi)
    pats = patterns.group_patterns(g, n_legs, rng)
    body, sensing = ro.parse_model(g.model)
    n = g.trials if pats is None else len(pats)
    rates = {k: getattr(g, k) for k in RATE_FIELDS}
    cp = ctl.mode_params(g.mode, alpha_for(g, n_legs) or 0.0, **rates)
    disabled = np.zeros((n, n_legs), bool)
    for i, p in enumerate(pats or ()):
        disabled[i, list(p)] = True
    lo, hi = study.friction
    full = lambda v, dtype=np.float32: np.full(n, v, dtype)  # noqa: E731
    return {
        "seed": full(study.seed, np.int64),
        "group": np.array([g.name] * n),
        "mode": np.array([g.mode] * n),
        **{k: full(getattr(cp, k)) for k in (*RATE_FIELDS, "alpha_fixed", "learn")},
        "noise_std": full(g.noise),
        "friction": rng.uniform(lo, hi, n).astype(np.float32),
        "joint_jitter": full(study.joint_jitter),
        "yaw_jitter": full(study.yaw_jitter),
        "disabled": disabled,
        "amputation_time": full(g.amputation_time if pats else np.inf),
        "amputation_mode": np.array([g.amputation_mode if pats else "none"] * n),
        "n_amputated": disabled.sum(axis=1).astype(np.int64),
        "pattern": np.array([patterns.pattern_name(p, n_legs) for p in pats] if pats else [""] * n),
        "model": np.array([g.model] * n),
        "body": np.array([body] * n),
        "sensing": np.array([sensing] * n),
    }


def series_trials(study: Study, table: TrialTable) -> np.ndarray:
    """Global indices of the trials whose time series are saved: the first N of each group."""
    if study.save_series < 0:
        return table.trial.copy()
    keep = [table.trial[table.group == g.name][: study.save_series] for g in study.groups]
    return np.sort(np.concatenate(keep)).astype(np.int64)
