"""mjx_legs.analysis.stats against closed formulas, hand-computed examples, edge cases."""

import math

import numpy as np
import pytest
import scipy.stats

from mjx_legs.analysis import stats

Z = scipy.stats.norm.ppf(0.975)


def wilson(k, n, z=Z):
    """The Wilson score interval by its closed formula."""
    p = k / n
    mid = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z / (1 + z**2 / n) * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    return mid - half, mid + half


def median(x):
    return np.median(x, axis=1)


# --- proportion_ci ------------------------------------------------------------------------------


@pytest.mark.parametrize("k, n", [(8, 10), (5, 10), (1, 7), (31, 32)])
def test_wilson_interval_matches_the_closed_formula(k, n):
    assert stats.proportion_ci(k, n) == pytest.approx(wilson(k, n), abs=1e-12)


def test_wilson_interval_edges():
    # textbook values: 0/10 -> [0, 0.2775], 5/10 -> [0.2366, 0.7634]
    assert stats.proportion_ci(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert stats.proportion_ci(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = stats.proportion_ci(10, 10)  # all successes: not a zero-width interval
    assert hi == pytest.approx(1.0) and lo == pytest.approx(wilson(10, 10)[0])
    assert lo < 1.0
    assert all(math.isnan(x) for x in stats.proportion_ci(0, 0))
    lo90, hi90 = stats.proportion_ci(8, 10, confidence_level=0.9)
    assert (lo90, hi90) == pytest.approx(wilson(8, 10, scipy.stats.norm.ppf(0.95)))


# --- mean_ci ------------------------------------------------------------------------------------


def test_t_interval_matches_the_formula():
    x = np.array([0.12, 0.18, 0.2, 0.15, 0.22, 0.17, 0.19, 0.16])
    t975_7 = 2.364624  # Student t, 97.5 % quantile, 7 degrees of freedom (tables)
    half = t975_7 * x.std(ddof=1) / np.sqrt(x.size)
    m, lo, hi = stats.mean_ci(x)
    assert m == pytest.approx(x.mean())
    assert (lo, hi) == pytest.approx((x.mean() - half, x.mean() + half), rel=1e-6)
    # wider than the normal approximation by t / z
    assert (hi - m) / (Z * x.std(ddof=1) / np.sqrt(x.size)) == pytest.approx(t975_7 / Z)


def test_t_interval_edges():
    m, lo, hi = stats.mean_ci([1.0, 2.0, 3.0, np.nan, np.inf])  # non-finite values left out
    assert m == 2.0 and (lo, hi) == pytest.approx(
        (2 - 4.302653 / np.sqrt(3), 2 + 4.302653 / 3**0.5)
    )
    assert all(math.isnan(x) for x in stats.mean_ci([np.nan]))
    assert all(math.isnan(x) for x in stats.mean_ci([]))
    m, lo, hi = stats.mean_ci([4.0])
    assert m == 4.0 and math.isnan(lo) and math.isnan(hi)
    assert stats.mean_ci([0.5, 0.5, 0.5]) == (0.5, 0.5, 0.5)
    assert stats.mean_ci(np.ones((2, 3)))[0] == 1.0  # any shape, flattened


# --- bootstrap_ci -------------------------------------------------------------------------------


def test_bootstrap_is_reproducible_and_seeded():
    x = np.random.default_rng(3).exponential(size=25)
    a = stats.bootstrap_ci(median, x)
    assert stats.bootstrap_ci(median, x) == a
    assert stats.bootstrap_ci(median, x, seed=1) != a
    assert a[0] == np.median(x) and a[1] < a[0] < a[2]


@pytest.mark.parametrize("method", ["percentile", "BCa"])
def test_bootstrap_resamples_as_scipy_does_on_the_data(method):
    # the trial-index resampling is invisible: same interval as scipy on the raw sample
    x = np.random.default_rng(4).normal(size=30)
    ref = scipy.stats.bootstrap(
        (x,), np.mean, n_resamples=stats.N_RESAMPLES, method=method, rng=np.random.default_rng(0)
    )
    est, lo, hi = stats.bootstrap_ci(lambda a: a.mean(axis=1), x, method=method)
    assert est == pytest.approx(x.mean())
    ci = ref.confidence_interval
    assert (lo, hi) == pytest.approx((ci.low, ci.high), rel=1e-12)


def test_bootstrap_of_a_median_and_of_two_groups():
    est, lo, hi = stats.bootstrap_ci(median, np.arange(101.0))
    assert est == 50 and 40 < lo < 50 < hi < 60
    a, b = np.arange(10.0, 30.0), np.arange(20.0)
    est, lo, hi = stats.bootstrap_ci(lambda u, v: median(u) - median(v), a, b)
    assert est == 10.0 and lo < 10.0 < hi


def test_bootstrap_resamples_whole_trials():
    # each trial is a row (trial, leg); a statistic across legs sees whole rows
    rows = np.repeat(np.arange(12.0)[:, None], 3, axis=1)  # every leg equal within a trial
    spread = lambda a: np.max(np.ptp(a, axis=2), axis=1)  # noqa: E731
    assert stats.bootstrap_ci(spread, rows) == (0.0, 0.0, 0.0)


def test_bootstrap_degenerate_and_empty_samples():
    # identical trials: BCa is undefined, the percentile interval of the same resamples is used
    assert stats.bootstrap_ci(median, np.full(7, 2.0)) == (2.0, 2.0, 2.0)
    assert all(math.isnan(x) for x in stats.bootstrap_ci(median, np.zeros(0)))
    est, lo, hi = stats.bootstrap_ci(median, np.array([3.0]))
    assert est == 3.0 and math.isnan(lo) and math.isnan(hi)
    est, lo, hi = stats.bootstrap_ci(lambda u, v: median(u) - median(v), np.ones(5), np.zeros(0))
    assert math.isnan(est)


# --- time_to_event ------------------------------------------------------------------------------


def km_by_hand(times, censor):
    """(event times, S, Greenwood sum d / (n (n - d))) of a Kaplan-Meier estimate."""
    times, censor = np.asarray(times, float), np.broadcast_to(censor, np.shape(times))
    seen = np.isfinite(times)
    obs = np.where(seen, times, censor)
    out_t, out_s, out_g, s, g = [], [], [], 1.0, 0.0
    for t in np.unique(obs[seen]):
        at_risk = np.sum(obs >= t)
        d = np.sum(seen & (obs == t))
        s *= 1 - d / at_risk
        g += d / (at_risk * (at_risk - d)) if at_risk > d else np.inf
        out_t.append(t), out_s.append(s), out_g.append(g)
    return np.array(out_t), np.array(out_s), np.array(out_g)


def test_km_median_of_a_small_censored_example():
    # 7 trials: gaits at 1, 2, 4, 5 s; trial 3 observed for 3 s only, two never formed (6 s)
    times = [1.0, 2.0, np.inf, 4.0, 5.0, np.inf, np.inf]
    censor = [6.0, 6.0, 3.0, 6.0, 6.0, 6.0, 6.0]
    # S(1) = 6/7, S(2) = 5/7, (3: censored, 4 at risk) S(4) = 5/7 * 3/4 = 15/28 > 1/2,
    # S(5) = 15/28 * 2/3 = 5/14 < 1/2: the median is 5 s
    t, s, _ = km_by_hand(times, censor)
    assert s == pytest.approx([6 / 7, 5 / 7, 15 / 28, 5 / 14])
    km = stats.time_to_event(times, censor)
    assert km.median == 5.0 and km.n == 7 and km.formed == pytest.approx(4 / 7)
    # replacing "never" by the censoring time would give 4 s (trial 3 is not a 3 s failure)
    assert np.median(np.where(np.isfinite(times), times, censor)) == 4.0
    assert km.low <= km.median <= km.high


def test_km_median_ci_inverts_the_log_log_greenwood_band():
    rng = np.random.default_rng(5)
    times = np.round(rng.exponential(4.0, 40), 2)
    censor = np.round(rng.uniform(3.0, 12.0, 40), 2)
    times = np.where(times <= censor, times, np.inf)
    t, s, g = km_by_hand(times, censor)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = Z * np.sqrt(g) / np.log(s)  # band S^exp(+-w) on the log(-log S) scale
        lo_s, hi_s = s ** np.exp(-w), s ** np.exp(w)
    lo_s, hi_s = np.where(np.isfinite(lo_s), lo_s, s), np.where(np.isfinite(hi_s), hi_s, s)
    km = stats.time_to_event(times, censor)
    # S = 0.5 exactly (20 of 40 trials have formed a gait, no censoring yet) from the 19th
    # distinct gait time until the next one: the median is their midpoint
    i = np.flatnonzero(s <= 0.5)[0]
    assert s[i] == pytest.approx(0.5) and km.median == (t[i] + t[i + 1]) / 2
    assert km.low == t[np.flatnonzero(lo_s <= 0.5)[0]]
    hit = np.flatnonzero(hi_s < 0.5)
    assert km.high == (t[hit[0]] if hit.size else math.inf)
    assert km.low < km.median


@pytest.mark.parametrize("n", [7, 8])
def test_km_median_without_censoring_is_the_sample_median(n):
    x = np.random.default_rng(n).uniform(0, 10, n)
    km = stats.time_to_event(x, 20.0)
    assert km.median == pytest.approx(np.median(x)) and km.formed == 1.0
    assert km.low <= km.median <= km.high


def test_km_edges():
    km = stats.time_to_event(np.full(5, np.inf), 10.0)  # all censored: never
    assert (km.median, km.low, km.high, km.formed, km.n) == (math.inf,) * 3 + (0.0, 5)
    # exactly half formed: S stays at 0.5 to the end, the median is not reached
    km = stats.time_to_event([1.0, 2.0, np.inf, np.inf], 10.0)
    assert km.median == math.inf and km.low == 1.0 and km.formed == 0.5
    km = stats.time_to_event([2.0] * 4, 10.0)  # identical times: Greenwood's band collapses
    assert (km.median, km.low, km.high) == (2.0, 2.0, 2.0)
    km = stats.time_to_event([], 10.0)
    assert km.n == 0 and all(math.isnan(x) for x in (km.median, km.low, km.high, km.formed))
    # NaN counts as no event; an unknown (infinite) length as later than every event
    a = stats.time_to_event([1.0, 2.0, 3.0, np.nan], 10.0)
    assert a == stats.time_to_event([1.0, 2.0, 3.0, np.inf], np.inf)
    assert a.median == 2.5
    km = stats.time_to_event([0.0, 0.0, 1.0], 5.0)  # an event at 0 s (locked at once)
    assert km.median == 0.0


def test_welch_interval_matches_scipy():
    rng = np.random.default_rng(3)
    x, y = rng.normal(0.3, 0.1, 40), rng.normal(0.25, 0.2, 25)
    d, lo, hi = stats.mean_difference_ci(np.append(x, np.nan), y)  # NaN dropped
    want = scipy.stats.ttest_ind(x, y, equal_var=False).confidence_interval(0.95)
    assert d == pytest.approx(x.mean() - y.mean())
    assert (lo, hi) == pytest.approx((want.low, want.high), rel=1e-10)
    assert stats.mean_difference_ci([1.0, 1.0], [0.5, 0.5]) == (0.5, 0.5, 0.5)
    assert math.isnan(stats.mean_difference_ci([1.0], y)[1])
    assert all(math.isnan(v) for v in stats.mean_difference_ci([], y))


def test_newcombe_interval_of_the_published_example():
    """Newcombe (1998), Statistics in Medicine 17:873, Table II, example (a): 56/70 - 48/80,
    method 10: 0.0524 to 0.3339."""
    d, lo, hi = stats.proportion_difference_ci(56, 70, 48, 80)
    assert d == pytest.approx(0.2)
    assert (round(lo, 4), round(hi, 4)) == (0.0524, 0.3339)
    d, lo, hi = stats.proportion_difference_ci(10, 10, 0, 10)  # the edges stay inside [-1, 1]
    assert d == 1.0 and 0 < lo < 1 and hi == pytest.approx(1.0)
    assert all(math.isnan(v) for v in stats.proportion_difference_ci(1, 0, 1, 2))
