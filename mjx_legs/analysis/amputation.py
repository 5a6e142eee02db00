"""The remaining legs around an amputation, from the saved time series of amputated trials.

:func:`around_amputation` puts the saved series of every amputated trial on one time axis
relative to its amputation and derives, record by record, how the legs that remain lock, how far
their phase pattern moved from the one before the amputation, and how their alpha changed: the
data of the report's re-adaptation figure (:func:`mjx_legs.presentation.figures.readapt_figure`).
The locking index is the numpy twin of :func:`mjx_legs.core.metrics.windowed_phase_coherence`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import xarray as xr

from mjx_legs.core import metrics


@dataclasses.dataclass
class AroundAmputation:
    """The saved series of amputated trials on one time axis relative to the amputation.

    Per trial (rows) and record (columns), over the legs that remain after the amputation:
    ``lock``: the weakest pairwise locking index (trailing 2-cycle window, docs/model.md §6);
    ``locked``: the locking rule's per-record condition (every pair >= metrics.LOCK_THRESHOLD
    and some pair more than metrics.MIN_SPREAD from in phase); ``pattern_change`` [deg]: mean
    over pairs of the change of their relative phase from the 3 s before the amputation
    (``rel_phase_pre``); ``alpha_change`` [1]: the legs' mean of alpha (one-cycle moving mean)
    over their converged alpha before the amputation (``alpha_pre``), minus 1.
    """

    t: np.ndarray  # (T,) [s] time since the amputation
    lock: np.ndarray  # (k, T)
    locked: np.ndarray  # (k, T) bool
    pattern_change: np.ndarray  # (k, T) [deg]
    alpha_change: np.ndarray  # (k, T) [1]
    trials: list[int]


def _pair_coherence(theta: np.ndarray, valid: np.ndarray, window: int) -> np.ndarray:
    """(T, L) phases -> (T, L, L) trailing-window mean of exp(i(theta_i - theta_j)) (numpy
    twin of metrics.windowed_phase_coherence: invalid records count 0, divided by window)."""
    z = np.where(valid, np.exp(1j * theta), 0.0)
    csum = np.cumsum(z[:, :, None] * np.conj(z)[:, None, :], axis=0)
    lagged = np.concatenate([np.zeros((window,) + csum.shape[1:], csum.dtype), csum[:-window]])
    return (csum - lagged[: len(csum)]) / window


def _row_nanmean(x: np.ndarray) -> np.ndarray:
    """(T, L) -> (T,) mean over the finite entries of each row (NaN where none)."""
    finite = np.isfinite(x)
    count = finite.sum(axis=1)
    total = np.where(finite, x, 0.0).sum(axis=1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _moving_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving mean over n records along axis 0 (shorter at the ends)."""
    kernel = np.ones(n)
    num = np.apply_along_axis(lambda c: np.convolve(c, kernel, "same"), 0, x)
    return num / np.convolve(np.ones(len(x)), kernel, "same")[:, None]


def around_amputation(ds: xr.Dataset | None) -> AroundAmputation | None:
    """:class:`AroundAmputation` of the amputated trials of ``ds`` (claims.amputation_trials)
    that have saved series and neither fell nor diverged; None if there are none."""
    if ds is None or "o" not in ds or ds.sizes.get("series", 0) == 0:
        return None
    ok = ds.trial.values[~(ds.fell.values | ds.diverged.values)]
    trials = [int(x) for x in ds.series.values if x in ok]
    t = ds.time.values
    if not trials or len(t) < 2:
        return None
    dt = float(t[1] - t[0])
    window = metrics.window_records(dt)
    cycle = max(1, round(metrics.CYCLE_S / dt))
    t_amp = {k: float(ds.amputation_time.sel(trial=k)) for k in trials}
    before = min(t_amp[k] - t[0] for k in trials)
    after = min(t[-1] - t_amp[k] for k in trials)
    grid = np.arange(-min(before, after), after + dt / 2, dt)
    out = {"lock": [], "locked": [], "pattern_change": [], "alpha_change": []}
    kept = []
    for k in trials:
        row, s = ds.sel(trial=k), ds.sel(series=k)
        keep = ~np.asarray(row.disabled.values, bool)
        if keep.sum() < 2:
            continue
        o = s.o.values[:, keep]
        theta = -np.arctan2(o[..., 1], o[..., 0])
        valid = np.hypot(o[..., 0], o[..., 1]) >= metrics.MIN_AMP
        coh = _pair_coherence(theta, valid, window)
        i, j = np.triu_indices(int(keep.sum()), 1)
        c = coh[:, i, j]  # (T, pairs)
        ref = row.rel_phase_pre.values[np.ix_(keep, keep)][i, j]
        a_pre = row.alpha_pre.values[keep]
        alpha = _moving_mean(s.alpha.values[:, keep].astype(float), cycle)
        alpha[: cycle // 2] = alpha[len(alpha) - cycle // 2 :] = np.nan  # partial windows
        alpha = np.where(a_pre > 0, alpha / np.where(a_pre > 0, a_pre, 1.0) - 1.0, np.nan)
        series = {
            "lock": np.abs(c).min(axis=1),
            "locked": (
                (np.abs(c) >= metrics.LOCK_THRESHOLD).all(axis=1)
                & (np.abs(np.angle(c)) > metrics.MIN_SPREAD).any(axis=1)
            ).astype(float),
            "pattern_change": np.degrees(np.abs(np.angle(c * np.exp(-1j * ref)))).mean(axis=1),
            "alpha_change": _row_nanmean(alpha),
        }
        for key, v in series.items():
            out[key].append(np.interp(grid, t - t_amp[k], v))
        kept.append(k)
    if not kept:
        return None
    arrays = {key: np.array(v) for key, v in out.items()}
    arrays["locked"] = arrays["locked"] >= 0.5
    return AroundAmputation(t=grid, trials=kept, **arrays)
