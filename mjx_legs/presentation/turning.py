"""Figures of how the robots turn: heading against time, paths, the mechanism and the ablation.

Inputs are results Datasets (:mod:`mjx_legs.study.store`), window measures
(:func:`mjx_legs.analysis.turning.window_measures`) and ablation rows
(:func:`mjx_legs.analysis.fidelity.cell_row`). ``sweeps/turning.py`` draws them.
"""

from __future__ import annotations

import pathlib

import numpy as np

from mjx_legs.analysis import summary


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def heading_figure(datasets: dict[int, object], path: pathlib.Path, n_tracks: int = 12):
    """One panel per robot: the median and quartiles over trials of |heading change| since the
    start (``heading_track``) against time, and the signed tracks of the first ``n_tracks``
    trials (> 0: left)."""
    plt = _plt()
    legs = sorted(datasets)
    fig, axes = plt.subplots(1, len(legs), figsize=(3.6 * len(legs), 3.2), squeeze=False)
    for ax, n in zip(axes[0], legs, strict=True):
        ds = datasets[n]
        t = ds.heading_time.values
        h = np.degrees(ds.heading_track.values)  # (trial, K)
        for row in h[:n_tracks]:
            ax.plot(t, row, color="0.75", lw=0.7)
        q = np.percentile(np.abs(h), [25, 50, 75], axis=0)
        ax.fill_between(t, q[0], q[2], color="tab:red", alpha=0.25, label="|heading| quartiles")
        ax.plot(t, q[1], color="tab:red", lw=2, label="|heading| median")
        for y in (-summary.HEADING_STRAIGHT_DEG, summary.HEADING_STRAIGHT_DEG):
            ax.axhline(y, color="k", lw=0.6, ls=":")
        keep = summary.keeps_heading(ds).mean()
        ax.set_title(f"{n} legs: {keep:.0%} end within ±{summary.HEADING_STRAIGHT_DEG:.0f}°")
        ax.set_xlabel("time [s]")
    axes[0, 0].set_ylabel("heading change since the start [deg]")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def paths_figure(datasets: dict[int, object], path: pathlib.Path, n_paths: int = 10):
    """One panel per robot: x-y paths of the body over the first ``n_paths`` saved trials,
    each from the origin (start marked), in the world frame."""
    plt = _plt()
    legs = sorted(datasets)
    fig, axes = plt.subplots(1, len(legs), figsize=(3.4 * len(legs), 3.4), squeeze=False)
    for ax, n in zip(axes[0], legs, strict=True):
        pos = datasets[n].pos.values[:n_paths]  # (S, T, 3)
        for p in pos:
            xy = p[:, :2] - p[0, :2]
            ax.plot(xy[:, 0], xy[:, 1], lw=0.9)
            ax.plot(xy[-1, 0], xy[-1, 1], "k.", ms=3)
        ax.plot(0, 0, "ko", ms=4)
        ax.set_aspect("equal", "datalim")
        ax.set_title(f"{n} legs: body paths, 30 s")
        ax.set_xlabel("x [m]")
    axes[0, 0].set_ylabel("y [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def mechanism_figure(windows: dict[int, list[dict]], path: pathlib.Path, measures, skip_s=3.0):
    """Per robot a grid of panels, one per measure: each 3-s window's turn against it."""
    plt = _plt()
    legs = sorted(windows)
    cols = 3
    rows = -(-len(measures) // cols)
    fig, axes = plt.subplots(
        rows, cols * len(legs), figsize=(2.3 * cols * len(legs), 2.1 * rows), squeeze=False
    )
    for i, n in enumerate(legs):
        cat = {k: np.concatenate([w[k] for w in windows[n]]) for k in windows[n][0]}
        keep = cat["t_end"] > skip_s
        for j, name in enumerate(measures):
            ax = axes[j // cols, i * cols + j % cols]
            ax.plot(cat[name][keep], cat["turn"][keep], ".", ms=2, alpha=0.4)
            ax.axhline(0, color="k", lw=0.5)
            ax.axvline(0, color="k", lw=0.5)
            ax.set_title(f"{n} legs: {name}", fontsize=8)
            ax.tick_params(labelsize=7)
            if j % cols == 0:
                ax.set_ylabel("turn per 3 s [deg]", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def ablation_figure(rows: list[dict], path: pathlib.Path):
    """Per robot, per cell: the fraction of trials ending within 45° of their heading and the
    median |heading change| over the trial."""
    plt = _plt()
    legs = sorted({r["n_legs"] for r in rows})
    cells = list(dict.fromkeys(r["cell"] for r in rows))
    grid = {(r["cell"], r["n_legs"]): r for r in rows}
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.35 * len(cells) + 1.5))
    y = np.arange(len(cells))
    for k, n in enumerate(legs):
        off = (k - (len(legs) - 1) / 2) * 0.8 / len(legs)
        for ax, key in zip(axes, ("keeps_heading", "heading_abs_median"), strict=True):
            v = [grid[(c, n)][key] if (c, n) in grid else np.nan for c in cells]
            ax.barh(y + off, v, height=0.8 / len(legs), label=f"{n} legs")
    axes[0].set_xlabel(f"trials ending within ±{summary.HEADING_STRAIGHT_DEG:.0f}° of the start")
    axes[1].set_xlabel("median |heading change| over 30 s [deg]")
    for ax in axes:
        ax.set_yticks(y, cells)
        ax.invert_yaxis()
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
