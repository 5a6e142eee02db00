"""Figures of where alpha settles: alpha and its error term against time, per robot.

Inputs are :func:`mjx_legs.analysis.alpha.windows` of each robot; ``sweeps/alpha_long.py``
draws them.
"""

from __future__ import annotations

import pathlib

import numpy as np


def figure(windows: dict[int, dict], path: pathlib.Path) -> pathlib.Path:
    """Two rows, one column per robot: alpha (median and quartiles over trials) with the steady
    alpha of each window's mean error; the error in stance and in swing, and the duty factor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    legs = sorted(windows)
    fig, axes = plt.subplots(2, len(legs), figsize=(3.8 * len(legs), 5.6), squeeze=False)
    for j, n in enumerate(legs):
        w = windows[n]
        t = w["t_end"]
        ax = axes[0, j]
        for name, color, label in (
            ("alpha", "tab:blue", "alpha"),
            ("steady", "tab:orange", "steady alpha of the window's error"),
        ):
            q = np.percentile(w[name], [25, 50, 75], axis=0)
            ax.fill_between(t, q[0], q[2], color=color, alpha=0.2)
            ax.plot(t, q[1], color=color, label=label)
        ax.set_title(f"{n} legs ({w['alpha'].shape[0]} trials)")
        ax.set_xlabel("time [s]")
        ax = axes[1, j]
        for name, color in (
            ("error_swing", "tab:red"),
            ("error_stance", "tab:green"),
            ("expected_swing", "0.5"),
            ("duty", "k"),
        ):
            ax.plot(t, np.median(w[name], axis=0), color=color, label=name)
        ax.set_xlabel("time [s]")
    axes[0, 0].set_ylabel("alpha (median, quartiles)")
    axes[1, 0].set_ylabel("medians over trials")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
