"""Where alpha settles, and why it rises: alpha and its error term window by window.

The dual-rate learner integrates the error ``e = |F' - F|`` (docs/model.md §1.4); at a steady
error its alpha goes to ``mean(e) * (Bs / (1 - As) + Bf / (1 - Af))`` with the slow time
constant ``1 / (1 - As)`` ticks (125 ticks, 4.6 s). So alpha keeps rising exactly as long as the
error it integrates keeps rising. This module follows both over consecutive windows of saved
time series (:mod:`mjx_legs.study.store`: ``alpha``, ``error``, ``expected`` (G), ``contact``,
``load``, ``f_pred``), with the error split between stance (foot on the ground) and swing
(foot in the air), and reads when alpha settles:

- by the claims' own reading (claim 3b, :data:`mjx_legs.analysis.claims.ALPHA_DRIFT_MAX`): the
  end of the first window from which the relative change of the mean alpha between consecutive
  windows stays below that bound;
- and more strictly: the end of the first window from which alpha stays within SETTLED_BAND of
  its value in the trial's last window.

Functions take Datasets of one robot; trials that fell or diverged are left out.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

WINDOW_S = 3.0  # [s] the metrics' steady-state window
SETTLED_BAND = 0.05  # within 5 % of the last window's alpha


def steady_gain(ds: xr.Dataset) -> np.ndarray:
    """(S,) per saved trial: Bs / (1 - As) + Bf / (1 - Af), the learner's steady alpha per unit
    of mean error, from each trial's rates (coordinates a_slow, a_fast, b_slow, b_fast)."""
    trial = ds.series.values
    r = {k: ds[k].sel(trial=trial).values for k in ("a_slow", "a_fast", "b_slow", "b_fast")}
    return r["b_slow"] / (1 - r["a_slow"]) + r["b_fast"] / (1 - r["a_fast"])


def _ok_series(ds: xr.Dataset) -> xr.Dataset:
    failed = ds.fell.values | ds.diverged.values
    ok = ds.trial.values[~failed]
    return ds.isel(series=np.flatnonzero(np.isin(ds.series.values, ok)))


def windows(ds: xr.Dataset, window_s: float = WINDOW_S) -> dict[str, np.ndarray]:
    """Per saved trial (S) and consecutive window (W) of ``window_s`` [s], means over legs and
    records: ``t_end`` (W,) [s]; (S, W): ``alpha``, ``error``, ``steady`` (the steady alpha of
    that window's mean error, :func:`steady_gain`), ``error_stance`` and ``error_swing`` (the
    error while the foot is on the ground / in the air), ``expected_swing`` (G, the forward
    model's "stance", while the foot is in the air), ``duty``, ``load_stance`` (the error's load
    signal F on the ground) and ``f_pred_stance`` (F' on the ground)."""
    s = _ok_series(ds)
    t = s.time.values
    dt = float(t[1] - t[0])
    w = max(2, int(round(window_s / dt)))
    n_w = len(t) // w
    cut = lambda x: x[:, : n_w * w].reshape(x.shape[0], n_w, w, *x.shape[2:])  # noqa: E731
    on = cut(s.contact.values)
    err = cut(s.error.values)
    out = {"t_end": t[w - 1 : n_w * w : w]}

    def mean(x, mask=None):  # over records and legs of each window
        if mask is None:
            return x.mean(axis=(2, 3))
        return np.where(mask, x, 0).sum(axis=(2, 3)) / np.maximum(mask.sum(axis=(2, 3)), 1)

    out["alpha"] = mean(cut(s.alpha.values))
    out["error"] = mean(err)
    out["steady"] = out["error"] * steady_gain(s)[:, None]
    out["error_stance"] = mean(err, on)
    out["error_swing"] = mean(err, ~on)
    out["expected_swing"] = mean(cut(s.expected.values), ~on)
    out["duty"] = mean(on.astype(float))
    out["load_stance"] = mean(cut(s["load"].values), on)
    out["f_pred_stance"] = mean(cut(s.f_pred.values), on)
    return out


def _first_from_which(ok: np.ndarray, t_end: np.ndarray) -> np.ndarray:
    """(S,) [s] the first t_end from which ``ok`` (S, W) holds to the end (+inf: never)."""
    # from the last window backwards: ok holds from k on
    tail = np.flip(np.logical_and.accumulate(np.flip(ok, 1), axis=1), 1)
    first = np.argmax(tail, axis=1)
    return np.where(tail.any(axis=1), t_end[first], np.inf)


def settle_times(
    alpha: np.ndarray, t_end: np.ndarray, drift_max: float, band: float = SETTLED_BAND
) -> dict[str, np.ndarray]:
    """When alpha (S, W) settles, per trial [s]: ``drift`` (claim 3b's reading: consecutive
    windows' relative change stays < ``drift_max``) and ``band`` (alpha stays within ``band``
    of its last window's value). +inf if it never does before the end."""
    rel = np.abs(np.diff(alpha, axis=1)) / np.where(alpha[:, 1:] > 0, alpha[:, 1:], np.nan)
    drift_ok = np.concatenate([np.zeros((alpha.shape[0], 1), bool), rel < drift_max], axis=1)
    last = alpha[:, -1:]
    band_ok = np.abs(alpha - last) <= band * np.where(last > 0, last, np.nan)
    return {"drift": _first_from_which(drift_ok, t_end), "band": _first_from_which(band_ok, t_end)}


def at_times(w: dict[str, np.ndarray], times, names) -> list[dict]:
    """Rows of the medians and quartiles over trials of ``names`` in the windows ending nearest
    each of ``times`` [s]."""
    rows = []
    for t in times:
        k = int(np.argmin(np.abs(w["t_end"] - t)))
        row = {"t_end": float(w["t_end"][k])}
        for name in names:
            q = np.percentile(w[name][:, k], [25, 50, 75])
            row[name], row[f"{name}_q1"], row[f"{name}_q3"] = float(q[1]), float(q[0]), float(q[2])
        rows.append(row)
    return rows
