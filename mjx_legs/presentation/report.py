"""The reproduction report: find stored results, draw every figure, tabulate the claims.

``mjx-legs report RESULTS_DIR [--out DIR]`` (default DIR: RESULTS_DIR/report) writes one PNG per
figure, ``claims.md`` (:mod:`mjx_legs.claims`), ``sensitivity.csv`` when a sensitivity study is
present, and ``report.md``: an index with the run metadata (device, versions, trials, wall time
where the files record it), the per-group summary tables, the claims and the figures. Missing
studies only remove the figures that need them; ``report.md`` lists what was skipped and why.
Each verdict comes with plain sentences (:func:`explain`, also in ``claims.json`` as the claim
rows' ``explanation``): what was measured, the numbers, and why a verdict that rests on an edge
of a rule (a re-adaptation time of 0 s, a gait formed at once, too few trials) came out so.

Finding the files (:func:`find_results`): every ``*.nc`` in RESULTS_DIR is classified by its
``study_name`` attribute when that is one of KINDS ("intact", "amputation", "baselines",
"sensitivity"); otherwise by the study JSON stored in the file: a name starting with
"sensitivity", or groups named like grid points (``<plane>-intact-...``), make a sensitivity
study; several learner modes make a baselines study; adaptive groups only make an amputation
study if some group amputates, else an intact one. Per kind and robot the file named after the
kind wins, then the one with the most trials; the others are listed as ignored.

Figure functions take ``results = {n_legs: {kind: Dataset}}`` (see :func:`load_results`) and
return a matplotlib Figure, or raise :class:`Skip` with the reason when their data is missing;
the notebook ``notebooks/analysis.py`` calls the same functions.

Sensitivity studies (``sweeps/sensitivity.py``): a group named ``<plane>-<condition>-...`` is
one grid point; the plane's axes are the trial parameters (PARAMETERS) that vary between its
groups, read from the trial coordinates, so the report needs no knowledge of the grid.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import pathlib
import re
from collections.abc import Callable, Mapping

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from mjx_legs.analysis import claims, stats, summary
from mjx_legs.core import metrics
from mjx_legs.presentation import plots
from mjx_legs.study import patterns, schema, store
from mjx_legs.study import spec as st

KINDS = ("intact", "amputation", "baselines", "sensitivity")
BASELINE_MODES = ("adaptive", "fixed", "slow_only", "fast_only", "none")
MODE_LABELS = {
    "adaptive": "adaptive",
    "fixed": "fixed alpha",
    "slow_only": "slow only",
    "fast_only": "fast only",
    "none": "no feedback",
}
DPI = 110
PANEL_W, PANEL_H = 5.5, 3.0  # [inch] one panel

Results = Mapping[int, Mapping[str, xr.Dataset]]


# A sensitivity grid point's group name: <plane>-<condition>-... (sweeps/sensitivity.py).
SENSITIVITY_GROUP = re.compile(r"^[A-Za-z0-9_.]+-(intact|amputation)(-|$)")


class Skip(Exception):
    """A figure cannot be drawn from these results; the message says why."""


# --- Finding and loading results --------------------------------------------------------------


@dataclasses.dataclass
class Found:
    """Results files by kind and robot, and what happened to every other file."""

    files: dict[str, dict[int, pathlib.Path]]
    notes: list[str]

    def kinds(self) -> list[str]:
        return [k for k in KINDS if self.files.get(k)]


def classify(attrs: Mapping) -> tuple[str | None, bool]:
    """(kind, by name) of a results file from its attributes; kind None: not a study of ours."""
    name = str(attrs.get("study_name", ""))
    if name in KINDS:
        return name, True
    if name.startswith("sensitivity"):
        return "sensitivity", False
    try:
        groups = json.loads(attrs["study"])["group"]
    except (KeyError, TypeError, ValueError):
        return None, False
    if any(SENSITIVITY_GROUP.match(str(g.get("name", ""))) for g in groups):
        return "sensitivity", False
    modes = {g.get("mode", "adaptive") for g in groups}
    if len(modes) > 1:
        return "baselines", False
    if modes == {"adaptive"}:
        amputates = any(patterns.amputates(g.get("amputation", "none")) for g in groups)
        return ("amputation" if amputates else "intact"), False
    return None, False


def find_results(results_dir: str | pathlib.Path) -> Found:
    """Classify every ``*.nc`` of ``results_dir`` (module docstring) and choose one per kind and
    robot."""
    root = pathlib.Path(results_dir)
    notes, candidates = [], {}
    if not root.is_dir():
        return Found({}, [f"{root}: no such directory"])
    for path in sorted(root.glob("*.nc")):
        try:
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                attrs, n_trials = dict(ds.attrs), ds.sizes.get("trial", 0)
                n_legs = int(attrs.get("n_legs", ds.sizes.get("leg", 0)))
        except (OSError, ValueError) as e:
            notes.append(f"{path.name}: unreadable ({e})")
            continue
        kind, by_name = classify(attrs)
        if kind is None:
            notes.append(
                f"{path.name}: not a study of a known kind (study_name {attrs.get('study_name')!r})"
            )
            continue
        candidates.setdefault((kind, n_legs), []).append((not by_name, -n_trials, path))
    files: dict[str, dict[int, pathlib.Path]] = {}
    for (kind, n), items in sorted(candidates.items()):
        items.sort()
        chosen = items[0][2]
        files.setdefault(kind, {})[n] = chosen
        how = "by its name" if not items[0][0] else "by its groups"
        notes.append(f"{chosen.name}: {kind}, {n} legs ({how})")
        for _, _, other in items[1:]:
            notes.append(f"{other.name}: ignored, {chosen.name} is the {kind} study of {n} legs")
    return Found(files, notes)


def load_results(found: Found) -> dict[int, dict[str, xr.Dataset]]:
    """{n_legs: {kind: Dataset}} of the chosen files, read into memory."""
    out: dict[int, dict[str, xr.Dataset]] = {}
    for kind, by_robot in found.files.items():
        for n, path in by_robot.items():
            out.setdefault(n, {})[kind] = store.load(path, lazy=False)
    return dict(sorted(out.items()))


def load(results_dir: str | pathlib.Path) -> tuple[dict[int, dict[str, xr.Dataset]], Found]:
    """``find_results`` then ``load_results``: (results, found)."""
    found = find_results(results_dir)
    return load_results(found), found


# --- Helpers ----------------------------------------------------------------------------------


def _robots_with(results: Results, *kinds: str) -> list[int]:
    return [n for n in sorted(results) if any(k in results[n] for k in kinds)]


def _grid(n_rows: int, n_cols: int, sharex=False):
    fig, axes = plt.subplots(
        n_rows,
        n_cols,
        figsize=(PANEL_W * n_cols, PANEL_H * n_rows),
        squeeze=False,
        constrained_layout=True,
        sharex=sharex,
    )
    return fig, axes


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def _leg_names(ds: xr.Dataset) -> list[str]:
    return [str(x) for x in ds.leg.values]


@dataclasses.dataclass
class Series:
    """The saved time series of one trial, as numpy arrays (shapes as in store.SERIES_DIMS)."""

    trial: int
    t: np.ndarray  # (T,) [s]
    alpha: np.ndarray  # (T, L)
    contact: np.ndarray  # (T, L) bool
    active: np.ndarray  # (T, L) bool
    theta: np.ndarray  # (T, L) [rad] advancing phase -atan2(o2, o1)
    names: list[str]
    amputation_time: float | None  # [s] None without an amputation
    pattern: str


def first_series(ds: xr.Dataset | None, amputated: bool) -> Series | None:
    """The first saved adaptive trial of ``ds`` with (or without) an amputation."""
    if ds is None or "alpha" not in ds or ds.sizes.get("series", 0) == 0:
        return None
    for trial in ds.series.values:
        row = ds.sel(trial=trial)
        if str(row["mode"].values) != "adaptive" or bool(row.n_amputated > 0) != amputated:
            continue
        s = ds.sel(series=trial)
        o = s.o.values
        return Series(
            trial=int(trial),
            t=ds.time.values,
            alpha=s.alpha.values,
            contact=s.contact.values.astype(bool),
            active=s.active.values.astype(bool),
            # disabled legs' frozen phases are not drawn (NaN) once they are amputated
            theta=np.where(s.active.values, -np.arctan2(o[..., 1], o[..., 0]), np.nan),
            names=_leg_names(ds),
            amputation_time=float(row.amputation_time) if amputated else None,
            pattern=str(row.pattern.values),
        )
    return None


def _series_pair(results: Results, n: int) -> tuple[Series | None, Series | None]:
    res = results[n]
    intact = first_series(res.get("intact"), False) or first_series(res.get("baselines"), False)
    return intact, first_series(res.get("amputation"), True)


def _lost_text(pattern: str) -> str:
    """An amputation pattern for a title: the legs' names, or their number when many."""
    legs = [x for x in pattern.split(",") if x]
    return ",".join(legs) if len(legs) <= 3 else f"{len(legs)} legs"


def _series_title(n: int, s: Series, label: str) -> str:
    extra = (
        f", {_lost_text(s.pattern)} lost at {s.amputation_time:g} s" if s.amputation_time else ""
    )
    return f"{n} legs, {label} (trial {s.trial}{extra})"


def _series_figure(results: Results, draw: Callable, what: str, columns) -> plt.Figure:
    """One row per robot with saved series; one column per (label, amputated, window)."""
    robots = [n for n in sorted(results) if any(_series_pair(results, n))]
    if not robots:
        raise Skip(f"no saved time series of adaptive trials (needed for the {what})")
    fig, axes = _grid(len(robots), len(columns))
    for r, n in enumerate(robots):
        intact, amputated = _series_pair(results, n)
        for c, (label, use_amputated, window) in enumerate(columns):
            s = amputated if use_amputated else intact
            ax = axes[r, c]
            if s is None:
                _empty(
                    ax, f"{n} legs: no saved {'amputation' if use_amputated else 'intact'} trial"
                )
                continue
            draw(ax, s, window(s) if window else None)
            ax.set_title(_series_title(n, s, label), fontsize="medium")
    return fig


# --- Figures of single trials (reusing mjx_legs.plots) ----------------------------------------


def alpha_figure(results: Results) -> plt.Figure:
    """alpha per leg over time, intact (left) and with an amputation (right), one row per robot."""

    def draw(ax, s, _):
        plots.plot_alpha(ax, s.t, s.alpha, s.names, s.amputation_time, s.active)

    return _series_figure(
        results, draw, "alpha figure", [("intact", False, None), ("amputation", True, None)]
    )


def gait_diagram_figure(results: Results) -> plt.Figure:
    """Stance (black) / swing (white) per leg: intact, last 4 s; amputated, around the
    amputation and last 4 s (disabled legs grey)."""

    def draw(ax, s, window):
        plots.plot_gait_diagram(ax, s.t, s.contact, s.names, s.active, window, s.amputation_time)

    last = lambda s: (s.t[-1] - 4.0, s.t[-1])  # noqa: E731
    around = lambda s: (s.amputation_time - 2.0, s.amputation_time + 4.0)  # noqa: E731
    return _series_figure(
        results,
        draw,
        "stance/swing diagrams",
        [
            ("intact, last 4 s", False, last),
            ("around the amputation", True, around),
            ("amputated, last 4 s", True, last),
        ],
    )


def relative_phase_figure(results: Results) -> plt.Figure:
    """Phase of every leg relative to the first active leg over time, intact and amputated."""

    def draw(ax, s, _):
        ref = int(np.flatnonzero(s.active[-1])[0]) if s.active[-1].any() else 0
        plots.plot_relative_phase(ax, s.t, s.theta, s.names, ref, s.amputation_time)

    return _series_figure(
        results,
        draw,
        "relative-phase figure",
        [("intact", False, None), ("amputation", True, None)],
    )


# --- Distributions over trials ----------------------------------------------------------------


def _boxes(ax, data: list[np.ndarray], positions, color, label, width=0.35):
    data = [d[np.isfinite(d)] for d in data]
    keep = [i for i, d in enumerate(data) if d.size]
    if not keep:
        return
    bp = ax.boxplot(
        [data[i] for i in keep],
        positions=[positions[i] for i in keep],
        widths=width,
        patch_artist=True,
        manage_ticks=False,
        flierprops={"markersize": 2},
    )
    for patch in bp["boxes"]:
        patch.set_facecolor(color)
        patch.set_alpha(0.6)
    bp["boxes"][0].set_label(label)


def _outside_legend(ax, **kw) -> None:
    """The axes' legend to the right of its data area (never over the data)."""
    ax.legend(
        loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize="x-small", **kw
    )


def _panels(robots: list[int], n_cols: int = 2):
    cols = min(n_cols, len(robots))
    rows = math.ceil(len(robots) / cols)
    fig, axes = _grid(rows, cols)
    flat = axes.ravel()
    for ax in flat[len(robots) :]:
        ax.set_visible(False)
    return fig, flat


def _robots_with_trials(results: Results) -> list[int]:
    """Robots with adaptive intact trials (intact or baselines study) or amputated trials."""
    return [
        n
        for n in sorted(results)
        if claims.intact_trials(results[n])[0] is not None
        or claims.amputation_trials(results[n])[0] is not None
    ]


def alpha_distribution_figure(results: Results) -> plt.Figure:
    """Converged alpha per leg (last 3 s) over trials: intact vs. the remaining legs after an
    amputation, one panel per robot."""
    robots = _robots_with_trials(results)
    if not robots:
        raise Skip("no intact or amputation results")
    fig, axes = _panels(robots)
    for ax, n in zip(axes, robots, strict=False):
        intact, _ = claims.intact_trials(results[n])
        amp, _ = claims.amputation_trials(results[n])
        names = _leg_names(intact if intact is not None else amp)
        x = np.arange(len(names))
        if intact is not None:
            a = intact.alpha_end.values[~(intact.fell.values | intact.diverged.values)]
            _boxes(ax, list(a.T), x - 0.2, "tab:blue", f"intact ({len(a)} trials)")
        if amp is not None:
            ok = ~(amp.fell.values | amp.diverged.values)
            a = np.where(amp.disabled.values, np.nan, amp.alpha_end.values)[ok]
            _boxes(
                ax, list(a.T), x + 0.2, "tab:orange", f"after amputation, remaining legs ({len(a)})"
            )
        many = len(names) > plots.LEGEND_MAX_LEGS
        ax.set_xticks(x, names, fontsize="x-small" if many else None, rotation=90 if many else 0)
        ax.set_xlabel("leg")
        ax.set_ylabel("converged alpha, last 3 s [1]")
        ax.set_title(f"{n} legs")
        _outside_legend(ax)
    return fig


def speed_figure(results: Results) -> plt.Figure:
    """Forward speed over trials: intact, amputated before and after the amputation, and by
    number of legs lost; one panel per robot."""
    robots = _robots_with_trials(results)
    if not robots:
        raise Skip("no intact or amputation results")
    fig, axes = _panels(robots)
    for ax, n in zip(axes, robots, strict=False):
        intact, _ = claims.intact_trials(results[n])
        amp, _ = claims.amputation_trials(results[n])
        data, labels = [], []
        if intact is not None:
            ok = ~(intact.fell.values | intact.diverged.values)
            data.append(intact.speed_end.values[ok])
            labels.append("intact")
        if amp is not None:
            ok = ~(amp.fell.values | amp.diverged.values)
            data.append(amp.speed_pre.values[ok])
            labels.append("before\namp.")
            lost = amp.n_amputated.values[ok]
            for k in np.unique(lost):
                data.append(amp.speed_end.values[ok][lost == k])
                labels.append(f"{k} lost")
        x = np.arange(len(data))
        _boxes(ax, data, x, "tab:green", "trials (not fallen)", width=0.6)
        ax.axhline(claims.WALKING_MIN_SPEED, color="k", ls=":", lw=1, label="walking threshold")
        ax.axhline(0.0, color="0.6", lw=0.8)
        counts = [f"{lab}\n({np.isfinite(d).sum()})" for lab, d in zip(labels, data, strict=True)]
        ax.set_xticks(x, counts, fontsize="x-small" if len(data) > 6 else "small")
        ax.set_xlabel("condition (trials)")
        ax.set_ylabel("forward speed, last 3 s [m/s]")
        ax.set_title(f"{n} legs")
        _outside_legend(ax)
    return fig


def _ecdf(ax, times: np.ndarray, horizon: float, label: str, **kw) -> None:
    """Fraction of trials with a finite time <= t (a step curve up to ``horizon``)."""
    times = np.asarray(times, float)
    finite = np.sort(times[np.isfinite(times)])
    n = max(len(times), 1)
    x = np.concatenate([[0.0], finite, [horizon]])
    y = np.concatenate([[0.0], np.arange(1, len(finite) + 1) / n, [len(finite) / n]])
    ax.step(x, y, where="post", label=f"{label} ({len(finite)}/{len(times)})", **kw)


def gait_time_figure(results: Results) -> plt.Figure:
    """Fraction of trials with a gait formed by time t: adaptive vs fixed alpha vs slow-only vs
    fast-only vs no feedback (baselines), and the intact study; one panel per robot."""
    robots = [
        n
        for n in sorted(results)
        if "baselines" in results[n] or claims.intact_trials(results[n])[0] is not None
    ]
    if not robots:
        raise Skip("no baselines or intact results")
    fig, axes = _panels(robots)
    for ax, n in zip(axes, robots, strict=False):
        res = results[n]
        h = math.nan
        for mode in BASELINE_MODES:
            ds = claims.baseline_trials(res, mode)
            if ds is not None:
                h = claims.horizon(ds)
                t = np.where(ds.fell.values | ds.diverged.values, np.inf, ds.gait_time.values)
                _ecdf(ax, t, h, MODE_LABELS[mode])
        if "intact" in res:
            ds, _ = claims.intact_trials(res)
            if ds is not None:
                h = claims.horizon(ds)
                t = np.where(ds.fell.values | ds.diverged.values, np.inf, ds.gait_time.values)
                _ecdf(ax, t, h, "intact study", color="k", ls="--")
        ax.axvline(claims.FEW_STEPS_S, color="0.5", ls=":", lw=1)
        # a little room left of 0: trials formed at once step up on the axis, visibly
        ax.set_xlim(-0.02 * h if np.isfinite(h) else 0, h if np.isfinite(h) else None)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("time since start [s] (dotted: 5 CPG cycles)")
        ax.set_ylabel("fraction of trials with a gait formed")
        ax.set_title(f"{n} legs")
        _outside_legend(ax)
    return fig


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


def _median_band(ax, t, x, color, label) -> None:
    """Median over trials (rows of x) with the interquartile range shaded."""
    if not np.isfinite(x).any():
        return
    q1, q2, q3 = np.full((3, x.shape[1]), np.nan)
    cols = np.isfinite(x).any(axis=0)  # records with no trial (trimmed ends) stay blank
    q1[cols], q2[cols], q3[cols] = np.nanpercentile(x[:, cols], [25, 50, 75], axis=0)
    ax.fill_between(t, q1, q3, color=color, alpha=0.25, lw=0, label=f"{label}, IQR")
    ax.plot(t, q2, color=color, lw=1.2, label=f"{label}, median")


def _strip(ax, times: np.ndarray, lost: np.ndarray, left: float) -> None:
    """Re-adaptation time per trial (a dot each) by legs lost; never at the top."""
    rng = np.random.default_rng(0)
    never_y = 1.08 * left
    for k in np.unique(lost):
        y = times[lost == k]
        y = np.where(np.isfinite(y), y, never_y)
        x = k + rng.uniform(-0.2, 0.2, len(y))
        ax.plot(x, y, "o", ms=3, alpha=0.6, color="tab:purple", mec="none")
    ax.axhline(claims.READAPT_MAX_S, color="0.5", ls=":", lw=1)
    ax.text(
        1.0, claims.READAPT_MAX_S, " 'within\n seconds'", transform=ax.get_yaxis_transform(),
        va="center", fontsize="x-small", color="0.4",
    )  # fmt: skip
    ax.set_ylim(-0.05 * left, 1.14 * left)
    ticks = [v for v in ax.get_yticks() if 0 <= v <= left]
    ax.set_yticks(ticks + [never_y], [f"{v:g}" for v in ticks] + ["never"])
    ax.set_xticks(np.unique(lost))
    ax.set_xlim(lost.min() - 0.5, lost.max() + 0.5)
    ax.set_xlabel("legs lost")
    ax.set_ylabel("re-adaptation time [s]")


def readapt_figure(results: Results) -> plt.Figure:
    """Around the amputation, one row per robot: how the remaining legs' locking (weakest pair,
    and the trials the locking rule counts as locked), their phase pattern (change from the 3 s
    before) and their alpha (relative to before) evolve over time since the amputation, median
    and IQR over the amputated trials with saved series; and each trial's re-adaptation time
    by legs lost. Without saved series the three time panels say so."""
    robots = [n for n in sorted(results) if claims.amputation_trials(results[n])[0] is not None]
    if not robots:
        raise Skip("no amputation results")
    fig, axes = _grid(len(robots), 4)
    fig.set_size_inches(4.6 * 4, PANEL_H * len(robots))
    for r, n in enumerate(robots):
        amp, _ = claims.amputation_trials(results[n])
        row = axes[r]
        around = around_amputation(amp)
        xlabel = "time since the amputation [s]"
        if around is None:
            for ax in row[:3]:
                _empty(ax, f"{n} legs: no saved time series of amputated trials\n"
                           "(the study saved none: save_series)")  # fmt: skip
        else:
            k, t = len(around.trials), around.t
            ax = row[0]
            _median_band(ax, t, around.lock, "tab:blue", "weakest pair")
            ax.plot(t, around.locked.mean(axis=0), color="k", lw=1, label="locked by the rule")
            ax.axhline(metrics.LOCK_THRESHOLD, color="tab:blue", ls=":", lw=1)
            ax.set_ylim(-0.02, 1.02)
            ax.set_ylabel("locking index / fraction [1]", fontsize="small")
            ax.set_title(f"{n} legs: remaining legs' locking ({k} trials)", fontsize="medium")
            _outside_legend(ax)
            ax = row[1]
            _median_band(ax, t, around.pattern_change, "tab:orange", "pattern change")
            ax.axhline(np.degrees(metrics.MIN_SPREAD), color="0.5", ls=":", lw=1)
            ax.set_ylim(-3, 180)
            ax.set_yticks([0, 45, 90, 135, 180])
            ax.set_ylabel("relative phases vs. before [deg]", fontsize="small")
            ax.set_title(f"phase pattern change (median, IQR; {k} trials)", fontsize="medium")
            ax = row[2]
            _median_band(ax, t, 100 * around.alpha_change, "tab:green", "alpha change")
            ax.axhline(0.0, color="0.5", lw=0.8)
            ax.set_ylabel("remaining legs' alpha vs. before [%]", fontsize="small")
            ax.set_title(f"alpha change (median, IQR; {k} trials)", fontsize="medium")
            for ax in row[:3]:
                ax.axvline(0.0, color="k", ls="--", lw=1)
                ax.set_xlim(t[0], t[-1])
                ax.set_xlabel(xlabel)
        left = float(np.min(claims.horizon(amp) - amp.amputation_time.values))
        raw = np.where(amp.fell.values | amp.diverged.values, np.inf, amp.readapt_time.values)
        _strip(row[3], raw, amp.n_amputated.values, left)
        zero, never = int(np.sum(raw == 0.0)), int(np.sum(~np.isfinite(raw)))
        row[3].set_title(
            f"{n} legs: re-adaptation, {zero} of {len(raw)} at 0 s, {never} never",
            fontsize="medium",
        )
    return fig


def gait_class_figure(results: Results) -> plt.Figure:
    """Gait class of the last 3 s (nearest phase template) per condition and learner mode,
    one panel per robot."""
    robots = _robots_with(results, "intact", "amputation", "baselines")
    if not robots:
        raise Skip("no intact, amputation or baselines results")
    fig, axes = _panels(robots)
    colors = plt.get_cmap("tab10")
    for ax, n in zip(axes, robots, strict=False):
        res = results[n]
        bars = []
        intact, _ = claims.intact_trials(res)
        if intact is not None and "intact" in res:
            bars.append(("intact", intact))
        amp, _ = claims.amputation_trials(res)
        if amp is not None:
            bars.append(("amputated", amp))
        for mode in BASELINE_MODES:
            ds = claims.baseline_trials(res, mode)
            if ds is not None:
                bars.append((f"baseline: {MODE_LABELS[mode]}", ds))
        labels = [f"{name} ({ds.sizes['trial']})" for name, ds in bars]
        left = np.zeros(len(bars))
        for c, name in enumerate(metrics.GAIT_CLASSES):
            frac = np.array([np.mean(ds.gait_class_end.values == c) for _, ds in bars])
            if frac.any():
                ax.barh(labels, frac, left=left, color=colors(c), label=name)
            left += frac
        ax.invert_yaxis()
        ax.set_xlim(0, 1)
        ax.set_xlabel("fraction of trials (gait class, last 3 s)")
        ax.set_ylabel("condition (trials)")
        ax.set_title(
            f"{n} legs (expected: {' / '.join(claims.expected_gaits(n))})", fontsize="medium"
        )
        _outside_legend(ax)
    return fig


# --- Sensitivity ------------------------------------------------------------------------------


def _axis_label(field: str) -> str:
    """``Bs, slow learning rate [1/tick]``: a group parameter's symbol, label and unit, as
    declared (mjx_legs/study/spec.py)."""
    m = schema.meta(st.Group, field)
    return ", ".join(x for x in (m.symbol, m.label or field) if x) + f" [{m.unit}]"


# Trial parameters a sensitivity plane may vary, in axis order (first varying = x axis), with
# their axis labels. Rates and retention factors are per controller tick (1/27 s).
PARAMETERS = {
    f: _axis_label(f) for f in ("b_slow", "a_slow", "b_fast", "a_fast", "noise_std", "alpha_fixed")
}
# Outputs per grid point: (key, label). Medians with their interquartile range as the spread,
# fractions with the Wilson 95 % interval.
SENSITIVITY_OUTPUTS = (
    ("formed", "gait formed [fraction of trials]"),
    ("gait_time", "gait-formed time, median [s]"),
    ("speed", "speed, last 3 s, median [m/s]"),
    ("alpha", "converged alpha, median [1]"),
    ("reformed", "new gait after amputation [fraction]"),
    ("readapt_time", "re-adaptation time, median [s]"),
)


FRACTION_OUTPUTS = ("formed", "reformed")  # drawn on a fixed 0..1 colour scale
AMPUTATION_OUTPUTS = ("reformed", "readapt_time")  # only amputated trials have them


def _median_iqr(x) -> tuple[float, float, float]:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not x.size:
        return math.nan, math.nan, math.nan
    q1, q2, q3 = np.percentile(x, [25, 50, 75])
    return float(q2), float(q1), float(q3)


def sensitivity_table(ds: xr.Dataset) -> list[dict]:
    """One row per sensitivity grid point (group) of one robot's sensitivity results.

    Row: plane, condition ("intact"/"amputation"), group, trials, one key per PARAMETERS field
    (the group's value), ``axes`` (the plane's varying fields), and per output of
    SENSITIVITY_OUTPUTS: the value and ``<key>_lo``/``<key>_hi`` (IQR of medians, Wilson
    interval of fractions). Gait and re-adaptation times are censored at the time left to
    observe ("never" counts as that time), alpha is the mean over legs of alpha_pre (the last
    3 s before an amputation, or of the trial) so amputated legs do not enter.
    """
    h = claims.horizon(ds)
    groups = list(dict.fromkeys(ds.group.values.tolist()))
    rows = []
    for g in groups:
        sel = ds.isel(trial=np.flatnonzero(ds.group.values == g))
        failed = sel.fell.values | sel.diverged.values
        n = int(sel.sizes["trial"])
        amputated = bool((sel.n_amputated.values > 0).any())
        row = {
            "plane": g.split("-")[0],
            "condition": "amputation" if amputated else "intact",
            "group": g,
            "trials": n,
            "n_legs": int(ds.attrs.get("n_legs", ds.sizes["leg"])),
        }
        for field in PARAMETERS:
            row[field] = float(np.median(sel[field].values))
        gt = np.where(failed, np.inf, sel.gait_time.values)
        formed = np.isfinite(gt)
        row["formed"] = float(formed.mean())
        row["formed_lo"], row["formed_hi"] = stats.proportion_ci(int(formed.sum()), n)
        row["gait_time"], row["gait_time_lo"], row["gait_time_hi"] = _median_iqr(
            np.where(formed, gt, h)
        )
        speed = np.where(failed, np.nan, sel.speed_end.values)
        row["speed"], row["speed_lo"], row["speed_hi"] = _median_iqr(speed)
        alpha = np.where(failed, np.nan, sel.alpha_pre.values.mean(axis=1))
        row["alpha"], row["alpha_lo"], row["alpha_hi"] = _median_iqr(alpha)
        nan3 = (math.nan, math.nan, math.nan)
        if amputated:
            rt = np.where(failed, np.inf, sel.readapt_time.values)
            reformed = np.isfinite(rt)
            row["reformed"] = float(reformed.mean())
            row["reformed_lo"], row["reformed_hi"] = stats.proportion_ci(int(reformed.sum()), n)
            left = h - sel.amputation_time.values
            row["readapt_time"], row["readapt_time_lo"], row["readapt_time_hi"] = _median_iqr(
                np.where(reformed, rt, left)
            )
        else:
            row["reformed"], row["reformed_lo"], row["reformed_hi"] = nan3
            row["readapt_time"], row["readapt_time_lo"], row["readapt_time_hi"] = nan3
        rows.append(row)
    for plane in dict.fromkeys(r["plane"] for r in rows):
        members = [r for r in rows if r["plane"] == plane]
        axes = tuple(f for f in PARAMETERS if len({r[f] for r in members}) > 1)
        for r in members:
            r["axes"] = axes
    return rows


def _fmt_tick(v: float) -> str:
    return f"{v:.3g}"


def sensitivity_figures(results: Results) -> dict[str, plt.Figure]:
    """{name: Figure} per robot and plane: heatmaps for 2-D planes (rows: intact, amputation;
    columns: SENSITIVITY_OUTPUTS), median with IQR bars for 1-D planes."""
    robots = [n for n in sorted(results) if "sensitivity" in results[n]]
    if not robots:
        raise Skip("no sensitivity results (sweeps/sensitivity.py)")
    figures = {}
    for n in robots:
        rows = sensitivity_table(results[n]["sensitivity"])
        for plane in dict.fromkeys(r["plane"] for r in rows):
            members = [r for r in rows if r["plane"] == plane]
            axes = members[0]["axes"]
            if len(axes) >= 2:
                fig = _heatmaps(members, axes[0], axes[1], f"{n} legs, plane {plane}")
            elif len(axes) == 1:
                fig = _lines(members, axes[0], f"{n} legs, plane {plane}")
            else:
                continue
            figures[f"sensitivity-{plane}-legs{n}"] = fig
    if not figures:
        raise Skip("the sensitivity results vary no parameter of PARAMETERS")
    return figures


def _heatmaps(rows: list[dict], x: str, y: str, title: str) -> plt.Figure:
    conditions = [c for c in ("intact", "amputation") if any(r["condition"] == c for r in rows)]
    xs = sorted({r[x] for r in rows})
    ys = sorted({r[y] for r in rows})
    fig, axes = _grid(len(conditions), len(SENSITIVITY_OUTPUTS))
    fig.set_size_inches(3.6 * len(SENSITIVITY_OUTPUTS), 3.2 * len(conditions))
    for i, cond in enumerate(conditions):
        cells = {(r[x], r[y]): r for r in rows if r["condition"] == cond}
        for j, (key, label) in enumerate(SENSITIVITY_OUTPUTS):
            ax = axes[i, j]
            img = np.full((len(ys), len(xs)), np.nan)
            for (vx, vy), r in cells.items():
                img[ys.index(vy), xs.index(vx)] = r[key]
            if cond == "intact" and key in AMPUTATION_OUTPUTS:
                ax.set_visible(False)  # no amputation, nothing to measure: no empty panel
                continue
            if not np.isfinite(img).any():
                _empty(ax, f"{cond}: not measured")
                ax.set_title(label, fontsize="small")
                continue
            scale = {"vmin": 0.0, "vmax": 1.0} if key in FRACTION_OUTPUTS else {}
            im = ax.imshow(img, origin="lower", aspect="auto", cmap="viridis", **scale)
            lo, hi = im.get_clim()
            for (r_, c_), v in np.ndenumerate(img):
                if np.isfinite(v):
                    light = (v - lo) > 0.6 * (hi - lo)  # dark text on the bright end of viridis
                    ax.text(
                        c_,
                        r_,
                        f"{v:.2g}",
                        ha="center",
                        va="center",
                        fontsize=6,
                        color="k" if light else "w",
                    )
            ax.set_xticks(range(len(xs)), [_fmt_tick(v) for v in xs], fontsize="x-small")
            ax.set_yticks(range(len(ys)), [_fmt_tick(v) for v in ys], fontsize="x-small")
            ax.set_xlabel(PARAMETERS[x], fontsize="small")
            ax.set_ylabel(PARAMETERS[y], fontsize="small")
            ax.set_title(f"{cond}: {label}", fontsize="small")
            fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(title)
    return fig


def _lines(rows: list[dict], x: str, title: str) -> plt.Figure:
    fig, axes = _grid(1, len(SENSITIVITY_OUTPUTS))
    fig.set_size_inches(3.6 * len(SENSITIVITY_OUTPUTS), 3.2)
    for j, (key, label) in enumerate(SENSITIVITY_OUTPUTS):
        ax = axes[0, j]
        for cond, color in (("intact", "tab:blue"), ("amputation", "tab:orange")):
            pts = sorted(
                (r[x], r[key], r[f"{key}_lo"], r[f"{key}_hi"])
                for r in rows
                if r["condition"] == cond
            )
            pts = [p for p in pts if np.isfinite(p[1])]
            if not pts:
                continue
            v, m, lo, hi = (np.array(c) for c in zip(*pts, strict=True))
            ax.errorbar(
                v, m, yerr=[m - lo, hi - m], marker="o", ms=3, capsize=2, color=color, label=cond
            )
        values = sorted({r[x] for r in rows})
        if values[0] > 0:
            ax.set_xscale("log")
        else:  # a 0 (e.g. no noise) among log-spaced values
            ax.set_xscale("symlog", linthresh=min((v for v in values if v > 0), default=1.0))
        ax.set_xticks(values, [_fmt_tick(v) for v in values], fontsize="x-small")
        ax.minorticks_off()
        ax.set_xlabel(PARAMETERS[x], fontsize="small")
        ax.set_ylabel(label, fontsize="small")
        if not ax.lines:
            _empty(ax, "not measured")
    key = {}
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            key.setdefault(lab, h)
    if key:  # one legend for every panel, outside them
        fig.legend(list(key.values()), list(key), loc="outside upper right", fontsize="small")
    fig.suptitle(title + " (bars: IQR, fractions: 95 % Wilson)")
    return fig


def write_sensitivity_csv(results: Results, path: pathlib.Path) -> pathlib.Path | None:
    """Every robot's sensitivity table in one CSV (None if there is no sensitivity study)."""
    rows = [
        r
        for n in sorted(results)
        if "sensitivity" in results[n]
        for r in sensitivity_table(results[n]["sensitivity"])
    ]
    if not rows:
        return None
    rows = [dict(r, axes=" ".join(r["axes"])) for r in rows]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


# --- Why each verdict came out as it did ------------------------------------------------------
#
# Plain sentences for report.md, built from the claims table (value, CI text, n, verdict of each
# part row) and from counts in the results (which trials sit on an edge of a rule). Nothing here
# states a result: every number and every edge-case sentence comes from the data.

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
        want = " or ".join(claims.expected_gaits(p["robot"]))
        return f"{_count(p)} in {want}, {p['note'].replace('classes: ', 'classes ')}"

    text = _sentence(
        parts,
        "Intact trials whose last 3 s match the robot's animal gait (nearest phase template, "
        f"'none' when no template scores above {metrics.MIN_GAIT_SCORE:g})",
        f"the claim needs more than {claims.EXPECTED_GAIT_FRACTION:.0%}",
        show,
    )
    return [text]


def _explain_claim3(rows, results) -> list[str]:
    a, b = _part_rows(rows, 3, "a"), _part_rows(rows, 3, "b")
    medians = []
    for p in _measured(a):
        ds, _ = claims.intact_trials(results.get(p["robot"], {}))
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
            f"Median drift of alpha between the last two {claims.DRIFT_WINDOW_S:g} s windows "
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
        left = float(np.min(claims.horizon(ds) - ds.amputation_time.values))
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
            "Remaining legs' alpha, last 3 s against the 3 s before the amputation (median change)",
            "the claim needs a rise (> 0)",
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
        ds, _ = claims.amputation_trials(results.get(row["robot"], {}))
        if ds is not None:
            edges.append(_readapt_edge(row["robot"], ds))
    edges = [e for e in edges if e]
    if edges:
        c += " " + " ".join(edges)
    out.append(c)
    out.append(
        _sentence(
            p["d"],
            f"Amputated trials walking forward (> {claims.WALKING_MIN_SPEED:g} m/s over the last "
            "3 s, not fallen)",
            f"'most' needs more than {claims.MAJORITY:.0%}",
            _fraction_show,
        )
    )
    paired = any("paired" in r["measure"] for r in p["e"])
    out.append(
        _sentence(
            p["e"],
            "Median speed change, after the amputation minus "
            + ("the same trials before it" if paired else "intact trials"),
            "'more slowly' needs < 0",
        )
    )
    return out


def _formed_at_once(ds: xr.Dataset) -> np.ndarray:
    """(n,) bool: the gait formed in the first locking window (within 2 cycles of the start)."""
    t0 = float(ds.time.values[0]) if "time" in ds.coords and ds.sizes.get("time", 0) else 0.0
    at_once = metrics.LOCK_CYCLES * metrics.CYCLE_S + t0
    ok = ~(ds.fell.values | ds.diverged.values)
    return ok & (ds.gait_time.values <= at_once)


def _fixed_edge(n: int, res) -> str:
    fixed, adaptive = claims.baseline_trials(res, "fixed"), claims.baseline_trials(res, "adaptive")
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
            f", against a median {_median(claims.gait_times(adaptive)):.2f} s for adaptive alpha"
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


# --- The report -------------------------------------------------------------------------------

# name -> (function, caption); each function draws from ``results`` or raises Skip.
FIGURES: dict[str, tuple[Callable[[Results], plt.Figure], str]] = {
    "alpha": (alpha_figure, "alpha per leg over time, intact and with an amputation"),
    "gait-diagram": (gait_diagram_figure, "stance/swing diagrams, intact and amputated"),
    "relative-phase": (relative_phase_figure, "relative-phase evolution"),
    "alpha-distribution": (
        alpha_distribution_figure,
        "converged alpha per leg, intact vs. the remaining legs after an amputation",
    ),
    "speed": (speed_figure, "forward speed, intact vs. amputated (by legs lost)"),
    "gait-time": (
        gait_time_figure,
        "gait-formed time: adaptive vs fixed alpha vs slow-only vs fast-only vs no feedback",
    ),
    "readapt": (
        readapt_figure,
        "around the amputation: the remaining legs' locking, phase pattern and alpha over time "
        "(median, IQR), and each trial's re-adaptation time by legs lost",
    ),
    "gait-class": (gait_class_figure, "gait classes of the last 3 s"),
}


def draw(name: str, results: Results) -> plt.Figure | None:
    """Figure ``name`` of FIGURES, or None after printing why it was skipped (notebooks)."""
    fn = FIGURES[name][0]
    try:
        return fn(results)
    except Skip as e:
        print(f"skipped {name}: {e}")
        return None


def _wall_text(attrs: Mapping, wall) -> str:
    if wall is None:
        return "not recorded"
    if "run_s" in attrs:  # written by the engine (this process's share of a resumed run)
        return (f"{float(wall):.0f} s (compile wait {float(attrs['compile_wait_s']):.0f} s, "
                f"run {float(attrs['run_s']):.0f} s)")  # fmt: skip
    return f"{float(wall):.0f} s"


def run_metadata(found: Found) -> list[dict]:
    """One row per results file used: study, robot, trials, device, versions, wall time."""
    rows = []
    for kind in found.kinds():
        for n, path in sorted(found.files[kind].items()):
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                a, trials = dict(ds.attrs), ds.sizes["trial"]
                groups = list(dict.fromkeys(ds.group.values.tolist()))
            try:
                seconds = json.loads(a["study"])["seconds"]
            except (KeyError, ValueError):
                seconds = math.nan
            wall = next((a[k] for k in ("wall_s", "wall_time_s", "elapsed_s") if k in a), None)
            rows.append(
                {
                    "kind": kind,
                    "file": path.name,
                    "study": a.get("study_name", ""),
                    "robot": n,
                    "trials": int(trials),
                    "groups": len(groups),
                    "seconds": seconds,
                    "device": f"{a.get('device_kind', '?')} ({a.get('platform', '?')}) x "
                    f"{a.get('n_devices', '?')}, {a.get('n_processes', 1)} process(es)",
                    "wall": _wall_text(a, wall),
                    "tile": a.get("tile", ""),
                    "git_commit": a.get("git_commit", ""),
                    "versions": f"jax {a.get('jax_version', '?')}, mujoco-mjx "
                    f"{a.get('mujoco_mjx_version', '?')}",
                }
            )
    return rows


def markdown_table(rows: list[dict], keys: list[str]) -> list[str]:
    """Lines of a Markdown table of ``rows`` (dicts) with columns ``keys``."""
    out = ["| " + " | ".join(keys) + " |", "| " + " | ".join("---" for _ in keys) + " |"]
    for r in rows:
        out.append("| " + " | ".join(str(r[k]).replace("|", "\\|") for k in keys) + " |")
    return out


def build(
    results_dir: str | pathlib.Path, out_dir: str | pathlib.Path | None = None
) -> dict[str, pathlib.Path]:
    """Write every figure, claims.md, sensitivity.csv and report.md; returns {name: path}."""
    results_dir = pathlib.Path(results_dir)
    out = pathlib.Path(out_dir) if out_dir is not None else results_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    results, found = load(results_dir)
    written: dict[str, pathlib.Path] = {}
    figures, skipped = [], []
    for name, (fn, caption) in FIGURES.items():
        try:
            fig = fn(results)
        except Skip as e:
            skipped.append((name, str(e)))
            continue
        written[name] = _save(fig, out / f"{name}.png")
        figures.append((name, caption))
    try:
        for name, fig in sensitivity_figures(results).items():
            written[name] = _save(fig, out / f"{name}.png")
            figures.append((name, f"sensitivity: {name.removeprefix('sensitivity-')}"))
    except Skip as e:
        skipped.append(("sensitivity", str(e)))
    csv_path = write_sensitivity_csv(results, out / "sensitivity.csv")
    if csv_path:
        written["sensitivity.csv"] = csv_path

    rows = claims.evaluate(results)
    reasons = explain(rows, results)
    claims_md = claims.to_markdown(rows)
    written["claims.md"] = out / "claims.md"
    written["claims.md"].write_text(claims_md)
    for r in rows:
        if r["kind"] == "claim":
            r["explanation"] = " ".join(reasons.get(r["claim"], []))
    (out / "claims.json").write_text(json.dumps(rows, indent=1, default=str))
    written["claims.json"] = out / "claims.json"

    lines = [f"# mjx_legs reproduction report: {results_dir}", ""]
    meta = run_metadata(found)
    lines += ["## Runs", ""]
    if meta:
        keys = ["kind", "study", "robot", "trials", "groups", "seconds", "device", "wall", "tile"]
        lines += markdown_table(meta, keys)
        commits = sorted({m["git_commit"] for m in meta})
        versions = sorted({m["versions"] for m in meta})
        lines += ["", f"Code: {', '.join(commits)}; {'; '.join(versions)}."]
    else:
        lines.append("No results files found.")
    lines += ["", "Files:", ""] + [f"- {note}" for note in found.notes]
    lines += ["", "## Summary per group", ""]
    for kind in found.kinds():
        if kind == "sensitivity":
            continue
        table = summary.format_table(summary.summarize_files(found.files[kind]))
        lines += [f"### {kind}", "", "```", table, "```", ""]
    lines += ["## Claims", "", "Full table with every measurement: [claims.md](claims.md).", ""]
    lines += ["| claim | verdict | robots measured |", "| --- | --- | --- |"]
    for r in rows:
        if r["kind"] == "claim":
            lines.append(
                f"| {r['claim']}. {r['measure']} | **{r['verdict']}** | "
                f"{r['note'].removeprefix('robots measured: ')} |"
            )
    lines += ["", "### What the verdicts rest on", ""]
    lines += [
        "Each verdict below is computed from the data by the rules at the end of "
        "[claims.md](claims.md); these sentences give its numbers and, where a rule's edge "
        "decides it, why it came out that way.",
        "",
    ]
    for r in rows:
        if r["kind"] == "claim":
            topic = CLAIM_TOPICS.get(r["claim"], f"Claim {r['claim']}")
            lines.append(f"{r['claim']}. **{topic}: {r['verdict']}.**")
            lines += [f"   - {sentence}" for sentence in reasons.get(r["claim"], [])]
    lines += ["", "## Figures", ""]
    for name, caption in figures:
        lines += [f"### {caption}", "", f"![{caption}]({name}.png)", ""]
    if csv_path:
        lines += [
            "Sensitivity grid points with their spread: [sensitivity.csv](sensitivity.csv).",
            "",
        ]
    if skipped:
        lines += ["## Skipped", ""] + [f"- {name}: {why}" for name, why in skipped]
    written["report.md"] = out / "report.md"
    written["report.md"].write_text("\n".join(lines) + "\n")
    return written


def _save(fig: plt.Figure, path: pathlib.Path) -> pathlib.Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


# --- Command line -----------------------------------------------------------------------------


def add_cli(sub) -> None:
    """``mjx-legs report RESULTS_DIR [--out DIR]`` (hooked into mjx_legs.cli)."""
    p = sub.add_parser(
        "report", help="figures, claims table and report index from stored study results"
    )
    p.add_argument("results_dir", type=pathlib.Path, help="directory of <study>-legs<n>.nc files")
    p.add_argument("--out", type=pathlib.Path, help="output directory (default RESULTS_DIR/report)")
    p.set_defaults(func=_report_command)


def _report_command(args: argparse.Namespace) -> int:
    if not args.results_dir.is_dir():
        raise ValueError(f"{args.results_dir}: not a directory")
    written = build(args.results_dir, args.out)
    out = written["report.md"].parent
    print(f"wrote {len(written)} files to {out}:")
    for path in written.values():
        print(f"  {path.name}")
    print((out / "claims.md").read_text().split("\n## Measurements")[0])
    return 0
