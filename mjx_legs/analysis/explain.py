"""Why each verdict came out as it did: plain sentences for the report's "What the verdicts
rest on".

:func:`explain` builds them from the claims table (value, CI text, n, verdict of each part row,
:func:`mjx_legs.analysis.claims.evaluate`) and from counts in the results: which trials sit on
an edge of a rule (a re-adaptation time of 0 s, a gait formed at once, too few trials for the
interval). Nothing here states a result: every number and every edge-case sentence comes from
the data. ``mjx-legs report`` writes them into ``report.md`` and, per claim, into the
``explanation`` of the claim rows of ``claims.json``.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from mjx_legs.analysis import claims, measures
from mjx_legs.analysis.claims import Results
from mjx_legs.analysis.summary import horizon
from mjx_legs.core import gaits, metrics
from mjx_legs.study import store

CLAIM_TOPICS = {
    1: "Gait formation",
    2: "Animal gaits",
    3: "alpha converges per leg",
    4: "After an amputation",
    5: "Baselines",
    6: "No feedback keeps the legs in phase",
}


def _legs(n) -> str:
    return f"{n} legs"


def _and(items: list[str]) -> str:
    items = [i for i in items if i]
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _capital(text: str) -> str:
    return text[:1].upper() + text[1:]


def _part_rows(rows: list[dict], claim: int, letter: str) -> list[dict]:
    """The part rows of ``claim`` whose part is ``letter`` (exactly), in robot order."""
    return [r for r in rows if r["kind"] == "part" and r["claim"] == claim and r["part"] == letter]


def _measured(parts: list[dict]) -> list[dict]:
    return [p for p in parts if p["verdict"] != claims.NOT_MEASURED]


def _estimate(row: dict) -> str:
    """The row's estimate as the claims table prints it (without the CI)."""
    return str(row["text"]).split(" [")[0]


def _count(row: dict) -> str:
    """A fraction row as 'k/n'."""
    return f"{round(row['value'] * row['n'])}/{row['n']}"


def _by_verdict(parts: list[dict]) -> str:
    """'reproduced' if all robots agree, else 'reproduced on 4 legs, partly on 20 legs'."""
    groups: dict[str, list] = {}
    for p in parts:
        groups.setdefault(p["verdict"], []).append(p["robot"])
    if len(groups) == 1:
        return next(iter(groups))
    return "; ".join(f"{v} on {_and([str(n) for n in ns])} legs" for v, ns in groups.items())


def _unmeasured(parts: list[dict]) -> str:
    missing = [p for p in parts if p["verdict"] == claims.NOT_MEASURED]
    if not missing:
        return ""
    notes = sorted({p["note"] or "no data" for p in missing})
    robots = _and([str(p["robot"]) for p in missing])
    return f" Not measured on {robots} legs ({'; '.join(notes)})."


def _partly_reason(parts: list[dict]) -> str:
    """Why a part is only 'partly': its estimate passes, its 95 % CI does not."""
    partly = [p for p in parts if p["verdict"] == claims.PARTLY]
    if not partly:
        return ""
    items = [f"{_legs(p['robot'])}: {p['text']}, n = {p['n']}" for p in partly]
    return (
        f" Partly where the estimate passes but its 95 % interval reaches past the bar "
        f"({'; '.join(items)})."
    )


def _sentence(parts: list[dict], what: str, bar: str, show=None) -> str:
    """'<what>: <value> (4 legs), <value> (20 legs); <bar>: <verdicts>.' plus the partly and
    not-measured reasons; '' if the part has no rows."""
    if not parts:
        return ""
    got = _measured(parts)
    show = show or (lambda p: _estimate(p))
    if not got:
        notes = sorted({p["note"] or "no data" for p in parts})
        return f"{what}: not measured ({'; '.join(notes)})."
    values = _and([f"{show(p)} ({_legs(p['robot'])})" for p in got])
    text = f"{what}: {values}; {bar}: {_by_verdict(got)}."
    return text + _partly_reason(got) + _unmeasured(parts)


def _fraction_show(p: dict) -> str:
    return f"{_count(p)} = {_estimate(p)}"


def _median(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else math.nan


def _explain_claim1(rows, results) -> list[str]:
    a, b = _part_rows(rows, 1, "a"), _part_rows(rows, 1, "b")
    out = [
        _sentence(
            a,
            "Intact trials in which a gait formed (every pair of legs locked at index >= "
            f"{metrics.LOCK_THRESHOLD:g} over {metrics.LOCK_CYCLES:g} cycles, not all in phase, "
            f"held {metrics.HOLD_S:g} s)",
            f"the claim needs more than {claims.MAJORITY:.0%}",
            _fraction_show,
        ),
        _sentence(
            b,
            "Median gait-formed time",
            f"'a few walking steps' is read as <= {claims.FEW_STEPS_S:.2f} s "
            f"({claims.FEW_STEPS_CYCLES} cycles at {claims.CPG_HZ:g} Hz)",
            lambda p: (
                _estimate(p)
                + (
                    f", {p['value'] * claims.CPG_HZ:.0f} cycles"
                    if _estimate(p) not in ("never", "–")
                    else ", more than half formed none"
                )
            ),
        ),
    ]
    return out


def _explain_claim2(rows, results) -> list[str]:
    parts = _part_rows(rows, 2, "")

    def show(p):
        want = " or ".join(measures.expected_gaits(p["robot"]))
        return f"{_count(p)} in {want}, {p['note'].replace('classes: ', 'classes ')}"

    text = _sentence(
        parts,
        "Intact trials whose last 3 s match the robot's animal gait (nearest phase template, "
        f"'none' when no template scores above {gaits.MIN_GAIT_SCORE:g})",
        f"the claim needs more than {claims.EXPECTED_GAIT_FRACTION:.0%}",
        show,
    )
    return [text]


def _explain_claim3(rows, results) -> list[str]:
    a, b = _part_rows(rows, 3, "a"), _part_rows(rows, 3, "b")
    medians = []
    for p in _measured(a):
        ds, _ = measures.intact_trials(results.get(p["robot"], {}))
        if ds is not None:
            ok = ~(ds.fell.values | ds.diverged.values)
            medians.append(f"{_median(ds.alpha_end.values[ok]):.3f} ({_legs(p['robot'])})")
    out = [
        _sentence(
            a,
            "Largest per-leg coefficient of variation (std / mean) of converged alpha across "
            "intact trials",
            f"'narrow' is < {claims.ALPHA_CV_MAX:g}",
            lambda p: f"{_estimate(p)} over {p['n']} trials",
        ),
        _sentence(
            b,
            f"Median drift of alpha between the last two {measures.DRIFT_WINDOW_S:g} s windows "
            "(saved series)",
            f"'converges' is < {claims.ALPHA_DRIFT_MAX:.0%}",
            lambda p: f"{100 * p['value']:.1f} % of {p['n']} series",
        ),
    ]
    if medians:
        out.append(f"Converged alpha itself: median {_and(medians)}.")
    return out


def _remaining_pairs(ds: xr.Dataset, i: int):
    """(remaining legs mask, upper-pair indices among them) of trial index i; None if < 2."""
    keep = ~np.asarray(ds.disabled.values[i], bool)
    if keep.sum() < 2:
        return None
    return keep, np.triu_indices(int(keep.sum()), 1)


def _pattern_change(ds: xr.Dataset, mask: np.ndarray) -> float:
    """Median over the masked trials of the mean |change| [deg] of the remaining legs' pairwise
    relative phases from the 3 s before the amputation to the last 3 s."""
    changes = []
    for i in np.flatnonzero(mask):
        if (legs := _remaining_pairs(ds, i)) is None:
            continue
        keep, iu = legs
        pre = ds.rel_phase_pre.values[i][np.ix_(keep, keep)][iu]
        end = ds.rel_phase_end.values[i][np.ix_(keep, keep)][iu]
        changes.append(np.degrees(np.abs(np.angle(np.exp(1j * (end - pre))))).mean())
    return _median(changes)


def _locked_before(ds: xr.Dataset) -> np.ndarray:
    """(n,) bool: the legs that remain were locked by the locking rule's test (every pair >=
    metrics.LOCK_THRESHOLD, some pair more than metrics.MIN_SPREAD from in phase) over the 3 s
    before the amputation."""
    out = np.zeros(ds.sizes["trial"], bool)
    for i in range(len(out)):
        if (legs := _remaining_pairs(ds, i)) is None:
            continue
        keep, iu = legs
        strength = ds.rel_strength_pre.values[i][np.ix_(keep, keep)][iu]
        phase = ds.rel_phase_pre.values[i][np.ix_(keep, keep)][iu]
        out[i] = (strength >= metrics.LOCK_THRESHOLD).all() and (
            np.abs(phase) > metrics.MIN_SPREAD
        ).any()
    return out


def _readapt_edge(n: int, ds: xr.Dataset) -> str:
    """Why re-adaptation times are 0 s or never, from the amputated trials of one robot."""
    failed = ds.fell.values | ds.diverged.values
    rt = np.where(failed, np.inf, ds.readapt_time.values)
    total, zero, never = len(rt), rt == 0.0, ~np.isfinite(rt)
    bits = []
    if zero.any():
        through = int((zero & _locked_before(ds)).sum())
        text = (
            f"{int(zero.sum())} of {total} trials on {_legs(n)} were locked from the amputation "
            "on: the remaining legs' first window after it already passes the locking rule, "
            "which asks for no new pattern, so their re-adaptation time is 0 s by that rule. "
            f"{through} of them were locked by the same test in the 3 s before, i.e. stayed "
            "locked through the amputation"
        )
        if through < zero.sum():
            left_legs = _median((~ds.disabled.values[zero]).sum(axis=1))
            text += (
                f"; the other {int(zero.sum()) - through} did not pass it over those 3 s but "
                f"were locked by the end of the first {metrics.LOCK_CYCLES:g} cycles after "
                f"the amputation, among fewer legs (median {left_legs:g} left)"
            )
        change = _pattern_change(ds, zero)
        if np.isfinite(change):
            text += (
                f", and their remaining legs' relative phases differ by a median of {change:.0f}"
                " deg between the 3 s before the amputation and the last 3 s"
            )
            text += (
                " (less than the rule's 45 deg: the old pattern went on, no new gait formed)"
                if change < np.degrees(metrics.MIN_SPREAD)
                else " (by the end the pattern had changed)"
            )
        bits.append(text + ".")
    if never.any():
        left = float(np.min(horizon(ds) - ds.amputation_time.values))
        need = metrics.LOCK_CYCLES * metrics.CYCLE_S + metrics.HOLD_S
        bits.append(
            f"{int(never.sum())} of {total} on {_legs(n)} never locked again in the {left:g} s "
            f"left (a locked stretch needs {need:.1f} s: {metrics.LOCK_CYCLES:g} cycles plus "
            f"{metrics.HOLD_S:g} s held"
            + (f"; {int(failed.sum())} fell or diverged" if failed.any() else "")
            + ")."
        )
    return " ".join(_capital(b) for b in bits)


def _explain_claim4(rows, results) -> list[str]:
    p = {x: _part_rows(rows, 4, x) for x in "abcde"}
    out = [
        _sentence(
            p["a"],
            "Remaining legs' alpha, last 3 s against the 3 s before the amputation (median "
            "change), minus intact legs' change over the same windows",
            "the claim needs a rise beyond the intact robot's own (> 0)",
        ),
        _sentence(
            p["b"],
            "Remaining legs' duty factor (stance fraction), same windows (median change)",
            "the claim needs longer stance (> 0)",
        ),
    ]
    c = _sentence(
        p["c"],
        "Median re-adaptation time (onset of a locked stretch of the remaining legs after the "
        "amputation)",
        f"'within seconds' is <= {claims.READAPT_MAX_S:g} s",
    )
    edges = []
    for row in _measured(p["c"]):
        ds, _ = measures.amputation_trials(results.get(row["robot"], {}))
        if ds is not None:
            edges.append(_readapt_edge(row["robot"], ds))
    edges = [e for e in edges if e]
    if edges:
        c += " " + " ".join(edges)
    out.append(c)
    out.append(
        _sentence(
            p["d"],
            f"Amputated trials walking forward (walking speed along the body's heading > "
            f"{claims.WALKING_MIN_SPEED:g} m/s over the last 3 s, not fallen)",
            f"'most' needs more than {claims.MAJORITY:.0%}",
            _fraction_show,
        )
    )
    paired = any("paired" in r["measure"] for r in p["e"])
    out.append(
        _sentence(
            p["e"],
            "Median walking speed change (along the body's heading), after the amputation minus "
            + ("the same trials before it" if paired else "intact trials"),
            "'more slowly' needs < 0",
        )
    )
    robots = sorted({r["robot"] for r in _measured(p["d"] + p["e"])})
    older = [  # the studies 4d and 4e read (measures.amputation_trials, intact_trials)
        f"{ds.attrs.get('study_name', kind)} ({_legs(n)})"
        for n in robots
        for kind in ("amputation", "intact", "baselines")
        if (ds := results.get(n, {}).get(kind)) is not None and store.lacking(ds)
    ]
    if older:
        out.append(
            f"Results files of an older version, without the walking speed: {_and(older)}; "
            "their net speed along the initial heading stands in for it."
        )
    return out


def _formed_at_once(ds: xr.Dataset) -> np.ndarray:
    """(n,) bool: the gait formed in the first locking window (within 2 cycles of the start)."""
    t0 = float(ds.time.values[0]) if "time" in ds.coords and ds.sizes.get("time", 0) else 0.0
    at_once = metrics.LOCK_CYCLES * metrics.CYCLE_S + t0
    ok = ~(ds.fell.values | ds.diverged.values)
    return ok & (ds.gait_time.values <= at_once)


def _fixed_edge(n: int, res) -> str:
    fixed = measures.baseline_trials(res, "fixed")
    adaptive = measures.baseline_trials(res, "adaptive")
    if fixed is None:
        return ""
    once = _formed_at_once(fixed)
    if 2 * once.sum() <= len(once):  # not what the group's median rests on
        return ""
    alpha = _median(fixed.alpha_fixed.values)
    text = (
        f"{int(once.sum())} of {len(once)} fixed-alpha trials on {_legs(n)} formed their gait "
        f"within the first 2 cycles ({metrics.LOCK_CYCLES * metrics.CYCLE_S:.2f} s)"
    )
    if adaptive is not None:
        text += (
            f", against a median {_median(measures.gait_times(adaptive)):.2f} s for adaptive alpha"
        )
    if alpha > 0:
        text += (
            f": with alpha fixed at {alpha:.3g} > 0 from t = 0, the load feedback acts while the "
            "oscillators grow from rest, so the legs never start in phase and the locking rule "
            "passes at once, while the adaptive learner starts at alpha = 0, in phase, and must "
            "first drift apart"
        )
    return text


def _explain_claim5(rows, results) -> list[str]:
    p = {x: _part_rows(rows, 5, x) for x in ("a", "b", "c1", "c2")}
    a = _sentence(
        p["a"],
        "Median gait-formed time, adaptive minus fixed alpha",
        "the claim needs adaptive faster (< 0)",
    )
    edges = [_fixed_edge(r["robot"], results.get(r["robot"], {})) for r in _measured(p["a"])]
    edges = [e for e in edges if e]
    if edges:
        a += " " + " ".join(_capital(e) + "." for e in edges)
    out = [
        a,
        _sentence(
            p["b"],
            "Median gait-formed time, slow-only minus adaptive",
            "'converges slowly' needs > 0",
        ),
        _sentence(
            p["c1"],
            "alpha's fluctuation over the last 3 s (within-trial CV), fast-only over adaptive",
            "'unstable' (first reading) needs > 1",
        ),
        _sentence(
            p["c2"],
            "Share of trials still locked over the last 3 s, fast-only minus adaptive",
            "'unstable' (second reading) needs < 0",
            lambda r: f"{_estimate(r)}" + (f", {r['note']}" if r["note"] else ""),
        ),
    ]
    return out


def _explain_claim6(rows, results) -> list[str]:
    parts = _part_rows(rows, 6, "")
    return [
        _sentence(
            parts,
            "No-feedback (alpha = 0) trials ending in phase",
            f"the claim needs at least {claims.IN_PHASE_FRACTION:.0%}",
            _fraction_show,
        )
    ]


EXPLAINERS = {
    1: _explain_claim1,
    2: _explain_claim2,
    3: _explain_claim3,
    4: _explain_claim4,
    5: _explain_claim5,
    6: _explain_claim6,
}


def _combination(rows: list[dict], claim: int) -> str:
    """How the parts' verdicts make the claim's (when there are several parts)."""
    parts = [r for r in rows if r["kind"] == "part" and r["claim"] == claim]
    letters = list(dict.fromkeys(r["part"] for r in parts))
    if len(letters) < 2:
        return ""
    summary = "; ".join(
        f"{claim}{x or ''} {_by_verdict(_part_rows(rows, claim, x))}" for x in letters
    )
    return (
        f"Parts: {summary}. A claim is reproduced only when every part is, on every robot "
        "measured; 5c1 and 5c2 are two readings of 'unstable', the better one counts."
        if claim == 5
        else f"Parts: {summary}. A claim is reproduced only when every part is, on every robot "
        "measured."
    )


def explain(rows: list[dict], results: Results) -> dict[int, list[str]]:
    """{claim: sentences} saying what was measured, the numbers, and why a verdict that rests
    on an edge of a rule (a re-adaptation time of 0 s, a gait formed at once, too few trials for
    the interval) came out as it did."""
    out = {}
    for claim, fn in EXPLAINERS.items():
        sentences = [s for s in fn(rows, results) if s]
        combo = _combination(rows, claim)
        out[claim] = sentences + ([combo] if combo else [])
    return out
