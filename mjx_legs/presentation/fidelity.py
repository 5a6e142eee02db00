"""Figures of the fidelity ablation: cells x robots heatmaps and stance/swing diagrams.

Rows come from :func:`mjx_legs.analysis.fidelity.table`; cells from
:mod:`mjx_legs.study.fidelity`. ``sweeps/fidelity.py`` draws them.
"""

from __future__ import annotations

import pathlib

import numpy as np

from mjx_legs.core import gaits
from mjx_legs.presentation import plots
from mjx_legs.study import fidelity as ablation
from mjx_legs.study import store


def figure(rows: list[dict], path: pathlib.Path) -> pathlib.Path:
    """Two heatmaps, cells x robots: fraction of trials in the expected gait, and mean walking
    speed (along the body's heading)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [c.name for c in ablation.cells()]
    legs = sorted({r["n_legs"] for r in rows})
    grid = {(r["cell"], r["n_legs"]): r for r in rows}
    names = [n for n in names if any((n, k) in grid for k in legs)]
    fig, axes = plt.subplots(1, 2, figsize=(2.2 + 1.3 * len(legs) * 2, 0.42 * len(names) + 1.6))
    for ax, key, title, cmap, lim in (
        (axes[0], "expected", "fraction in the expected gait", "viridis", (0, 1)),
        (axes[1], "walk_speed_mean", "mean walking speed [m/s]", "RdBu", None),
    ):
        z = np.array(
            [[grid[(n, k)][key] if (n, k) in grid else np.nan for k in legs] for n in names]
        )
        if lim is None:
            v = np.nanmax(np.abs(z)) or 1.0
            lim = (-v, v)
        im = ax.imshow(z, cmap=cmap, vmin=lim[0], vmax=lim[1], aspect="auto")
        for (i, j), v in np.ndenumerate(z):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=8,
                        color="w" if key == "expected" and v < 0.5 else "k")  # fmt: skip
        ax.set_xticks(range(len(legs)), [f"{k} legs" for k in legs])
        ax.set_yticks(range(len(names)), names)
        ax.set_title(title, fontsize=10)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def diagram_figure(
    paths: list[pathlib.Path],
    path: pathlib.Path,
    cells_shown=("as_written", "drop-body_joint", "lab"),
    window_s: float = 4.0,
) -> pathlib.Path:
    """Stance/swing diagrams of the first saved trial of some cells, one row per robot, over
    the last ``window_s`` seconds, each titled with the trial's gait class and walking speed
    (last 3 s, along the body's heading)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_robot: dict[int, dict[str, tuple]] = {}
    for p in paths:
        ds = store.load(p)
        n = ds.sizes["leg"]
        for cell in cells_shown:
            rows = np.flatnonzero(ds["group"].values[ds["series"].values] == cell)
            if rows.size:
                by_robot.setdefault(n, {})[cell] = (ds, int(rows[0]))
    legs = sorted(by_robot)
    height = 0.5 + 0.18 * sum(legs) + 0.6 * len(legs)
    fig, axes = plt.subplots(len(legs), len(cells_shown), squeeze=False,
                             figsize=(4.2 * len(cells_shown), height),
                             gridspec_kw={"height_ratios": [max(n, 4) for n in legs]})  # fmt: skip
    for i, n in enumerate(legs):
        for j, cell in enumerate(cells_shown):
            ax = axes[i, j]
            if cell not in by_robot[n]:
                ax.set_axis_off()
                continue
            ds, s = by_robot[n][cell]
            trial = int(ds["series"].values[s])
            t = ds["time"].values
            plots.plot_gait_diagram(
                ax, t, ds["contact"].values[s], list(ds["leg"].values),
                window=(t[-1] - window_s, t[-1]),
            )  # fmt: skip
            cls = gaits.GAIT_CLASSES[int(ds["gait_class_end"].values[trial])]
            speed = float(store.metric(ds, "walk_speed_end").values[trial])
            ax.set_title(f"{n} legs, {cell}: {cls}, {speed:+.2f} m/s", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
