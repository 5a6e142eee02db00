"""Confidence intervals and censored medians for the study's per-trial results, on scipy.stats.

Every function takes plain arrays (one value per trial) and returns plain floats, so a caller
keeps the selection of trials (xarray) and the statistics apart. All intervals are two-sided at
``confidence_level`` (0.95 unless told otherwise). Missing data never raises: an interval that
cannot be computed is ``(nan, nan)``.

- :func:`proportion_ci`: Wilson score interval of a fraction (``scipy.stats.binomtest``).
- :func:`mean_ci`: Student t interval of a mean (``scipy.stats.t``).
- :func:`mean_difference_ci`, :func:`proportion_difference_ci`: intervals of the difference of
  two independent samples' means (Welch) and fractions (Newcombe's score interval).
- :func:`bootstrap_ci`: bootstrap interval of any statistic of one or more independent samples
  (``scipy.stats.bootstrap``; BCa, percentile where BCa is undefined; fixed seed).
- :func:`time_to_event`: Kaplan-Meier median of right-censored times (gait formation,
  re-adaptation) with its confidence interval, from ``scipy.stats.ecdf`` on
  ``scipy.stats.CensoredData`` and the pointwise band of the survival function.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable

import numpy as np
import scipy.stats

CONFIDENCE = 0.95  # two-sided confidence level of every interval
N_RESAMPLES = 2000  # bootstrap resamples
SEED = 0  # bootstrap seed: the same data give the same interval
BOOTSTRAP_METHOD = "BCa"
# The Kaplan-Meier band: Greenwood's variance on the log(-log S) scale, which keeps the band
# inside (0, 1) (the plain "linear" band is clipped there and collapses at small n).
KM_BAND = "log-log"
_HALF_TOL = 1e-9  # survival probabilities within this of 0.5 count as exactly 0.5


def proportion_ci(k: int, n: int, confidence_level: float = CONFIDENCE) -> tuple[float, float]:
    """(lo, hi): Wilson score interval of the fraction ``k / n`` (both in [0, 1]).

    ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``, without continuity
    correction. Unlike the normal approximation it does not collapse to a zero-width interval
    at k = 0 or k = n. ``n = 0``: ``(nan, nan)``.
    """
    k, n = int(k), int(n)
    if n == 0:
        return math.nan, math.nan
    ci = scipy.stats.binomtest(k, n).proportion_ci(confidence_level, method="wilson")
    return float(ci.low), float(ci.high)


def mean_ci(x, confidence_level: float = CONFIDENCE) -> tuple[float, float, float]:
    """(mean, lo, hi) of the finite values of ``x`` (any shape, flattened; same unit as x).

    Student t interval, mean -+ t(1 - (1 - level) / 2, n - 1) * sd / sqrt(n) with the sample
    sd (ddof = 1), through ``scipy.stats.t.interval``. No finite value: all NaN; one value:
    (mean, nan, nan); all values equal: the zero-width interval (mean, mean).
    """
    x = np.asarray(x, float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(x.mean())
    if x.size < 2:
        return mean, math.nan, math.nan
    sem = float(x.std(ddof=1)) / math.sqrt(x.size)
    if sem == 0.0:
        return mean, mean, mean
    lo, hi = scipy.stats.t.interval(confidence_level, x.size - 1, loc=mean, scale=sem)
    return mean, float(lo), float(hi)


def mean_difference_ci(x, y, confidence_level: float = CONFIDENCE) -> tuple[float, float, float]:
    """(mean(x) - mean(y), lo, hi) of two independent samples' finite values (same unit).

    Welch's interval: the difference -+ t(df) * sqrt(s_x^2 / n_x + s_y^2 / n_y), df by the
    Welch-Satterthwaite formula. Fewer than 2 finite values in either sample: (d, nan, nan);
    both samples constant: the zero-width interval (d, d).
    """
    x, y = (np.asarray(v, float).ravel() for v in (x, y))
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    if x.size == 0 or y.size == 0:
        return math.nan, math.nan, math.nan
    d = float(x.mean() - y.mean())
    if x.size < 2 or y.size < 2:
        return d, math.nan, math.nan
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    se = math.sqrt(vx + vy)
    if se == 0.0:
        return d, d, d
    df = (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1))
    half = float(scipy.stats.t.ppf(1 - (1 - confidence_level) / 2, df)) * se
    return d, d - half, d + half


def proportion_difference_ci(
    k1: int, n1: int, k2: int, n2: int, confidence_level: float = CONFIDENCE
) -> tuple[float, float, float]:
    """(k1/n1 - k2/n2, lo, hi): Newcombe's hybrid score interval of a difference of fractions.

    Built from the two Wilson intervals (:func:`proportion_ci`; Newcombe 1998, method 10), so,
    like them, it stays inside [-1, 1] and does not collapse at 0 or 1. Either n = 0: all NaN.
    """
    if int(n1) == 0 or int(n2) == 0:
        return math.nan, math.nan, math.nan
    p1, p2 = k1 / n1, k2 / n2
    (l1, u1), (l2, u2) = (
        proportion_ci(k1, n1, confidence_level),
        proportion_ci(k2, n2, confidence_level),
    )
    d = p1 - p2
    return d, d - math.hypot(p1 - l1, u2 - p2), d + math.hypot(u1 - p1, p2 - l2)


def bootstrap_ci(
    statistic: Callable[..., np.ndarray],
    *samples,
    confidence_level: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = SEED,
    method: str = BOOTSTRAP_METHOD,
) -> tuple[float, float, float]:
    """(estimate, lo, hi): ``statistic`` of the samples and its bootstrap interval.

    ``samples``: arrays (n_i, ...), the first axis indexing trials; each sample is resampled on
    its own (independent groups), whole trials at a time, so a statistic may combine the other
    axes of a trial (e.g. legs). ``statistic(*arrays)`` takes arrays (B, n_i, ...) with a
    leading batch axis and returns (B,).

    ``scipy.stats.bootstrap`` with ``n_resamples`` resamples drawn from
    ``numpy.random.default_rng(seed)``: the same data and seed give the same interval. Method
    BCa (bias-corrected and accelerated; scipy's default) unless told otherwise. BCa is
    undefined on degenerate data (e.g. every trial equal: the jackknife values do not vary and
    scipy returns NaN with a DegenerateDataWarning); then, and whenever a BCa end is not
    finite, the percentile interval of the same resamples (same seed) is returned instead,
    and the warnings of the BCa attempt are dropped. A sample with no trial: all NaN; with one
    trial: (estimate, nan, nan) (scipy needs two). A statistic that is not finite on some
    resample can make the interval NaN.
    """
    samples = [np.asarray(s, float) for s in samples]
    if any(len(s) == 0 for s in samples):
        return math.nan, math.nan, math.nan

    def on_indices(*index, axis=-1):
        # scipy resamples the trial indices (..., m_i); the statistic sees the trials
        batch = index[0].shape[:-1]
        picked = [s[i.reshape(-1, i.shape[-1])] for s, i in zip(samples, index, strict=True)]
        return np.asarray(statistic(*picked), float).reshape(batch)

    index = tuple(np.arange(len(s)) for s in samples)
    estimate = float(on_indices(*index))
    if any(len(s) < 2 for s in samples):
        return estimate, math.nan, math.nan

    def run(m):
        res = scipy.stats.bootstrap(
            index,
            on_indices,
            n_resamples=n_resamples,
            confidence_level=confidence_level,
            method=m,
            vectorized=True,
            rng=np.random.default_rng(seed),
        )
        return float(res.confidence_interval.low), float(res.confidence_interval.high)

    with warnings.catch_warnings():
        # BCa on degenerate data: scipy warns and returns NaN; handled below
        warnings.simplefilter("ignore", scipy.stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        lo, hi = run(method)
    if method.lower() == "bca" and not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = run("percentile")
    return estimate, lo, hi


@dataclasses.dataclass(frozen=True)
class TimeToEvent:
    """Kaplan-Meier summary of right-censored times (see :func:`time_to_event`).

    ``median``, ``low``, ``high``: [s] (the unit of the times) the median and its confidence
    interval; ``inf`` where the survival curve (or its band) never drops below 0.5 within the
    observed times ("not reached"); NaN without trials. ``formed``: fraction of the trials
    whose event was observed (k / n, uncensored); ``n``: trials.
    """

    median: float
    low: float
    high: float
    formed: float
    n: int


def _crossing(times: np.ndarray, surv: np.ndarray, strict: bool) -> float:
    """First time the step function ``surv`` (right-continuous, at ``times``) is <= 0.5
    (``strict``: < 0.5); inf if never."""
    below = surv < 0.5 - _HALF_TOL if strict else surv <= 0.5 + _HALF_TOL
    hit = np.flatnonzero(below)
    return float(times[hit[0]]) if hit.size else math.inf


def time_to_event(times, censor, confidence_level: float = CONFIDENCE) -> TimeToEvent:
    """Kaplan-Meier median of times to an event, right-censored where no event was seen.

    ``times``: (n,) [s] time of the event per trial; a non-finite value (``inf`` = "never",
    or NaN) means no event was observed. ``censor``: scalar or (n,) [s], how long each trial
    was observed (the trial's length, or the time left after an amputation): a trial without
    an event is right-censored there, i.e. known only to take longer than that. A non-finite
    censoring time (length unknown) counts as later than every event.

    The survival function S(t) (fraction of trials still without the event at t) comes from
    ``scipy.stats.ecdf(scipy.stats.CensoredData(uncensored=..., right=...))``. Median: the
    first time S drops to 0.5 or below, and where S stays exactly at 0.5 for a while, the
    midpoint of that stretch (so that without censoring this is ``numpy.median``); ``inf``
    when S never drops below 0.5 (half or more of the trials never formed an event within
    their observed time). The confidence interval inverts the pointwise band of S
    (``res.sf.confidence_interval``, Greenwood variance, ``KM_BAND`` transform): its ends are
    the first times the band's lower curve reaches 0.5 and its upper curve drops below 0.5
    (``inf`` if it never does). Where S is 0 or 1 Greenwood's variance is 0 and the band is S
    itself. No trial: all NaN.
    """
    times = np.asarray(times, float).ravel()
    censor = np.broadcast_to(np.asarray(censor, float), times.shape)
    n = times.size
    if n == 0:
        return TimeToEvent(math.nan, math.nan, math.nan, math.nan, 0)
    seen = np.isfinite(times)
    formed = float(seen.mean())
    if not seen.any():
        return TimeToEvent(math.inf, math.inf, math.inf, formed, n)
    right = censor[~seen]
    if not np.isfinite(right).all():  # only the order matters: later than every observation
        finite = np.concatenate([times[seen], right[np.isfinite(right)]])
        right = np.where(np.isfinite(right), right, finite.max() + 1.0)
    data = scipy.stats.CensoredData(uncensored=times[seen], right=right)
    sf = scipy.stats.ecdf(data).sf
    t, s = sf.quantiles, sf.probabilities
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # band undefined at S = 0 or 1
        band = sf.confidence_interval(confidence_level, method=KM_BAND)
    lo_s = np.where(np.isfinite(band.low.probabilities), band.low.probabilities, s)
    hi_s = np.where(np.isfinite(band.high.probabilities), band.high.probabilities, s)
    first, past = _crossing(t, s, strict=False), _crossing(t, s, strict=True)
    median = math.inf if math.isinf(past) else (first + past) / 2
    low = _crossing(t, lo_s, strict=False)
    high = _crossing(t, hi_s, strict=True)
    return TimeToEvent(median, low, high, formed, n)
