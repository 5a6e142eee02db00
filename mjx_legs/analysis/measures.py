"""The study's claims, measured on stored study results, with 95 % CIs and computed verdicts.

Input: ``results = {n_legs: {"intact": ds, "amputation": ds, "baselines": ds}}`` — Datasets in
the format of :mod:`mjx_legs.store` (one per study and robot; any of them may be missing).
:func:`evaluate` returns the claims table, a list of dicts (one per measured part, robot, and
the aggregates); :func:`to_markdown` renders it. No verdict is ever typed in: each comes from a
rule below applied to the data.

Which trials feed which claim
-----------------------------
- intact: trials of the "intact" results with mode "adaptive" and no amputation; if there is no
  intact file, the "adaptive" group of the baselines (the ``source`` column says which).
- amputation: trials of the "amputation" results with mode "adaptive" and >= 1 disabled leg.
- baselines: the trials of each learner mode (``mode`` coordinate) of the "baselines" results.
- A trial that fell or diverged counts as "no gait formed" (gait times), "not walking" and
  "not locked"; it is left out of alpha, duty-factor and speed statistics (meaningless there).

Statistics (all two-sided 95 %, :mod:`mjx_legs.analysis.stats` on scipy.stats)
--------------------------------------------------------------------
- Fractions: Wilson score interval (exact enough for small n and for 0 % / 100 %, where the
  normal approximation collapses to a zero-width interval).
- Medians, differences and ratios of medians, coefficients of variation: BCa bootstrap
  (percentile where BCa is undefined, e.g. identical trials), stats.N_RESAMPLES resamples of
  the trials (each group resampled on its own), fixed seed stats.SEED so a table is
  reproducible.
- Median gait-formed (1b) and re-adaptation (4c) times: Kaplan-Meier median of right-censored
  times: a trial that never formed a gait (``+inf``, or a failed trial) is censored at the
  time that was left to observe it (the horizon, or horizon - amputation time); the CI inverts
  the survival function's pointwise band (stats.time_to_event). A median that is not reached
  (half or more of the trials never formed a gait) reads "never" and is stored as the time
  left; a "never" estimate passes no upper bound, and a CI reaching "never" is at most
  "partly", even when fewer seconds were left to observe than the bound (short trials).
- Differences of median gait-formed times between groups (5a, 5b): bootstrap as above of the
  times with "never" replaced by the horizon (one censoring time for all trials, so a median
  below it is the Kaplan-Meier median).

Verdict rules
-------------
Every part states a claimed side of a threshold ("<= 3.57 s", "> 0", ...):
  - "reproduced": the whole 95 % CI lies on the claimed side;
  - "partly": the point estimate is on the claimed side, the CI is not;
  - "not reproduced": the point estimate is not on the claimed side;
  - "not measured": no data for it (no results file, no trial, no saved time series).
Parts of a claim (1a, 1b, ...) combine per robot: "reproduced" if every part is measured and
reproduced, "not measured" if none is measured, "not reproduced" if no measured part is at
least partly reproduced, else "partly". Parts with the same letter and a digit (5c1, 5c2) are
alternative readings of one phrase ("unstable"): the best of them counts as that letter. A
claim's overall verdict combines its robots by the same rule (robots without data are left
out, and listed in the row).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import xarray as xr

from mjx_legs.analysis import stats, summary
from mjx_legs.analysis.summary import horizon
from mjx_legs.core import metrics

# --- Thresholds (each is a reading of a phrase of one of the study's claims) --------------

CPG_HZ = 1.4  # docs/model.md §1: the study walks at 1.4 Hz
# Claim 1 "within a few walking steps": 5 CPG cycles at 1.4 Hz = 3.57 s from the in-phase
# start to the onset of the locked stretch (metrics.gait_formed_time's time).
FEW_STEPS_CYCLES = 5
FEW_STEPS_S = FEW_STEPS_CYCLES / CPG_HZ
# Claims 1, 4, 6 "forms"/"most": a majority of the trials, more than half.
MAJORITY = 0.5
# Claim 2: a robot's gait "resembles" the animal gait if more than half of its intact trials end
# (last 3 s) classified as that gait (metrics.classify_gait, nearest phase template).
EXPECTED_GAIT_FRACTION = 0.5
# Claim 3 "narrow range": the coefficient of variation (std / mean) across intact trials of a
# leg's converged alpha is below 0.25, for every leg (a quarter of the mean: alpha stays within
# about +-50 % of its mean in 95 % of the trials).
ALPHA_CV_MAX = 0.25
# Claim 3 "converges": alpha's mean over the last 3 s differs from its mean over the 3 s before
# by less than 10 % (median over legs and saved trials). The slow learner's time constant is
# 4.6 s, so a still-rising alpha moves far more than this between two such windows.
ALPHA_DRIFT_MAX = 0.1
DRIFT_WINDOW_S = metrics.STEADY_S  # [s] each of the two windows
# Claim 4 "within seconds": median re-adaptation time (onset of the new locked stretch after the
# amputation) below 5 s, i.e. 7 CPG cycles, a third of the 15 s left after the amputation.
READAPT_MAX_S = 5.0
# Claims 4, 5: "walks forward" as in the summary table: not fell, not diverged, speed over the
# last 3 s above 2 cm/s (summary.WALKING_MIN_SPEED).
WALKING_MIN_SPEED = summary.WALKING_MIN_SPEED
# Claim 5 "fast-only is unstable", two readings (either one counts, see the module docstring):
#  c1: alpha fluctuates more: the within-trial coefficient of variation of alpha over the last
#      3 s (median over legs) is higher for fast-only than for adaptive (ratio of medians > 1);
#  c2: the gait holds less often: a smaller fraction of trials is locked over the last 3 s
#      (every pair's locking strength >= metrics.LOCK_THRESHOLD and some pair further than
#      metrics.MIN_SPREAD from in phase: gait_formed_time's rule on the final window).
FLUCTUATION_WINDOW_S = metrics.STEADY_S  # [s]
# Claim 6 "the legs stay in phase": at least 90 % of the no-feedback trials end classified
# "in_phase" (a stricter bar than a majority: the claim is about every trial without feedback).
IN_PHASE_FRACTION = 0.9

VERDICTS = ("reproduced", "partly", "not reproduced", "not measured")
REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_MEASURED = VERDICTS

STATEMENTS = {
    1: "From the in-phase start, each robot forms a stable gait within a few walking steps.",
    2: "The gaits resemble animal gaits: trot (4), bipod (6), metachronal waves (8, 20).",
    3: "alpha converges per leg to a narrow range when intact.",
    4: "After amputation, alpha of the remaining legs rises, stance phases lengthen, and a new "
    "gait emerges within seconds; most amputation patterns still walk forward, more slowly.",
    5: "Adaptive alpha forms gaits faster than the fixed-alpha baseline; slow-only converges "
    "slowly, fast-only is unstable.",
    6: "With no feedback (alpha = 0), the legs stay in phase: there is no coordination without "
    "feedback.",
}

Results = Mapping[int, Mapping[str, xr.Dataset]]


def expected_gaits(n_legs: int) -> tuple[str, ...]:
    """Gait classes of metrics.GAIT_CLASSES that claim 2 expects on ``n_legs`` legs.

    4: trot; 6: bipod; 8 and more: a metachronal wave in either direction (the direction is
    reported separately: the study's millipede waves run from the back to the front, which
    metrics calls "wave_forward").
    """
    if n_legs == 4:
        return ("trot",)
    if n_legs == 6:
        return ("bipod",)
    return ("wave_forward", "wave_backward")


# --- Statistics -------------------------------------------------------------------------------


def _median(x):
    return np.median(x, axis=1)


def _censored(times: np.ndarray, censor) -> np.ndarray:
    """Times with "never" (inf, or NaN) replaced by the censoring time."""
    times = np.asarray(times, float)
    return np.where(np.isfinite(times), times, np.broadcast_to(censor, times.shape))


def verdict(value: float, lo: float, hi: float, side: str, threshold: float) -> str:
    """The part rule of the module docstring: is the value (and its CI) on the claimed side?"""
    if not np.isfinite(value):
        return NOT_MEASURED
    ok = {
        "<": lambda x: x < threshold,
        "<=": lambda x: x <= threshold,
        ">": lambda x: x > threshold,
        ">=": lambda x: x >= threshold,
    }[side]
    if not ok(value):
        return NOT_REPRODUCED
    # the far end of the CI from the threshold's side is the one that must pass
    worst = hi if side in ("<", "<=") else lo
    return REPRODUCED if np.isfinite(worst) and ok(worst) else PARTLY


def combine(verdicts: Sequence[str]) -> str:
    """Parts (or robots) -> one verdict, by the rule of the module docstring."""
    measured = [v for v in verdicts if v != NOT_MEASURED]
    if not measured:
        return NOT_MEASURED
    if len(measured) == len(verdicts) and all(v == REPRODUCED for v in measured):
        return REPRODUCED
    if all(v == NOT_REPRODUCED for v in measured):
        return NOT_REPRODUCED
    return PARTLY


def best(verdicts: Sequence[str]) -> str:
    """Alternative readings of one phrase: the most favourable verdict counts."""
    order = (REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_MEASURED)
    return min(verdicts, key=order.index) if verdicts else NOT_MEASURED


# --- Trial selection --------------------------------------------------------------------------


def _select(ds: xr.Dataset, mask) -> xr.Dataset:
    return ds.isel(trial=np.flatnonzero(np.asarray(mask)))


def _failed(ds: xr.Dataset) -> np.ndarray:
    return np.asarray(ds.fell.values | ds.diverged.values, bool)


def _mode(ds: xr.Dataset, mode: str) -> np.ndarray:
    return np.asarray(ds["mode"].values == mode)


def _amputated(ds: xr.Dataset) -> np.ndarray:
    return np.asarray(ds.n_amputated.values > 0)


def intact_trials(res: Mapping[str, xr.Dataset]) -> tuple[xr.Dataset | None, str]:
    """(intact adaptive trials, where they come from) of one robot; (None, reason) if none."""
    ds = res.get("intact")
    if ds is not None:
        sel = _select(ds, _mode(ds, "adaptive") & ~_amputated(ds))
        if sel.sizes["trial"]:
            return sel, f"{ds.attrs.get('study_name', 'intact')} (adaptive, intact)"
    ds = res.get("baselines")
    if ds is not None:
        sel = _select(ds, _mode(ds, "adaptive") & ~_amputated(ds))
        if sel.sizes["trial"]:
            return sel, f"{ds.attrs.get('study_name', 'baselines')} (adaptive group)"
    return None, "no intact results"


def amputation_trials(res: Mapping[str, xr.Dataset]) -> tuple[xr.Dataset | None, str]:
    ds = res.get("amputation")
    if ds is None:
        return None, "no amputation results"
    sel = _select(ds, _mode(ds, "adaptive") & _amputated(ds))
    if not sel.sizes["trial"]:
        return None, "no amputated adaptive trial in the amputation results"
    return sel, f"{ds.attrs.get('study_name', 'amputation')} (adaptive, amputated)"


def baseline_trials(res: Mapping[str, xr.Dataset], mode: str) -> xr.Dataset | None:
    ds = res.get("baselines")
    if ds is None:
        return None
    sel = _select(ds, _mode(ds, mode) & ~_amputated(ds))
    return sel if sel.sizes["trial"] else None


# --- Per-trial quantities ---------------------------------------------------------------------


def gait_times(ds: xr.Dataset) -> np.ndarray:
    """(n,) [s] gait-formed times, +inf = never; failed trials count as never. Censored at
    horizon(ds)."""
    return np.where(_failed(ds), np.inf, ds.gait_time.values.astype(float))


def readapt_times(ds: xr.Dataset) -> np.ndarray:
    """(n,) [s] re-adaptation times, +inf = never; failed trials count as never. Censored at
    the time left after the amputation, horizon(ds) - amputation_time."""
    return np.where(_failed(ds), np.inf, ds.readapt_time.values.astype(float))


def locked_at_end(ds: xr.Dataset) -> np.ndarray:
    """(n,) bool: a non-trivial gait is locked over the last 3 s among the active legs.

    Every pair of active legs has rel_strength_end >= metrics.LOCK_THRESHOLD and at least one
    pair's |rel_phase_end| > metrics.MIN_SPREAD (gait_formed_time's rule on the final window).
    Failed trials are not locked.
    """
    n_legs = ds.sizes["leg"]
    active = ~np.asarray(ds.disabled.values, bool)
    pairs = np.triu(np.ones((n_legs, n_legs), bool), 1) & active[:, :, None] & active[:, None, :]
    strength, phase = ds.rel_strength_end.values, ds.rel_phase_end.values
    locked = np.all(np.where(pairs, strength >= metrics.LOCK_THRESHOLD, True), axis=(1, 2))
    spread = np.any(pairs & (np.abs(phase) > metrics.MIN_SPREAD), axis=(1, 2))
    return locked & spread & pairs.any(axis=(1, 2)) & ~_failed(ds)


def _series_of(ds: xr.Dataset) -> xr.Dataset | None:
    """The saved time series of the trials of ``ds`` that did not fail (None if none)."""
    if "alpha" not in ds or ds.sizes.get("series", 0) == 0:
        return None
    ok = ds.trial.values[~_failed(ds)]
    keep = np.flatnonzero(np.isin(ds.series.values, ok))
    return ds.isel(series=keep) if keep.size else None


def alpha_fluctuation(ds: xr.Dataset, window_s: float = FLUCTUATION_WINDOW_S) -> np.ndarray:
    """(s,) per saved trial: median over active legs of std / mean of alpha in the last window.

    Legs whose mean alpha is 0 (no feedback) have no defined fluctuation and are left out.
    """
    s = _series_of(ds)
    if s is None:
        return np.zeros(0)
    t = s.time.values
    win = t > t[-1] - window_s
    a = s.alpha.values[:, win]  # (s, w, L)
    active = s.active.values[:, win].all(axis=1)  # (s, L)
    mean, std = a.mean(axis=1), a.std(axis=1)
    cv = np.where(active & (mean > 0), std / np.where(mean > 0, mean, 1.0), np.nan)
    return np.array([np.nanmedian(r) if np.isfinite(r).any() else np.nan for r in cv])


def alpha_drift(ds: xr.Dataset, window_s: float = DRIFT_WINDOW_S) -> np.ndarray:
    """(s,) per saved trial: median over legs of |mean alpha (last window) - mean alpha (the
    window before)| / mean alpha (last window)."""
    s = _series_of(ds)
    if s is None:
        return np.zeros(0)
    t = s.time.values
    if t[-1] - t[0] < 2 * window_s:
        return np.zeros(0)
    last = t > t[-1] - window_s
    before = (t > t[-1] - 2 * window_s) & ~last
    m1 = s.alpha.values[:, last].mean(axis=1)
    m0 = s.alpha.values[:, before].mean(axis=1)
    rel = np.abs(m1 - m0) / np.where(m1 > 0, m1, np.nan)
    return np.array([np.nanmedian(r) if np.isfinite(r).any() else np.nan for r in rel])


def remaining_change(ds: xr.Dataset, pre: str, end: str, relative: bool) -> np.ndarray:
    """(n,) per amputated trial: mean over the remaining legs of end - pre (or end / pre - 1)."""
    ok = ~_failed(ds)
    keep = ~np.asarray(ds.disabled.values, bool)
    a, b = ds[pre].values, ds[end].values
    if relative:
        change = b / np.where(a > 0, a, np.nan) - 1.0
    else:
        change = b - a
    change = np.where(keep, change, np.nan)
    out = np.array([np.nanmean(r) if np.isfinite(r).any() else np.nan for r in change])
    return out[ok & np.isfinite(out)]


def _finite(x) -> np.ndarray:
    x = np.asarray(x, float)
    return x[np.isfinite(x)]


# --- Rows -------------------------------------------------------------------------------------


def _fmt(value: float, unit: str) -> str:
    if not np.isfinite(value):
        return "–"
    if unit == "%":
        return f"{100 * value:.0f} %"
    if unit == "s":
        return f"{value:.2f} s"
    if unit == "m/s":
        return f"{value:+.3f} m/s"
    if unit == "%+":
        return f"{100 * value:+.1f} %"
    if unit == "x":
        return f"{value:.2f}x"
    return f"{value:+.3f}" if unit == "+" else f"{value:.3f}"


def _row(
    claim: int,
    part: str,
    robot,
    measure: str,
    value=math.nan,
    ci=(math.nan, math.nan),
    n: int = 0,
    side: str = "",
    threshold: float = math.nan,
    unit: str = "",
    source: str = "",
    note: str = "",
    never_at: float | None = None,
) -> dict:
    """One measured part: the value, its CI, the rule and the computed verdict."""
    lo, hi = ci
    v = verdict(value, lo, hi, side, threshold) if side else NOT_MEASURED
    if never_at is not None and side in ("<", "<=") and v != NOT_MEASURED:
        # A censored time ("never") passes no upper bound, even one above the time left.
        if value >= never_at - 1e-6:
            v = NOT_REPRODUCED
        elif hi >= never_at - 1e-6 and v == REPRODUCED:
            v = PARTLY
    if n == 0:
        v = NOT_MEASURED

    def show(x):
        if never_at is not None and np.isfinite(x) and x >= never_at - 1e-6:
            return "never"
        return _fmt(x, unit)

    text = show(value)
    if np.isfinite(lo) and np.isfinite(hi):
        text += f" [{show(lo)}, {show(hi)}]"
    return {
        "claim": claim,
        "part": part,
        "robot": robot,
        "measure": measure,
        "value": float(value),
        "ci_low": float(lo),
        "ci_high": float(hi),
        "n": int(n),
        "rule": f"{side} {_fmt(threshold, unit)}" if side else "",
        "verdict": v,
        "text": text if n else "–",
        "source": source,
        "note": note,
    }


def _fraction_row(claim, part, robot, measure, hits, side, threshold, **kw) -> dict:
    hits = np.asarray(hits, bool)
    n = int(hits.size)
    value = float(hits.mean()) if n else math.nan
    return _row(
        claim,
        part,
        robot,
        measure,
        value,
        stats.proportion_ci(int(hits.sum()), n),
        n,
        side,
        threshold,
        "%",
        **kw,
    )


def _median_row(claim, part, robot, measure, x, side, threshold, unit, **kw) -> dict:
    x = _finite(x)
    return _row(
        claim,
        part,
        robot,
        measure,
        *_split(stats.bootstrap_ci(_median, x)),
        len(x),
        side,
        threshold,
        unit,
        **kw,
    )


def _time_row(claim, part, robot, measure, times, censor, side, threshold, never_at, **kw):
    """A median time to an event: Kaplan-Meier median and CI of ``times`` (+inf = never)
    right-censored at ``censor``; "not reached" (inf) is stored and shown as ``never_at``."""
    km = stats.time_to_event(times, censor)
    value, lo, hi = np.minimum([km.median, km.low, km.high], never_at)
    return _row(
        claim,
        part,
        robot,
        measure,
        value,
        (lo, hi),
        km.n,
        side,
        threshold,
        "s",
        never_at=never_at,
        **kw,
    )


def _split(est_lo_hi):
    est, lo, hi = est_lo_hi
    return est, (lo, hi)


def _missing(claim, part, robot, measure, note) -> dict:
    return _row(claim, part, robot, measure, note=note)


# --- The claims -------------------------------------------------------------------------------


def claim1(n: int, res: Mapping[str, xr.Dataset]) -> list[dict]:
    """1a: a gait forms in most intact trials; 1b: median onset within FEW_STEPS_S."""
    ds, src = intact_trials(res)
    if ds is None:
        return [
            _missing(1, "a", n, "fraction of intact trials forming a gait", src),
            _missing(1, "b", n, "median gait-formed time", src),
        ]
    t, h = gait_times(ds), horizon(ds)
    return [
        _fraction_row(
            1,
            "a",
            n,
            "fraction of intact trials forming a gait",
            np.isfinite(t),
            ">",
            MAJORITY,
            source=src,
        ),
        _time_row(
            1,
            "b",
            n,
            "median gait-formed time (never = censored at the horizon)",
            t,
            h,
            "<=",
            FEW_STEPS_S,
            never_at=h,
            source=src,
            note=f"{FEW_STEPS_CYCLES} CPG cycles at {CPG_HZ} Hz",
        ),
    ]


def claim2(n: int, res: Mapping[str, xr.Dataset]) -> list[dict]:
    """2: most intact trials end in the animal gait of their robot."""
    want = expected_gaits(n)
    measure = f"fraction of intact trials ending in {' or '.join(want)}"
    ds, src = intact_trials(res)
    if ds is None:
        return [_missing(2, "", n, measure, src)]
    cls = np.asarray(ds.gait_class_end.values, int)
    names = np.array(metrics.GAIT_CLASSES)[cls]
    hits = np.isin(names, want) & ~_failed(ds)
    counts = {c: int(k) for c, k in zip(*np.unique(names, return_counts=True), strict=True)}
    note = "classes: " + ", ".join(
        f"{c} {k}" for c, k in sorted(counts.items(), key=lambda x: -x[1])
    )
    return [
        _fraction_row(2, "", n, measure, hits, ">", EXPECTED_GAIT_FRACTION, source=src, note=note)
    ]


def _max_cv(a):
    """(B, n, L) -> (B,) max over legs of std / mean across trials."""
    mean = a.mean(axis=1)
    return np.max(a.std(axis=1, ddof=1) / np.where(mean > 0, mean, np.nan), axis=-1)


def claim3(n: int, res: Mapping[str, xr.Dataset]) -> list[dict]:
    """3a: every leg's CV of converged alpha across trials < ALPHA_CV_MAX; 3b: alpha converged."""
    ds, src = intact_trials(res)
    measure_a = "largest per-leg CV of converged alpha across trials"
    measure_b = "median relative drift of alpha between the last two 3 s windows"
    if ds is None:
        return [_missing(3, "a", n, measure_a, src), _missing(3, "b", n, measure_b, src)]
    ok = ~_failed(ds)
    alpha = ds.alpha_end.values[ok]
    alpha = alpha[np.isfinite(alpha).all(axis=1)]
    rows = []
    if len(alpha) >= 2:
        cv_legs = alpha.std(axis=0, ddof=1) / alpha.mean(axis=0)
        note = "per leg: " + " ".join(
            f"{leg}:{c:.2f}" for leg, c in zip(ds.leg.values, cv_legs, strict=True)
        )
        est, ci = _split(stats.bootstrap_ci(_max_cv, alpha))
        rows.append(
            _row(
                3, "a", n, measure_a, est, ci, len(alpha), "<", ALPHA_CV_MAX, source=src, note=note
            )
        )
    else:
        rows.append(_missing(3, "a", n, measure_a, "fewer than 2 intact trials"))
    drift = _finite(alpha_drift(ds))
    if drift.size:
        rows.append(
            _median_row(
                3, "b", n, measure_b, drift, "<", ALPHA_DRIFT_MAX, "", source=src + ", saved series"
            )
        )
    else:
        rows.append(_missing(3, "b", n, measure_b, "no saved alpha series (or trials < 6 s)"))
    return rows


def claim4(n: int, res: Mapping[str, xr.Dataset]) -> list[dict]:
    """4a alpha rises, 4b stance lengthens, 4c re-adapts within READAPT_MAX_S, 4d most walk
    forward, 4e more slowly than intact."""
    measures = {
        "a": "median relative change of remaining legs' alpha (end / before - 1)",
        "b": "median change of remaining legs' duty factor (end - before)",
        "c": "median re-adaptation time (never = censored at the time left)",
        "d": f"fraction of amputated trials walking forward (> {WALKING_MIN_SPEED} m/s)",
        "e": "median speed, amputated (last 3 s) minus intact",
    }
    ds, src = amputation_trials(res)
    if ds is None:
        return [_missing(4, p, n, m, src) for p, m in measures.items()]
    rows = [
        _median_row(
            4,
            "a",
            n,
            measures["a"],
            remaining_change(ds, "alpha_pre", "alpha_end", True),
            ">",
            0.0,
            "%+",
            source=src,
        ),
        _median_row(
            4,
            "b",
            n,
            measures["b"],
            remaining_change(ds, "duty_pre", "duty_end", False),
            ">",
            0.0,
            "+",
            source=src,
        ),
    ]
    left = horizon(ds) - ds.amputation_time.values
    # A new gait "emerges" at once (0 s) when the remaining legs were locked before the
    # amputation and stay locked: gait_formed_time does not ask for a change of pattern.
    at_once = float(np.mean(ds.readapt_time.values == 0.0))
    rows.append(
        _time_row(
            4,
            "c",
            n,
            measures["c"],
            readapt_times(ds),
            left,
            "<=",
            READAPT_MAX_S,
            never_at=float(np.max(left)),
            source=src,
            note=f"{at_once:.0%} locked from the amputation on (0 s)",
        )
    )
    walking = np.asarray(summary.walking(ds).values, bool)
    rows.append(_fraction_row(4, "d", n, measures["d"], walking, ">", MAJORITY, source=src))
    amp_speed = _finite(ds.speed_end.values[~_failed(ds)])
    intact, isrc = intact_trials(res)
    if intact is not None:
        ref = _finite(intact.speed_end.values[~_failed(intact)])
        est, ci = _split(stats.bootstrap_ci(lambda a, b: _median(a) - _median(b), amp_speed, ref))
        rows.append(
            _row(
                4,
                "e",
                n,
                measures["e"],
                est,
                ci,
                min(len(amp_speed), len(ref)),
                "<",
                0.0,
                "m/s",
                source=f"{src} vs {isrc}",
            )
        )
    else:
        # no intact study: the same trials' speed over the 3 s before the amputation
        ok = ~_failed(ds)
        diff = _finite(ds.speed_end.values[ok] - ds.speed_pre.values[ok])
        rows.append(
            _median_row(
                4,
                "e",
                n,
                "median paired speed change (end - before)",
                diff,
                "<",
                0.0,
                "m/s",
                source=src,
                note="no intact results: paired with speed_pre",
            )
        )
    return rows


def claim5(n: int, res: Mapping[str, xr.Dataset]) -> list[dict]:
    """5a adaptive faster than fixed; 5b slow-only slower than adaptive; 5c fast-only unstable
    (c1: alpha fluctuates more; c2: fewer trials locked at the end)."""
    measures = {
        "a": "median gait-formed time, adaptive minus fixed",
        "b": "median gait-formed time, slow-only minus adaptive",
        "c1": "alpha fluctuation (CV over the last 3 s), fast-only / adaptive",
        "c2": "fraction locked over the last 3 s, fast-only minus adaptive",
    }
    groups = {m: baseline_trials(res, m) for m in ("adaptive", "fixed", "slow_only", "fast_only")}
    adaptive = groups["adaptive"]
    src = res["baselines"].attrs.get("study_name", "baselines") if "baselines" in res else ""

    def diff_row(part, x, y):
        if x is None or y is None:
            return _missing(5, part, n, measures[part], "no baselines results (or group)")
        tx, ty = _censored(gait_times(x), horizon(x)), _censored(gait_times(y), horizon(y))
        est, ci = _split(stats.bootstrap_ci(lambda a, b: _median(a) - _median(b), tx, ty))
        side = "<" if part == "a" else ">"
        return _row(
            5,
            part,
            n,
            measures[part],
            est,
            ci,
            min(x.sizes["trial"], y.sizes["trial"]),
            side,
            0.0,
            "s",
            source=src,
            note="never = censored at the horizon",
        )

    rows = [diff_row("a", adaptive, groups["fixed"]), diff_row("b", groups["slow_only"], adaptive)]
    fast = groups["fast_only"]
    if fast is None or adaptive is None:
        rows += [
            _missing(5, p, n, measures[p], "no baselines results (or group)") for p in ("c1", "c2")
        ]
        return rows
    fx, ax = _finite(alpha_fluctuation(fast)), _finite(alpha_fluctuation(adaptive))
    if fx.size and ax.size:
        est, ci = _split(stats.bootstrap_ci(lambda a, b: _median(a) / _median(b), fx, ax))
        rows.append(
            _row(
                5,
                "c1",
                n,
                measures["c1"],
                est,
                ci,
                min(fx.size, ax.size),
                ">",
                1.0,
                "x",
                source=src + ", saved series",
            )
        )
    else:
        rows.append(_missing(5, "c1", n, measures["c1"], "no saved alpha series"))
    lf, la = locked_at_end(fast).astype(float), locked_at_end(adaptive).astype(float)
    est, ci = _split(stats.bootstrap_ci(lambda a, b: a.mean(axis=1) - b.mean(axis=1), lf, la))
    rows.append(
        _row(
            5,
            "c2",
            n,
            measures["c2"],
            est,
            ci,
            min(lf.size, la.size),
            "<",
            0.0,
            "+",
            source=src,
            note=f"fast-only {lf.mean():.0%}, adaptive {la.mean():.0%}",
        )
    )
    return rows


def claim6(n: int, res: Mapping[str, xr.Dataset]) -> list[dict]:
    """6: (nearly) every no-feedback trial ends in phase."""
    measure = "fraction of no-feedback trials ending in_phase"
    ds = baseline_trials(res, "none")
    if ds is None:
        return [_missing(6, "", n, measure, "no baselines results (or 'none' group)")]
    in_phase = metrics.GAIT_CLASSES.index("in_phase")
    hits = (np.asarray(ds.gait_class_end.values) == in_phase) & ~_failed(ds)
    formed = np.isfinite(ds.gait_time.values).mean()
    return [
        _fraction_row(
            6,
            "",
            n,
            measure,
            hits,
            ">=",
            IN_PHASE_FRACTION,
            source=ds.attrs.get("study_name", "baselines"),
            note=f"gait formed in {formed:.0%}",
        )
    ]


CLAIMS = (claim1, claim2, claim3, claim4, claim5, claim6)


# --- The table --------------------------------------------------------------------------------


def _letter(part: str) -> str:
    return part.rstrip("0123456789")


def evaluate(results: Results) -> list[dict]:
    """Every claim on every robot of ``results``: part rows, then the per-robot and overall
    aggregate rows (``part`` = "" for a claim without parts; ``kind`` says which row is what:
    "part", "robot", "claim")."""
    robots = sorted(results)
    rows = []
    for number, fn in enumerate(CLAIMS, 1):
        per_robot = {}
        for n in robots:
            parts = fn(n, results[n])
            for p in parts:
                p["kind"] = "part"
            rows += parts
            by_letter = {}
            for p in parts:
                by_letter.setdefault(_letter(p["part"]), []).append(p["verdict"])
            per_robot[n] = combine([best(v) for v in by_letter.values()])
            if len(parts) > 1:
                rows.append(_aggregate(number, n, per_robot[n], "robot"))
        measured = [n for n in robots if per_robot[n] != NOT_MEASURED]
        overall = combine([per_robot[n] for n in robots]) if robots else NOT_MEASURED
        if robots and measured:
            overall = combine([per_robot[n] for n in measured])
        row = _aggregate(number, "all", overall, "claim")
        row["note"] = "robots measured: " + (", ".join(map(str, measured)) or "none")
        rows.append(row)
    return rows


def _aggregate(claim: int, robot, v: str, kind: str) -> dict:
    return {
        "claim": claim,
        "part": "",
        "robot": robot,
        "measure": STATEMENTS[claim] if kind == "claim" else "all parts",
        "value": math.nan,
        "ci_low": math.nan,
        "ci_high": math.nan,
        "n": 0,
        "rule": "",
        "verdict": v,
        "text": "",
        "source": "",
        "note": "",
        "kind": kind,
    }


def verdicts(rows: list[dict]) -> dict[int, str]:
    """{claim number: overall verdict} of an evaluated table."""
    return {r["claim"]: r["verdict"] for r in rows if r["kind"] == "claim"}


def _cell(text) -> str:
    return str(text).replace("|", "\\|")


def to_markdown(rows: list[dict]) -> str:
    """The claims table as Markdown: overall verdicts, then every measured part."""
    out = [
        "# The study's claims",
        "",
        "| claim | statement | verdict | robots measured |",
        "| --- | --- | --- | --- |",
    ]
    for r in rows:
        if r["kind"] == "claim":
            measured = r["note"].removeprefix("robots measured: ")
            out.append(
                f"| {r['claim']} | {_cell(r['measure'])} | **{r['verdict']}** | {measured} |"
            )
    out += [
        "",
        "## Measurements",
        "",
        "| claim | robot | measurement | value [95 % CI] | reproduced if | n | verdict | notes |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        if r["kind"] == "part":
            notes = "; ".join(x for x in (r["source"], r["note"]) if x)
            out.append(
                f"| {r['claim']}{r['part']} | {r['robot']} | {_cell(r['measure'])} | "
                f"{_cell(r['text'])} | {_cell(r['rule'])} | {r['n']} | {r['verdict']} | "
                f"{_cell(notes)} |"
            )
        elif r["kind"] == "robot":
            out.append(f"| {r['claim']} | {r['robot']} | *all parts* | | | | *{r['verdict']}* | |")
    out += ["", RULES_MARKDOWN]
    return "\n".join(out) + "\n"


RULES_MARKDOWN = f"""## How the verdicts are computed

- Each part states a claimed side of a threshold (column "reproduced if"). **reproduced**: the
  whole 95 % CI is on that side; **partly**: the estimate is, the CI is not; **not reproduced**:
  the estimate is not; **not measured**: no data.
- A claim's parts combine per robot (reproduced only if every part is measured and reproduced;
  not reproduced if no part is at least partly; else partly); parts 5c1/5c2 are alternative
  readings of "unstable", the better one counts. Robots combine by the same rule.
- CIs: Wilson score for fractions; BCa bootstrap ({stats.N_RESAMPLES} resamples, seed
  {stats.SEED}; percentile where BCa is undefined) for medians, their differences and ratios,
  and coefficients of variation. Median gait-formed and re-adaptation times: Kaplan-Meier,
  a trial without a gait right-censored at the time left to observe it; "never" = the median
  is not reached.
- Thresholds: a few walking steps = {FEW_STEPS_CYCLES} cycles at {CPG_HZ} Hz = {FEW_STEPS_S:.2f} s;
  a gait forms / most walk = more than {MAJORITY:.0%} of the trials; animal gait = more than
  {EXPECTED_GAIT_FRACTION:.0%} of intact trials in the expected class; narrow range = per-leg
  CV of converged alpha < {ALPHA_CV_MAX}; converged = drift between the last two
  {DRIFT_WINDOW_S:g} s windows < {ALPHA_DRIFT_MAX:.0%}; within seconds = re-adaptation
  < {READAPT_MAX_S:g} s; walking = speed over the last 3 s > {WALKING_MIN_SPEED} m/s, not fallen;
  unstable = alpha fluctuation ratio > 1 or fewer trials locked at the end; in phase = at least
  {IN_PHASE_FRACTION:.0%} of no-feedback trials classified in_phase.
- Trials that fell or diverged count as no gait, not walking, not locked, and are left out of
  alpha, duty-factor and speed statistics. Definitions: mjx_legs/claims.py, mjx_legs/metrics.py.
"""
