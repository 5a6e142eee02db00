"""The report's figures: one matplotlib Figure per question, drawn from stored study results.

Figure functions take ``results = {n_legs: {kind: Dataset}}``
(:func:`mjx_legs.presentation.report.load_results`) and return a matplotlib Figure, or raise
:class:`Skip` with the reason when their data is missing. :data:`FIGURES` names them with their
captions (``mjx-legs report`` draws every one); :func:`draw` draws one by name, for the notebook
``notebooks/analysis.py``. Single trials reuse the axes-level functions of
:mod:`mjx_legs.presentation.plots`; the distributions over trials select their trials as the
claims do (:mod:`mjx_legs.analysis.measures`); the sensitivity planes are drawn by
:mod:`mjx_legs.presentation.sensitivity_figures`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from mjx_legs.analysis import amputation, claims, measures
from mjx_legs.analysis.claims import Results
from mjx_legs.analysis.summary import horizon
from mjx_legs.core import gaits, metrics
from mjx_legs.presentation import plots
from mjx_legs.study import store

BASELINE_MODES = ("adaptive", "fixed", "slow_only", "fast_only", "none")
MODE_LABELS = {
    "adaptive": "adaptive",
    "fixed": "fixed alpha",
    "slow_only": "slow only",
    "fast_only": "fast only",
    "none": "no feedback",
}
PANEL_W, PANEL_H = 5.5, 3.0  # [inch] one panel


class Skip(Exception):
    """A figure cannot be drawn from these results; the message says why."""


# --- Helpers ----------------------------------------------------------------------------------


def _robots_with(results: Results, *kinds: str) -> list[int]:
    return [n for n in sorted(results) if any(k in results[n] for k in kinds)]


def panel_grid(n_rows: int, n_cols: int, sharex=False):
    """(figure, (n_rows, n_cols) axes) of panels of PANEL_W x PANEL_H inches."""
    fig, axes = plt.subplots(
        n_rows,
        n_cols,
        figsize=(PANEL_W * n_cols, PANEL_H * n_rows),
        squeeze=False,
        constrained_layout=True,
        sharex=sharex,
    )
    return fig, axes


def empty_panel(ax, text: str) -> None:
    """A panel without data: ``text`` in its middle, no ticks."""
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
    fig, axes = panel_grid(len(robots), len(columns))
    for r, n in enumerate(robots):
        intact, amputated = _series_pair(results, n)
        for c, (label, use_amputated, window) in enumerate(columns):
            s = amputated if use_amputated else intact
            ax = axes[r, c]
            if s is None:
                empty_panel(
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
    fig, axes = panel_grid(rows, cols)
    flat = axes.ravel()
    for ax in flat[len(robots) :]:
        ax.set_visible(False)
    return fig, flat


def _robots_with_trials(results: Results) -> list[int]:
    """Robots with adaptive intact trials (intact or baselines study) or amputated trials."""
    return [
        n
        for n in sorted(results)
        if measures.intact_trials(results[n])[0] is not None
        or measures.amputation_trials(results[n])[0] is not None
    ]


def alpha_distribution_figure(results: Results) -> plt.Figure:
    """Converged alpha per leg (last 3 s) over trials: intact vs. the remaining legs after an
    amputation, one panel per robot."""
    robots = _robots_with_trials(results)
    if not robots:
        raise Skip("no intact or amputation results")
    fig, axes = _panels(robots)
    for ax, n in zip(axes, robots, strict=False):
        intact, _ = measures.intact_trials(results[n])
        amp, _ = measures.amputation_trials(results[n])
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
    """Walking speed (along the body's heading) over trials, with the net speed (along the
    initial heading) beside it: intact, amputated before and after the amputation, and by
    number of legs lost; one panel per robot."""
    robots = _robots_with_trials(results)
    if not robots:
        raise Skip("no intact or amputation results")
    fig, axes = _panels(robots)
    for ax, n in zip(axes, robots, strict=False):
        intact, _ = measures.intact_trials(results[n])
        amp, _ = measures.amputation_trials(results[n])
        conditions = []  # (trials, window, which of them, label)
        if intact is not None:
            ok = ~(intact.fell.values | intact.diverged.values)
            conditions.append((intact, "end", ok, "intact"))
        if amp is not None:
            ok = ~(amp.fell.values | amp.diverged.values)
            conditions.append((amp, "pre", ok, "before\namp."))
            lost = amp.n_amputated.values
            for k in np.unique(lost[ok]):
                conditions.append((amp, "end", ok & (lost == k), f"{k} lost"))
        walk = [store.metric(d, f"walk_speed_{w}").values[m] for d, w, m, _ in conditions]
        net = [d[f"speed_{w}"].values[m] for d, w, m, _ in conditions]
        labels = [lab for *_, lab in conditions]
        older = [
            d.attrs.get("study_name", "results")
            for d in (intact, amp)
            if d is not None and store.lacking(d)
        ]
        x = np.arange(len(walk))
        _boxes(ax, walk, x - 0.2, "tab:green", "walking speed (body's heading)")
        _boxes(ax, net, x + 0.2, "0.6", "net speed (initial heading)")
        ax.axhline(claims.WALKING_MIN_SPEED, color="k", ls=":", lw=1, label="walking threshold")
        ax.axhline(0.0, color="0.6", lw=0.8)
        counts = [f"{lab}\n({np.isfinite(d).sum()})" for lab, d in zip(labels, walk, strict=True)]
        ax.set_xticks(x, counts, fontsize="x-small" if len(walk) > 6 else "small")
        ax.set_xlabel("condition (trials not fallen)")
        ax.set_ylabel("speed over the 3 s window [m/s]")
        if older:  # files of an older version: their walking speed is the net speed
            ax.set_title(f"{n} legs ({', '.join(older)}: older file, walking = net speed)",
                         fontsize="small")  # fmt: skip
        else:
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
        if "baselines" in results[n] or measures.intact_trials(results[n])[0] is not None
    ]
    if not robots:
        raise Skip("no baselines or intact results")
    fig, axes = _panels(robots)
    for ax, n in zip(axes, robots, strict=False):
        res = results[n]
        h = math.nan
        for mode in BASELINE_MODES:
            ds = measures.baseline_trials(res, mode)
            if ds is not None:
                h = horizon(ds)
                t = np.where(ds.fell.values | ds.diverged.values, np.inf, ds.gait_time.values)
                _ecdf(ax, t, h, MODE_LABELS[mode])
        if "intact" in res:
            ds, _ = measures.intact_trials(res)
            if ds is not None:
                h = horizon(ds)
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
    robots = [n for n in sorted(results) if measures.amputation_trials(results[n])[0] is not None]
    if not robots:
        raise Skip("no amputation results")
    fig, axes = panel_grid(len(robots), 4)
    fig.set_size_inches(4.6 * 4, PANEL_H * len(robots))
    for r, n in enumerate(robots):
        amp, _ = measures.amputation_trials(results[n])
        row = axes[r]
        around = amputation.around_amputation(amp)
        xlabel = "time since the amputation [s]"
        if around is None:
            for ax in row[:3]:
                empty_panel(ax, f"{n} legs: no saved time series of amputated trials\n"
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
        left = float(np.min(horizon(amp) - amp.amputation_time.values))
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
        intact, _ = measures.intact_trials(res)
        if intact is not None and "intact" in res:
            bars.append(("intact", intact))
        amp, _ = measures.amputation_trials(res)
        if amp is not None:
            bars.append(("amputated", amp))
        for mode in BASELINE_MODES:
            ds = measures.baseline_trials(res, mode)
            if ds is not None:
                bars.append((f"baseline: {MODE_LABELS[mode]}", ds))
        labels = [f"{name} ({ds.sizes['trial']})" for name, ds in bars]
        left = np.zeros(len(bars))
        for c, name in enumerate(gaits.GAIT_CLASSES):
            frac = np.array([np.mean(ds.gait_class_end.values == c) for _, ds in bars])
            if frac.any():
                ax.barh(labels, frac, left=left, color=colors(c), label=name)
            left += frac
        ax.invert_yaxis()
        ax.set_xlim(0, 1)
        ax.set_xlabel("fraction of trials (gait class, last 3 s)")
        ax.set_ylabel("condition (trials)")
        ax.set_title(
            f"{n} legs (expected: {' / '.join(measures.expected_gaits(n))})", fontsize="medium"
        )
        _outside_legend(ax)
    return fig


# --- The figures of the report -----------------------------------------------------------------

# name -> (function, caption); each function draws from ``results`` or raises Skip.
FIGURES: dict[str, tuple[Callable[[Results], plt.Figure], str]] = {
    "alpha": (alpha_figure, "alpha per leg over time, intact and with an amputation"),
    "gait-diagram": (gait_diagram_figure, "stance/swing diagrams, intact and amputated"),
    "relative-phase": (relative_phase_figure, "relative-phase evolution"),
    "alpha-distribution": (
        alpha_distribution_figure,
        "converged alpha per leg, intact vs. the remaining legs after an amputation",
    ),
    "speed": (
        speed_figure,
        "walking speed (along the body's heading) and net speed (along the initial heading), "
        "intact vs. amputated (by legs lost)",
    ),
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
