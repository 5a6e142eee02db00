"""The measurements behind the study's claims: which trials feed each claim part, what is
computed from them, and with which 95 % interval.

Each claim part of :data:`mjx_legs.analysis.claims.PARTS` names one function here,
``(n_legs, results of one robot) -> Measurement``; :func:`mjx_legs.analysis.claims.evaluate`
turns the measurement into a row of the claims table and applies the verdict rule.

Which trials feed which claim
-----------------------------
- intact: trials of the "intact" results with mode "adaptive" and no amputation; if there is no
  intact file, the "adaptive" group of the baselines (the ``source`` column says which).
- amputation: trials of the "amputation" results with mode "adaptive" and >= 1 disabled leg.
- baselines: the trials of each learner mode (``mode`` coordinate) of the "baselines" results.
- A trial that fell or diverged counts as "no gait formed" (gait times), "not walking" and
  "not locked"; it is left out of alpha, duty-factor and speed statistics (meaningless there).
- Speed is the walking speed, the velocity along the body's current heading
  (``walk_speed_end``, ``walk_speed_pre``); a results file of an older version, without it,
  gives its net speed along the initial heading instead (``speed_*``,
  :func:`mjx_legs.study.store.metric`), and the row's note says so.

Statistics (all two-sided 95 %, :mod:`mjx_legs.analysis.stats` on scipy.stats)
------------------------------------------------------------------------------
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
  left (``Measurement.never_at``).
- Differences of median gait-formed times between groups (5a, 5b): bootstrap as above of the
  times with "never" replaced by the horizon (one censoring time for all trials, so a median
  below it is the Kaplan-Meier median).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
import xarray as xr

from mjx_legs.analysis import stats, summary
from mjx_legs.analysis.summary import horizon
from mjx_legs.core import gaits, metrics
from mjx_legs.study import store

# [s] claim 3's two windows (alpha's drift between them) and claim 5c1's window (alpha's
# fluctuation within it): the steady-state window of the metrics.
DRIFT_WINDOW_S = metrics.STEADY_S
FLUCTUATION_WINDOW_S = metrics.STEADY_S


def expected_gaits(n_legs: int) -> tuple[str, ...]:
    """Gait classes of gaits.GAIT_CLASSES that claim 2 expects on ``n_legs`` legs.

    4: trot; 6: bipod; 8 and more: a metachronal wave in either direction, one wave of the
    body or a wave on each side (``gaits.WAVE_CLASSES``, docs/model.md §6; the direction is
    reported separately: the study's millipede waves run from the back to the front, which
    gaits calls "forward").
    """
    if n_legs == 4:
        return ("trot",)
    if n_legs == 6:
        return ("bipod",)
    return gaits.WAVE_CLASSES


@dataclasses.dataclass(frozen=True)
class Measurement:
    """One claim part measured on one robot: estimate, 95 % CI, trials, and where it came from.

    measured: False when there was nothing to measure (``note`` says why; the row shows no
    rule). never_at: a median time that is censored: values at or above it read "never".
    measure: another reading of the part's measurement than the claims table's (4e without an
    intact study), which replaces the table's description in the row.
    """

    value: float = math.nan
    ci: tuple[float, float] = (math.nan, math.nan)
    n: int = 0
    source: str = ""
    note: str = ""
    never_at: float | None = None
    measure: str | None = None
    measured: bool = True


def missing(reason: str) -> Measurement:
    """Nothing to measure, and why."""
    return Measurement(note=reason, measured=False)


def _fraction(hits, source: str, note: str = "") -> Measurement:
    """The fraction of true ``hits`` with its Wilson interval."""
    hits = np.asarray(hits, bool)
    n = int(hits.size)
    value = float(hits.mean()) if n else math.nan
    return Measurement(value, stats.proportion_ci(int(hits.sum()), n), n, source, note)


def _median_of(x):
    return np.median(x, axis=1)


def _bootstrap(statistic, *samples, n: int, source: str, note: str = "") -> Measurement:
    """``statistic`` of the samples with its bootstrap interval (stats.bootstrap_ci)."""
    est, lo, hi = stats.bootstrap_ci(statistic, *samples)
    return Measurement(est, (lo, hi), n, source, note)


def _median(x, source: str, note: str = "") -> Measurement:
    """The median of the finite values of ``x`` with its bootstrap interval."""
    x = _finite(x)
    return _bootstrap(_median_of, x, n=len(x), source=source, note=note)


def _median_difference(a, b, source: str, n: int) -> Measurement:
    return _bootstrap(lambda x, y: _median_of(x) - _median_of(y), a, b, n=n, source=source)


def _time(times, censor, never_at: float, source: str, note: str = "") -> Measurement:
    """A median time to an event: Kaplan-Meier median and CI of ``times`` (+inf = never)
    right-censored at ``censor``; "not reached" (inf) is stored and shown as ``never_at``."""
    km = stats.time_to_event(times, censor)
    value, lo, hi = np.minimum([km.median, km.low, km.high], never_at)
    return Measurement(value, (lo, hi), km.n, source, note, never_at=never_at)


def _finite(x) -> np.ndarray:
    x = np.asarray(x, float)
    return x[np.isfinite(x)]


def _censored(times: np.ndarray, censor) -> np.ndarray:
    """Times with "never" (inf, or NaN) replaced by the censoring time."""
    times = np.asarray(times, float)
    return np.where(np.isfinite(times), times, np.broadcast_to(censor, times.shape))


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
    """(amputated adaptive trials, where they come from) of one robot; (None, reason) if none."""
    ds = res.get("amputation")
    if ds is None:
        return None, "no amputation results"
    sel = _select(ds, _mode(ds, "adaptive") & _amputated(ds))
    if not sel.sizes["trial"]:
        return None, "no amputated adaptive trial in the amputation results"
    return sel, f"{ds.attrs.get('study_name', 'amputation')} (adaptive, amputated)"


def baseline_trials(res: Mapping[str, xr.Dataset], mode: str) -> xr.Dataset | None:
    """The baselines' intact trials of learner ``mode`` of one robot (None if none)."""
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


# --- Claim 1: a stable gait within a few walking steps ----------------------------------------


def gait_formed(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """1a: the fraction of intact trials in which a gait formed."""
    ds, src = intact_trials(res)
    if ds is None:
        return missing(src)
    return _fraction(np.isfinite(gait_times(ds)), src)


def gait_formed_time(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """1b: the median gait-formed time of the intact trials, censored at the horizon."""
    ds, src = intact_trials(res)
    if ds is None:
        return missing(src)
    h = horizon(ds)
    return _time(gait_times(ds), h, never_at=h, source=src)


# --- Claim 2: the animal gaits ----------------------------------------------------------------


def expected_gait(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """2: the fraction of intact trials that end (last 3 s) in the robot's animal gait."""
    ds, src = intact_trials(res)
    if ds is None:
        return missing(src)
    cls = np.asarray(ds.gait_class_end.values, int)
    names = np.array(gaits.GAIT_CLASSES)[cls]
    hits = np.isin(names, expected_gaits(n)) & ~_failed(ds)
    counts = {c: int(k) for c, k in zip(*np.unique(names, return_counts=True), strict=True)}
    note = "classes: " + ", ".join(
        f"{c} {k}" for c, k in sorted(counts.items(), key=lambda x: -x[1])
    )
    return _fraction(hits, src, note)


# --- Claim 3: alpha converges per leg to a narrow range ---------------------------------------


def _max_cv(a):
    """(B, n, L) -> (B,) max over legs of std / mean across trials."""
    mean = a.mean(axis=1)
    return np.max(a.std(axis=1, ddof=1) / np.where(mean > 0, mean, np.nan), axis=-1)


def alpha_spread(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """3a: the largest per-leg coefficient of variation of converged alpha across trials."""
    ds, src = intact_trials(res)
    if ds is None:
        return missing(src)
    alpha = ds.alpha_end.values[~_failed(ds)]
    alpha = alpha[np.isfinite(alpha).all(axis=1)]
    if len(alpha) < 2:
        return missing("fewer than 2 intact trials")
    cv_legs = alpha.std(axis=0, ddof=1) / alpha.mean(axis=0)
    note = "per leg: " + " ".join(
        f"{leg}:{c:.2f}" for leg, c in zip(ds.leg.values, cv_legs, strict=True)
    )
    return _bootstrap(_max_cv, alpha, n=len(alpha), source=src, note=note)


def alpha_settled(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """3b: the median drift of alpha between the last two windows of the saved series."""
    ds, src = intact_trials(res)
    if ds is None:
        return missing(src)
    drift = _finite(alpha_drift(ds))
    if not drift.size:
        return missing("no saved alpha series (or trials < 6 s)")
    return _median(drift, src + ", saved series")


# --- Claim 4: after an amputation -------------------------------------------------------------


def intact_alpha_change(ds: xr.Dataset) -> np.ndarray:
    """(n,) per intact trial that did not fail: mean over legs of alpha_end / alpha_cut - 1,
    the change between the windows an amputated trial of its group calls "pre" and "end"."""
    ok = ~_failed(ds)
    a, b = ds.alpha_cut.values, ds.alpha_end.values
    change = np.nanmean(b / np.where(a > 0, a, np.nan) - 1.0, axis=1)
    return _finite(change[ok])


def remaining_alpha_change(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """4a: how much more the remaining legs' alpha rises than an intact robot's over the same
    windows: the median relative change of the remaining legs' alpha (last 3 s over the 3 s
    before the amputation, minus 1) minus the intact trials' median relative change between
    the same windows (``alpha_cut`` to ``alpha_end``), with its bootstrap interval.

    alpha is still rising at the amputation time (REPORT.md §9), so the amputated trials' change
    alone reads the ongoing convergence as well; without intact results that carry
    ``alpha_cut`` (files of an older version), the part is not measured.
    """
    ds, src = amputation_trials(res)
    if ds is None:
        return missing(src)
    intact, isrc = intact_trials(res)
    if intact is None or "alpha_cut" not in intact:
        why = isrc if intact is None else f"{isrc}: no alpha_cut (a file of an older version)"
        return missing(f"needs intact trials at the same windows; {why}")
    amputated = _finite(remaining_change(ds, "alpha_pre", "alpha_end", True))
    ref = intact_alpha_change(intact)
    m = _median_difference(amputated, ref, f"{src} vs {isrc}", min(len(amputated), len(ref)))
    note = (
        f"remaining legs {np.median(amputated):+.1%}, intact legs {np.median(ref):+.1%} over "
        "the same windows"
    )
    return dataclasses.replace(m, note=note)


def remaining_duty_change(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """4b: the remaining legs' duty factor, last 3 s minus the 3 s before the amputation."""
    ds, src = amputation_trials(res)
    if ds is None:
        return missing(src)
    return _median(remaining_change(ds, "duty_pre", "duty_end", False), src)


def readapt_time(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """4c: the median re-adaptation time, censored at the time left after the amputation.

    A new gait "emerges" at once (0 s) when the remaining legs were locked before the
    amputation and stay locked: gait_formed_time does not ask for a change of pattern; the
    note counts those trials.
    """
    ds, src = amputation_trials(res)
    if ds is None:
        return missing(src)
    left = horizon(ds) - ds.amputation_time.values
    at_once = float(np.mean(ds.readapt_time.values == 0.0))
    note = f"{at_once:.0%} locked from the amputation on (0 s)"
    return _time(readapt_times(ds), left, float(np.max(left)), src, note)


def _older(*datasets: xr.Dataset | None) -> str:
    """The notes of results files of an older version among ``datasets`` ('' if none)."""
    notes = dict.fromkeys(store.older_version_note(d) for d in datasets if d is not None)
    return "; ".join(x for x in notes if x)


def walking_speed(ds: xr.Dataset, window: str = "end") -> np.ndarray:
    """(n,) [m/s] walking speed (along the body's heading) of the trials of ``ds`` over the
    window "pre" or "end"; a file of an older version gives its net speed (store.metric)."""
    return np.asarray(store.metric(ds, f"walk_speed_{window}").values, float)


def walking_after_amputation(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """4d: the fraction of amputated trials walking forward (summary.walking: walking speed
    along the body's heading above summary.WALKING_MIN_SPEED)."""
    ds, src = amputation_trials(res)
    if ds is None:
        return missing(src)
    return _fraction(np.asarray(summary.walking(ds).values, bool), src, _older(ds))


def speed_change(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """4e: median walking speed (along the body's heading) after the amputation minus the
    intact trials' median; without an intact study, the median paired change of the same
    trials from the 3 s before it."""
    ds, src = amputation_trials(res)
    if ds is None:
        return missing(src)
    intact, isrc = intact_trials(res)
    if intact is not None:
        amp_speed = _finite(walking_speed(ds)[~_failed(ds)])
        ref = _finite(walking_speed(intact)[~_failed(intact)])
        n_pairs = min(len(amp_speed), len(ref))
        m = _median_difference(amp_speed, ref, f"{src} vs {isrc}", n_pairs)
        return dataclasses.replace(m, note=_older(ds, intact))
    ok = ~_failed(ds)
    diff = _finite(walking_speed(ds, "end")[ok] - walking_speed(ds, "pre")[ok])
    note = "; ".join(x for x in ("no intact results: paired with walk_speed_pre", _older(ds)) if x)
    paired = _median(diff, src, note=note)
    return dataclasses.replace(paired, measure="median paired walking speed change (end - before)")


# --- Claim 5: the baselines -------------------------------------------------------------------

NO_BASELINES = "no baselines results (or group)"


def _baselines_source(res: Mapping[str, xr.Dataset]) -> str:
    return res["baselines"].attrs.get("study_name", "baselines") if "baselines" in res else ""


def _gait_time_difference(res: Mapping[str, xr.Dataset], first: str, second: str) -> Measurement:
    """Median gait-formed time of baseline mode ``first`` minus that of ``second``, "never"
    censored at the horizon."""
    x, y = baseline_trials(res, first), baseline_trials(res, second)
    if x is None or y is None:
        return missing(NO_BASELINES)
    tx, ty = _censored(gait_times(x), horizon(x)), _censored(gait_times(y), horizon(y))
    n = min(x.sizes["trial"], y.sizes["trial"])
    return _median_difference(tx, ty, _baselines_source(res), n)


def adaptive_minus_fixed(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """5a: median gait-formed time, adaptive minus fixed alpha."""
    return _gait_time_difference(res, "adaptive", "fixed")


def slow_minus_adaptive(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """5b: median gait-formed time, slow-only minus adaptive."""
    return _gait_time_difference(res, "slow_only", "adaptive")


def fluctuation_ratio(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """5c1: alpha's within-trial fluctuation over the last 3 s, fast-only over adaptive
    (ratio of medians, saved series)."""
    fast, adaptive = baseline_trials(res, "fast_only"), baseline_trials(res, "adaptive")
    if fast is None or adaptive is None:
        return missing(NO_BASELINES)
    fx, ax = _finite(alpha_fluctuation(fast)), _finite(alpha_fluctuation(adaptive))
    if not (fx.size and ax.size):
        return missing("no saved alpha series")
    return _bootstrap(
        lambda a, b: _median_of(a) / _median_of(b),
        fx,
        ax,
        n=min(fx.size, ax.size),
        source=_baselines_source(res) + ", saved series",
    )


def locked_difference(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """5c2: the fraction of trials locked over the last 3 s, fast-only minus adaptive."""
    fast, adaptive = baseline_trials(res, "fast_only"), baseline_trials(res, "adaptive")
    if fast is None or adaptive is None:
        return missing(NO_BASELINES)
    lf, la = locked_at_end(fast).astype(float), locked_at_end(adaptive).astype(float)
    return _bootstrap(
        lambda a, b: a.mean(axis=1) - b.mean(axis=1),
        lf,
        la,
        n=min(lf.size, la.size),
        source=_baselines_source(res),
        note=f"fast-only {lf.mean():.0%}, adaptive {la.mean():.0%}",
    )


# --- Claim 6: no feedback, no coordination ----------------------------------------------------


def in_phase(n: int, res: Mapping[str, xr.Dataset]) -> Measurement:
    """6: the fraction of no-feedback (alpha = 0) trials that end classified in_phase."""
    ds = baseline_trials(res, "none")
    if ds is None:
        return missing("no baselines results (or 'none' group)")
    hits = (np.asarray(ds.gait_class_end.values) == gaits.GAIT_CLASSES.index("in_phase")) & (
        ~_failed(ds)
    )
    formed = np.isfinite(ds.gait_time.values).mean()
    return _fraction(hits, ds.attrs.get("study_name", "baselines"), f"gait formed in {formed:.0%}")
