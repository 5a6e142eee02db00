"""The reproduction report: find stored results, draw every figure, tabulate the claims.

``mjx-legs report RESULTS_DIR [--out DIR]`` (default DIR: RESULTS_DIR/report) writes one PNG per
figure, ``claims.md`` (:mod:`mjx_legs.claims`), ``sensitivity.csv`` when a sensitivity study is
present, and ``report.md``: an index with the run metadata (device, versions, trials, wall time
where the files record it), the per-group summary tables, the claims and the figures. Missing
studies only remove the figures that need them; ``report.md`` lists what was skipped and why.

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

from mjx_legs import claims, metrics, plots, stats, store, summary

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
        amputates = any(g.get("amputation", "none") != "none" for g in groups)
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
        t_amp = float(row.amputation_time)
        return Series(
            trial=int(trial),
            t=ds.time.values,
            alpha=s.alpha.values,
            contact=s.contact.values.astype(bool),
            active=s.active.values.astype(bool),
            # disabled legs' frozen phases are not drawn (NaN) once they are amputated
            theta=np.where(s.active.values, -np.arctan2(o[..., 1], o[..., 0]), np.nan),
            names=_leg_names(ds),
            amputation_time=t_amp if np.isfinite(t_amp) else None,
            pattern=str(row.pattern.values),
        )
    return None


def _series_pair(results: Results, n: int) -> tuple[Series | None, Series | None]:
    res = results[n]
    intact = first_series(res.get("intact"), False) or first_series(res.get("baselines"), False)
    return intact, first_series(res.get("amputation"), True)


def _series_title(n: int, s: Series, label: str) -> str:
    extra = f", {s.pattern} lost at {s.amputation_time:g} s" if s.amputation_time else ""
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
        plots.plot_alpha(ax, s.t, s.alpha, s.names, s.amputation_time)
        ax.set_ylabel("alpha [1]")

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
        ax.set_xticks(x, names)
        ax.set_xlabel("leg")
        ax.set_ylabel("converged alpha, last 3 s [1]")
        ax.set_title(f"{n} legs")
        ax.legend(fontsize="x-small")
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
            data.append(intact.speed_end.values)
            labels.append("intact")
        if amp is not None:
            data.append(amp.speed_pre.values)
            labels.append("before\namputation")
            for k in np.unique(amp.n_amputated.values):
                data.append(amp.speed_end.values[amp.n_amputated.values == k])
                labels.append(f"{k} leg{'s' if k > 1 else ''}\nlost")
        x = np.arange(len(data))
        _boxes(ax, data, x, "tab:green", "trials", width=0.6)
        ax.axhline(claims.WALKING_MIN_SPEED, color="k", ls=":", lw=1, label="walking threshold")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xticks(x, labels, fontsize="small")
        ax.set_ylabel("forward speed, last 3 s [m/s]")
        ax.set_title(f"{n} legs")
        ax.legend(fontsize="x-small")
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
        ax.set_xlim(0, h if np.isfinite(h) else None)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("time since start [s] (dotted: 5 CPG cycles)")
        ax.set_ylabel("fraction of trials with a gait formed")
        ax.set_title(f"{n} legs")
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return fig


def readapt_figure(results: Results) -> plt.Figure:
    """Fraction of amputated trials whose new gait has formed by time t after the amputation,
    by number of legs lost; one panel per robot."""
    robots = [n for n in sorted(results) if claims.amputation_trials(results[n])[0] is not None]
    if not robots:
        raise Skip("no amputation results")
    fig, axes = _panels(robots)
    for ax, n in zip(axes, robots, strict=False):
        amp, _ = claims.amputation_trials(results[n])
        left = float(np.min(claims.horizon(amp) - amp.amputation_time.values))
        t = np.where(amp.fell.values | amp.diverged.values, np.inf, amp.readapt_time.values)
        for k in np.unique(amp.n_amputated.values):
            _ecdf(ax, t[amp.n_amputated.values == k], left, f"{k} leg{'s' if k > 1 else ''} lost")
        ax.axvline(claims.READAPT_MAX_S, color="0.5", ls=":", lw=1)
        ax.set_xlim(0, left)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("time since the amputation [s] (dotted: 'within seconds')")
        ax.set_ylabel("fraction with a new gait formed")
        ax.set_title(f"{n} legs")
        ax.legend(fontsize="x-small", loc="lower right")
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
        labels = [b[0] for b in bars]
        left = np.zeros(len(bars))
        for c, name in enumerate(metrics.GAIT_CLASSES):
            frac = np.array([np.mean(ds.gait_class_end.values == c) for _, ds in bars])
            if frac.any():
                ax.barh(labels, frac, left=left, color=colors(c), label=name)
            left += frac
        ax.invert_yaxis()
        ax.set_xlim(0, 1)
        ax.set_xlabel("fraction of trials (gait class, last 3 s)")
        ax.set_title(f"{n} legs (expected: {' / '.join(claims.expected_gaits(n))})")
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return fig


# --- Sensitivity ------------------------------------------------------------------------------

# Trial parameters a sensitivity plane may vary, in axis order (first varying = x axis), with
# their axis labels. Rates and retention factors are per controller tick (1/27 s).
PARAMETERS = {
    "b_slow": "Bs, slow learning rate [1/tick]",
    "a_slow": "As, slow retention [1/tick]",
    "b_fast": "Bf, fast learning rate [1/tick]",
    "a_fast": "Af, fast retention [1/tick]",
    "noise_std": "foot-load noise std [normalized load]",
    "alpha_fixed": "fixed alpha [1]",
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
        ax.legend(fontsize="x-small")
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
    "readapt": (readapt_figure, "re-adaptation time after the amputation, by legs lost"),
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
    claims_md = claims.to_markdown(rows)
    written["claims.md"] = out / "claims.md"
    written["claims.md"].write_text(claims_md)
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
