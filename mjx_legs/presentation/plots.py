"""Figures of single trials: alpha per leg, stance/swing (gait) diagram, relative phases.

Each function draws into a given matplotlib ``Axes`` so notebooks and the command line compose
them freely. Inputs are numpy arrays of one trial (shapes in each docstring).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless by default; notebooks switch to inline themselves

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def leg_color(leg: int, n_legs: int):
    """A distinct, stable colour per leg (tab10 up to 10 legs, tab20 beyond)."""
    return plt.get_cmap("tab10" if n_legs <= 10 else "tab20")(leg % 20)


def _mark_amputation(ax, amputation_time):
    if amputation_time is not None and np.isfinite(amputation_time):
        ax.axvline(amputation_time, color="k", ls="--", lw=1)


def plot_alpha(ax, t, alpha, names, amputation_time=None):
    """alpha (T, L) against t (T,) [s], one line per leg."""
    for leg, name in enumerate(names):
        ax.plot(t, alpha[:, leg], lw=1, color=leg_color(leg, len(names)), label=name)
    _mark_amputation(ax, amputation_time)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("feedback strength alpha")
    ax.legend(ncol=max(1, len(names) // 6), fontsize="x-small", loc="lower right")


def plot_gait_diagram(ax, t, contact, names, active=None, window=None, amputation_time=None):
    """Stance (black) / swing (white) per leg from contact (T, L) bool; disabled legs grey.

    window: optional (t0, t1) [s] to zoom in.
    """
    img = np.where(contact.T, 0.0, 1.0)
    if active is not None:
        img = np.where(active.T, img, 0.6)
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    ax.imshow(
        img,
        aspect="auto",
        cmap="gray",
        vmin=0,
        vmax=1,
        interpolation="nearest",
        extent=(t[0] - dt / 2, t[-1] + dt / 2, len(names) - 0.5, -0.5),
    )
    ax.set_yticks(range(len(names)), names)
    if window is not None:
        ax.set_xlim(*window)
    _mark_amputation(ax, amputation_time)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("leg (black: stance)")


def plot_relative_phase(ax, t, theta, names, reference=0, amputation_time=None):
    """Phase of each leg relative to leg ``reference`` [deg], from advancing phases (T, L) [rad]."""
    rel = np.degrees(np.angle(np.exp(1j * (theta[:, [reference]] - theta))))
    for leg, name in enumerate(names):
        if leg != reference:
            ax.plot(t, rel[:, leg], ".", ms=1.5, color=leg_color(leg, len(names)), label=name)
    _mark_amputation(ax, amputation_time)
    ax.set_ylim(-180, 180)
    ax.set_yticks([-180, -90, 0, 90, 180])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"lag behind {names[reference]} [deg]")
    ax.legend(ncol=max(1, len(names) // 6), fontsize="x-small", markerscale=6, loc="lower right")


def trial_figure(t, record, names, amputation_time=None, title=""):
    """Three stacked panels of one trial: alpha, gait diagram (last 4 s before the end and,
    if amputated, around the amputation), relative phases. ``record`` holds numpy arrays
    ``alpha`` (T, L), ``contact`` (T, L), ``active`` (T, L), ``o`` (T, L, 2)."""
    theta = -np.arctan2(record["o"][..., 1], record["o"][..., 0])
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), constrained_layout=True)
    plot_alpha(axes[0], t, record["alpha"], names, amputation_time)
    axes[0].set_title(title)
    plot_gait_diagram(
        axes[1], t, record["contact"], names, record["active"], window=(t[-1] - 4.0, t[-1])
    )
    axes[1].set_title("stance/swing, last 4 s")
    plot_relative_phase(axes[2], t, theta, names, 0, amputation_time)
    return fig
