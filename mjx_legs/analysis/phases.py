"""What the legs of a robot do against their neighbours: relative phases from a results file.

Reads a results Dataset (:func:`mjx_legs.study.store.load`) and gives, per trial, the relative
phase of each leg against its ipsilateral neighbours and its contralateral partner; their
distribution over trials; the ipsilateral lag along the body, per side; whether the lag holds in
time (successive windows of the saved series after the gait formed); and the trials
reclassified by the current :func:`mjx_legs.core.gaits.classify_gait` beside the classes the
file stores. docs/model.md §6 defines the metachronal wave these numbers are read against.

Conventions (those of :mod:`mjx_legs.core.metrics`): advancing phase ``theta = -atan2(o2, o1)``
[rad]; ``rel_phase[i, j]`` = circular mean of ``theta_i - theta_j`` (> 0: leg j lags leg i);
legs ``[L1..Lk, R1..Rk]``, 1 = front. Here:

- neighbour lag of pair (n, n + 1) on a side = ``theta_behind - theta_front`` [rad] (> 0: each
  leg steps after the leg behind it, a wave running to the front, "forward"), the ``lag`` of
  :func:`mjx_legs.core.gaits.side_waves`;
- contralateral offset of segment n = ``theta_Rn - theta_Ln`` [rad] (the ``c`` of the wave
  template: right = left + c);
- angles are wrapped to (-pi, pi]; summaries of angles are circular: the centre is the
  circular mean, quartiles are those of the deviations from it, wrapped, added back.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from mjx_legs.core import gaits, metrics

SIDES = ("L", "R")
# Relative phase windows of the saved series: 2 cycles at the study's 1.4 Hz, the locking
# window of the gait-formed rule (docs/model.md §6).
TIME_WINDOW_S = metrics.LOCK_CYCLES * metrics.CYCLE_S
# A saved trial's pattern has settled at the first window from which every later window's
# neighbour lags and contralateral offsets stay within this of the last full window's [ours:
# an eighth of the band between in phase and antiphase, as MIN_WAVE_LAG].
SETTLE_TOL = np.pi / 8
# Trials classified per compiled batch in ``reclassify`` (the wave fit holds a (grid, L, L)
# array per trial).
RECLASSIFY_BATCH = 32


def wrap(x):
    """Angles [rad] wrapped to (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(x, float)))


def circular_quartiles(x, axis: int | None = None) -> np.ndarray:
    """(25 %, 50 %, 75 %) of angles x [rad] along ``axis`` (None: all), NaN ignored: the
    quartiles of the deviations from their circular mean, wrapped, plus that mean.

    Returns (3, *rest) [rad], wrapped; NaN where nothing is finite.
    """
    x = np.asarray(x, float)
    if axis is None:
        x, axis = x.ravel(), 0
    ok = np.isfinite(x)
    centre = np.angle(np.sum(np.where(ok, np.exp(1j * np.nan_to_num(x)), 0), axis, keepdims=True))
    dev = np.where(ok, wrap(x - centre), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices give NaN
        q = np.nanpercentile(dev, [25, 50, 75], axis=axis)
    return wrap(q + np.squeeze(centre, axis))


def percentiles(x, q=(25, 50, 75)) -> np.ndarray:
    """np.nanpercentile of the finite values of x; NaN (no warning) where there are none."""
    x = np.ravel(np.asarray(x, float))
    x = x[np.isfinite(x)]
    return np.percentile(x, q) if x.size else np.full(len(q), np.nan)


# --- Per trial: neighbours and partners ---------------------------------------------------------


def neighbour_and_partner(rel: np.ndarray, strength: np.ndarray) -> dict[str, np.ndarray]:
    """Neighbour lags and contralateral offsets of relative phase matrices.

    rel, strength: (..., L, L) [rad], [0, 1]. Returns
      lag, lag_strength: (..., 2, k - 1) [rad], [0, 1]: side (L, R) x neighbour pair (segment
        n and n + 1, front first), lag = theta_behind - theta_front;
      contra, contra_strength: (..., k): theta_Rn - theta_Ln per segment.
    """
    rel, strength = np.asarray(rel), np.asarray(strength)
    n_legs = rel.shape[-1]
    k = n_legs // 2
    front, behind = gaits.neighbour_pairs(n_legs)
    seg = np.arange(k)
    return {
        "lag": rel[..., behind, front],
        "lag_strength": strength[..., behind, front],
        "contra": rel[..., k + seg, seg],
        "contra_strength": strength[..., k + seg, seg],
    }


def active_legs(ds: xr.Dataset, window: str = "end") -> np.ndarray:
    """(trial, leg) bool: the legs the ``window`` ("pre" or "end") was classified on: all
    before an amputation; after it, the legs not disabled."""
    n, n_legs = ds.sizes["trial"], ds.sizes["leg"]
    if window == "pre" or "disabled" not in ds.coords:
        return np.ones((n, n_legs), bool)
    disabled = np.asarray(ds["disabled"].values) > 0.5
    return ~disabled


def phase_table(ds: xr.Dataset, window: str = "end") -> xr.Dataset:
    """Per trial: the neighbour lags and contralateral offsets of the ``window``'s relative
    phase matrix (``rel_phase_<window>``, ``rel_strength_<window>``).

    Returns a Dataset on trial x side (L, R) x pair ("L1-L2", ... per side: index n = segments
    n + 1 and n + 2) and trial x segment (1..k): lag, lag_strength, contra, contra_strength
    [rad / 0..1] (``neighbour_and_partner``); pairs or segments with an inactive leg are NaN.
    """
    rel = np.asarray(ds[f"rel_phase_{window}"].values, float)
    strength = np.asarray(ds[f"rel_strength_{window}"].values, float)
    parts = neighbour_and_partner(rel, strength)
    active = active_legs(ds, window)
    n_legs = rel.shape[-1]
    k = n_legs // 2
    front, behind = gaits.neighbour_pairs(n_legs)
    ok_pair = active[:, front] & active[:, behind]
    ok_seg = active[:, :k] & active[:, k:]
    for name in ("lag", "lag_strength"):
        parts[name] = np.where(ok_pair, parts[name], np.nan)
    for name in ("contra", "contra_strength"):
        parts[name] = np.where(ok_seg, parts[name], np.nan)
    pair = [f"{n + 1}-{n + 2}" for n in range(k - 1)]
    return xr.Dataset(
        {
            "lag": (("trial", "side", "pair"), parts["lag"], {"units": "rad"}),
            "lag_strength": (("trial", "side", "pair"), parts["lag_strength"]),
            "contra": (("trial", "segment"), parts["contra"], {"units": "rad"}),
            "contra_strength": (("trial", "segment"), parts["contra_strength"]),
        },
        coords={
            "trial": ds["trial"].values,
            "side": list(SIDES),
            "pair": pair,
            "segment": np.arange(1, k + 1),
        },
    )


def along_body(table: xr.Dataset) -> xr.Dataset:
    """The neighbour lag along the body, per side, and how constant it is.

    table: ``phase_table``. Returns
      q25, median, q75: (side, pair) [rad] circular quartiles of the lag over trials;
      side_lag: (trial, side) [rad] circular mean of the side's neighbour lags;
      spread: (trial, side) [rad] largest |lag_p - side_lag| along the side (0: one lag);
      trend: (trial, side) [rad per pair] least-squares slope of lag_p - side_lag against the
        pair's position, front to hind (> 0: the lag grows toward the hind legs).
    """
    lag = table["lag"].values  # (trial, side, pair)
    z = np.where(np.isfinite(lag), np.exp(1j * np.nan_to_num(lag)), 0)
    side_lag = np.angle(z.sum(-1))
    side_lag = np.where(np.isfinite(lag).any(-1), side_lag, np.nan)
    dev = wrap(lag - side_lag[..., None])
    dev[~np.isfinite(lag)] = np.nan
    ok = np.isfinite(dev)
    # least squares of dev on position, over each side's finite pairs
    pos = np.where(ok, np.arange(lag.shape[-1], dtype=float), 0.0)
    n = ok.sum(-1)
    pc = np.where(ok, pos - pos.sum(-1, keepdims=True) / np.maximum(n, 1)[..., None], 0.0)
    denom = (pc**2).sum(-1)
    trend = np.where(
        denom > 0, (pc * np.nan_to_num(dev)).sum(-1) / np.where(denom > 0, denom, 1), np.nan
    )
    spread = np.where(n > 0, np.abs(np.nan_to_num(dev)).max(-1), np.nan)
    q = circular_quartiles(lag, axis=0)  # (3, side, pair)
    return xr.Dataset(
        {
            "q25": (("side", "pair"), q[0]),
            "median": (("side", "pair"), q[1]),
            "q75": (("side", "pair"), q[2]),
            "side_lag": (("trial", "side"), side_lag),
            "spread": (("trial", "side"), spread),
            "trend": (("trial", "side"), trend),
        },
        coords={
            "trial": table["trial"].values,
            "side": table["side"].values,
            "pair": table["pair"].values,
        },
    )


SIDE_PATTERNS = ("forward", "backward", "pair_in_phase", "reversal", "alternating", "irregular")


def side_patterns(ds: xr.Dataset, window: str = "end") -> np.ndarray:
    """(trial, 2) what each side (L, R) does in ``window``, by the rules of
    :func:`mjx_legs.core.gaits.side_waves` (docs/model.md §6), the first that applies:
    "forward" / "backward": a metachronal wave (direction != 0, score > MIN_GAIT_SCORE);
    "pair_in_phase": some neighbour pair within MIN_WAVE_LAG of 0; "reversal": neighbour
    pairs with readable orders of both signs; "alternating": the side's lag within
    MIN_WAVE_LAG of pi; "irregular": one direction, but the lags disagree (score <= 0.7);
    "" for a side without an active neighbour pair.
    """
    rel = jnp.asarray(ds[f"rel_phase_{window}"].values, jnp.float32)
    strength = jnp.asarray(ds[f"rel_strength_{window}"].values, jnp.float32)
    active = active_legs(ds, window)
    n_legs = int(rel.shape[-1])
    score, fit, direction = jax.vmap(lambda r, s, a: gaits.side_waves(r, s, n_legs, a))(
        rel, strength, jnp.asarray(active)
    )
    score, fit, direction = (np.asarray(x) for x in (score, fit, direction))
    front, behind = gaits.neighbour_pairs(n_legs)
    lag = -np.asarray(rel)[:, front, behind]
    ok = active[:, front] & active[:, behind]
    lo = gaits.MIN_WAVE_LAG
    readable = ok & (np.abs(lag) >= lo) & (np.abs(lag) <= np.pi - lo)
    out = np.full(score.shape, "irregular", dtype=object)
    out[np.abs(fit) > np.pi - lo] = "alternating"
    out[(readable & (lag > 0)).any(-1) & (readable & (lag < 0)).any(-1)] = "reversal"
    out[(ok & (np.abs(lag) < lo)).any(-1)] = "pair_in_phase"
    wave = (direction != 0) & (score > gaits.MIN_GAIT_SCORE)
    out[wave] = np.where(direction[wave] > 0, "forward", "backward")
    out[~ok.any(-1)] = ""
    return out.astype(str)


# --- In time: the saved series ----------------------------------------------------------------


def lag_in_time(ds: xr.Dataset, window_s: float = TIME_WINDOW_S) -> xr.Dataset:
    """The neighbour lags and contralateral offsets of the saved series in successive windows.

    From each saved trial's CPG outputs ``o`` (series, time, leg, neuron): the advancing phase
    (``metrics.advancing_phase``; records with |o| < ``metrics.MIN_AMP`` or an inactive leg
    do not count), then, in non-overlapping windows of ``window_s`` [s] from the trial's
    gait-formed time (``gait_time``; the first record if it is not finite: such windows are
    flagged ``formed`` False) to its last record, the circular mean of each neighbour pair's
    lag and each segment's offset.

    Returns a Dataset on series x window (x side x pair, x segment): t_start [s], formed
    (bool), lag, lag_strength, contra, contra_strength (NaN where a window has no valid record);
    per series x side x pair: lag_drift [rad] (last window's lag minus the first's, wrapped)
    and lag_wander [rad] (largest |window lag - circular mean over the windows|); per series:
    settled_time [s], the start of the first window from which every later full window's lags
    and offsets lie within SETTLE_TOL of the last full window's (NaN: no full window).
    """
    o = np.asarray(ds["o"].values, float)  # (S, T, L, 2)
    t = np.asarray(ds["time"].values, float)
    series = np.asarray(ds["series"].values)
    n_s, n_t, n_legs = o.shape[:3]
    k = n_legs // 2
    dt = float(t[1] - t[0]) if n_t > 1 else 1.0
    per = max(1, int(round(window_s / dt)))
    theta = np.asarray(metrics.advancing_phase(jnp.asarray(o)), float)
    valid = np.asarray(metrics.cpg_amplitude(jnp.asarray(o))) >= metrics.MIN_AMP
    if "active" in ds:
        valid &= np.asarray(ds["active"].values, bool)
    gait_time = np.asarray(ds["gait_time"].sel(trial=series).values, float)
    front, behind = gaits.neighbour_pairs(n_legs)
    seg = np.arange(k)
    first_rec = np.searchsorted(t, np.where(np.isfinite(gait_time), gait_time, t[0]) - dt / 2)
    n_win = max(1, (n_t - int(first_rec.min())) // per)

    def pair_means(a, b):
        """(S, W, ...) circular mean and strength of theta_a - theta_b per window."""
        ok = valid[:, :, a] & valid[:, :, b]
        z = np.where(ok, np.exp(1j * (theta[:, :, a] - theta[:, :, b])), 0)
        out_z = np.zeros((n_s, n_win, *a.shape), complex)
        out_n = np.zeros((n_s, n_win, *a.shape))
        for s in range(n_s):
            for w in range(n_win):
                lo = first_rec[s] + w * per
                hi = lo + per
                if hi > n_t:
                    continue
                out_z[s, w] = z[s, lo:hi].sum(0)
                out_n[s, w] = ok[s, lo:hi].sum(0)
        mean = np.where(out_n > 0, out_z / np.maximum(out_n, 1), np.nan)
        return np.angle(mean), np.abs(mean)

    lag, lag_s = pair_means(behind, front)
    contra, contra_s = pair_means(k + seg, seg)
    t_start = np.full((n_s, n_win), np.nan)
    for s in range(n_s):
        for w in range(n_win):
            lo = first_rec[s] + w * per
            if lo + per <= n_t:
                t_start[s, w] = t[lo]
    lag = np.where(np.isfinite(t_start)[..., None, None], lag, np.nan)
    z = np.where(np.isfinite(lag), np.exp(1j * np.nan_to_num(lag)), 0)
    centre = np.angle(z.sum(1, keepdims=True))
    wander = np.abs(wrap(lag - centre))
    wander[~np.isfinite(lag)] = np.nan
    wander = np.where(
        np.isfinite(wander).any(1), np.nanmax(np.nan_to_num(wander, nan=-1.0), 1), np.nan
    )
    drift = np.full((n_s, 2, k - 1), np.nan)
    for s in range(n_s):
        good = np.flatnonzero(np.isfinite(t_start[s]))
        if good.size >= 2:
            drift[s] = wrap(lag[s, good[-1]] - lag[s, good[0]])
    settled = np.full(n_s, np.nan)
    for s in range(n_s):
        good = np.flatnonzero(np.isfinite(t_start[s]))
        if good.size == 0:
            continue
        both = np.concatenate([lag[s].reshape(n_win, -1), contra[s]], axis=1)[good]
        off = np.nanmax(np.abs(wrap(both - both[-1])), axis=1) > SETTLE_TOL  # (windows,)
        later = np.flatnonzero(off)
        settled[s] = t_start[s, good[later[-1] + 1 if later.size else 0]]
    pair = [f"{n + 1}-{n + 2}" for n in range(k - 1)]
    return xr.Dataset(
        {
            "t_start": (("series", "window"), t_start, {"units": "s"}),
            "settled_time": (("series",), settled, {"units": "s"}),
            "formed": (("series",), np.isfinite(gait_time)),
            "lag": (("series", "window", "side", "pair"), lag, {"units": "rad"}),
            "lag_strength": (("series", "window", "side", "pair"), lag_s),
            "contra": (("series", "window", "segment"), contra, {"units": "rad"}),
            "contra_strength": (("series", "window", "segment"), contra_s),
            "lag_drift": (("series", "side", "pair"), drift, {"units": "rad"}),
            "lag_wander": (("series", "side", "pair"), wander, {"units": "rad"}),
        },
        coords={
            "series": series,
            "window": np.arange(n_win),
            "side": list(SIDES),
            "pair": pair,
            "segment": np.arange(1, k + 1),
        },
    )


# --- Classes: stored and reclassified ---------------------------------------------------------


def stored_classes(ds: xr.Dataset, window: str = "end") -> np.ndarray:
    """(trial,) the class names stored in the file for ``window``, read with the file's own
    names (the variable's ``flag_meanings``, else the file's ``gait_classes``, else the
    current ``gaits.GAIT_CLASSES``)."""
    var = ds[f"gait_class_{window}"]
    names = var.attrs.get("flag_meanings") or ds.attrs.get("gait_classes")
    names = str(names).split() if names else list(gaits.GAIT_CLASSES)
    return np.asarray(names)[np.asarray(var.values, int)]


def reclassify(ds: xr.Dataset, window: str = "end") -> dict[str, np.ndarray]:
    """The stored relative phase matrices of ``window`` classified by the current
    :func:`mjx_legs.core.gaits.classify_gait` (jit, mapped over trials in batches).

    Returns class (trial,) names, score (trial,), wave_lag (trial,) [rad], side_lags
    (trial, 2) [rad].
    """
    rel = jnp.asarray(ds[f"rel_phase_{window}"].values, jnp.float32)
    strength = jnp.asarray(ds[f"rel_strength_{window}"].values, jnp.float32)
    active = jnp.asarray(active_legs(ds, window))
    n_legs = int(rel.shape[-1])

    @jax.jit
    def run(rel, strength, active):
        def one(x):
            rel, strength, active = x
            return gaits.classify_gait(rel, strength, n_legs, active)

        return jax.lax.map(one, (rel, strength, active), batch_size=RECLASSIFY_BATCH)

    c = run(rel, strength, active)
    return {
        "class": np.asarray(gaits.GAIT_CLASSES)[np.asarray(c.class_id)],
        "score": np.asarray(c.score),
        "wave_lag": np.asarray(c.wave_lag),
        "side_lags": np.asarray(c.side_lags),
    }


def with_current_classes(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` with its stored gait classes (``gait_class_pre``/``_end``, ``gait_score_*``,
    ``wave_lag_*``) replaced by the current classifier's (:func:`reclassify`) and the current
    class names; a note in the attributes says so."""
    out = ds.copy()
    for window in ("pre", "end"):
        c = reclassify(ds, window)
        ids = np.array([gaits.GAIT_CLASSES.index(str(x)) for x in c["class"]], np.int32)
        out[f"gait_class_{window}"] = (("trial",), ids, ds[f"gait_class_{window}"].attrs)
        out[f"gait_class_{window}"].attrs["flag_meanings"] = " ".join(gaits.GAIT_CLASSES)
        out[f"gait_class_{window}"].attrs["flag_values"] = np.arange(len(gaits.GAIT_CLASSES))
        out[f"gait_score_{window}"] = (("trial",), c["score"])
        out[f"wave_lag_{window}"] = (("trial",), c["wave_lag"])
    out.attrs["gait_classes"] = " ".join(gaits.GAIT_CLASSES)
    out.attrs["reclassified"] = "gait classes recomputed from the stored phase matrices"
    return out


def fractions(names) -> dict[str, float]:
    """Class name -> fraction of trials, largest first."""
    names, counts = np.unique(np.asarray(names), return_counts=True)
    order = np.argsort(-counts, kind="stable")
    return {str(names[i]): float(counts[i] / counts.sum()) for i in order}


# --- Summary per robot ------------------------------------------------------------------------


def _quartiles_deg(x) -> list[float]:
    return [round(float(v), 1) for v in np.degrees(circular_quartiles(np.ravel(x)))]


def _band_fractions(lag) -> dict[str, float]:
    """Fractions of finite neighbour lags in the forward band, backward band, near 0 and near
    pi (the bands of docs/model.md §6)."""
    lag = np.ravel(lag)
    lag = lag[np.isfinite(lag)]
    a, lo = np.abs(lag), gaits.MIN_WAVE_LAG
    if lag.size == 0:
        return {}
    return {
        "forward": float(np.mean((lag >= lo) & (lag <= np.pi - lo))),
        "backward": float(np.mean((-lag >= lo) & (-lag <= np.pi - lo))),
        "near_0": float(np.mean(a < lo)),
        "near_pi": float(np.mean(a > np.pi - lo)),
    }


def summary(ds: xr.Dataset, window: str = "end") -> dict:
    """The numbers of one robot's results, for a table: angles in degrees, [q25, median, q75].

    Keys: n_legs, trials, ipsi_lag (pooled over pairs and sides), ipsi_lag_by_side, lag_bands
    (``_band_fractions``), side_patterns (fractions of trial-sides, ``side_patterns``),
    contra, contra_abs_median, along_body (per side, per pair),
    side_spread, side_trend (deg per pair), side_lag_difference (|left - right| side lags),
    in_time (series, windows, quartiles of lag_wander, |lag_drift|, gait_time and
    settled_time of ``lag_in_time``), classes_stored,
    classes_reclassified, transitions (stored -> reclassified counts).
    """
    table = phase_table(ds, window)
    along = along_body(table)
    out = {"n_legs": int(ds.sizes["leg"]), "trials": int(ds.sizes["trial"])}
    out["ipsi_lag"] = _quartiles_deg(table["lag"].values)
    out["ipsi_lag_by_side"] = {s: _quartiles_deg(table["lag"].sel(side=s).values) for s in SIDES}
    out["lag_bands"] = _band_fractions(table["lag"].values)
    sides = side_patterns(ds, window)
    out["side_patterns"] = {
        k: round(float(np.mean(sides == k)), 3) for k in SIDE_PATTERNS if np.any(sides == k)
    }
    out["ipsi_strength_median"] = round(float(np.nanmedian(table["lag_strength"].values)), 3)
    out["contra"] = _quartiles_deg(table["contra"].values)
    out["contra_abs_median"] = round(float(np.degrees(np.nanmedian(np.abs(table["contra"])))), 1)
    out["along_body"] = {
        s: {
            p: [
                round(float(np.degrees(along[q].sel(side=s, pair=p))), 1)
                for q in ("q25", "median", "q75")
            ]
            for p in along["pair"].values
        }
        for s in SIDES
    }

    def pct(x):
        return [round(float(v), 1) for v in np.degrees(percentiles(x))]

    out["side_spread"] = pct(along["spread"].values)
    out["side_trend"] = pct(along["trend"].values)
    out["side_lag_difference"] = pct(
        np.abs(wrap(along["side_lag"].sel(side="L") - along["side_lag"].sel(side="R")))
    )
    if "o" in ds and ds.sizes.get("series", 0) > 0:
        tm = lag_in_time(ds)
        out["in_time"] = {
            "series": int(tm.sizes["series"]),
            "windows_median": float(np.median(np.isfinite(tm["t_start"]).sum("window"))),
            "window_s": round(TIME_WINDOW_S, 3),
            "lag_wander": pct(tm["lag_wander"].values),
            "lag_drift_abs": pct(np.abs(tm["lag_drift"].values)),
            "gait_time": [round(float(v), 1) for v in percentiles(ds["gait_time"].values)],
            "settled_time": [round(float(v), 1) for v in percentiles(tm["settled_time"].values)],
        }
    old = stored_classes(ds, window)
    new = reclassify(ds, window)["class"]
    out["classes_stored"] = {k: round(v, 3) for k, v in fractions(old).items()}
    out["classes_reclassified"] = {k: round(v, 3) for k, v in fractions(new).items()}
    pairs, counts = np.unique(
        np.char.add(np.char.add(old.astype(str), " -> "), new), return_counts=True
    )
    out["transitions"] = {str(p): int(c) for p, c in zip(pairs, counts, strict=True)}
    return out
