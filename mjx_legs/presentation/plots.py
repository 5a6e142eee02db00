"""Figures of single trials: alpha per leg, stance/swing (gait) diagram, relative phases.

Each function draws into a given matplotlib ``Axes`` so notebooks and the command line compose
them freely. Inputs are numpy arrays of one trial (shapes in each docstring).

Which colour is which leg (:func:`leg_key`) is shown outside the data area: a legend to the
right of the axes for up to LEGEND_MAX_LEGS legs, a colour bar of the leg colours beyond (a
20-entry legend would cover the panel).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless by default; notebooks switch to inline themselves

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.cm import ScalarMappable  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

LEGEND_MAX_LEGS = 8  # more legs: a colour bar instead of a per-leg legend
FROZEN_COLOR = "0.65"  # amputated legs after the amputation


def leg_color(leg: int, n_legs: int):
    """A distinct, stable colour per leg: tab10 up to LEGEND_MAX_LEGS legs, beyond that a
    sequential map in leg order (left legs front to hind, then right legs), read off a colour
    bar (:func:`leg_key`)."""
    if n_legs <= LEGEND_MAX_LEGS:
        return plt.get_cmap("tab10")(leg % 10)
    return plt.get_cmap("viridis")(leg / max(n_legs - 1, 1))


def _labelled_legs(names) -> list[int]:
    """Indices of the legs named on a colour bar: each side's first and last, every fifth."""
    segs = [int(n[1:]) if n[1:].isdigit() else 0 for n in names]
    last = max(segs, default=0)
    return [i for i, s in enumerate(segs) if s in (1, last) or s % 5 == 0]


def leg_key(ax, names, legs=None, note: str | None = None):
    """Show which colour is which leg, outside the axes' data area.

    legs: indices of ``names`` drawn (default all). Up to LEGEND_MAX_LEGS legs: a legend to the
    right of the axes; more: a colour bar of the leg colours beside the axes, a few legs named.
    note: an extra line (e.g. what grey means): a legend entry, or the colour bar's label.
    """
    n = len(names)
    legs = list(range(n)) if legs is None else list(legs)
    if n <= LEGEND_MAX_LEGS:
        handles = [Line2D([], [], color=leg_color(i, n), lw=2) for i in legs]
        labels = [names[i] for i in legs]
        if note:
            handles.append(Line2D([], [], color=FROZEN_COLOR, lw=1, ls="--"))
            labels.append(note)
        ax.legend(
            handles,
            labels,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
            fontsize="x-small",
            frameon=False,
            handlelength=1.2,
        )
        return None
    cmap = ListedColormap([leg_color(i, n) for i in range(n)])
    norm = BoundaryNorm(np.arange(n + 1) - 0.5, n)
    # an inset beside the axes (a child of ax): layouts reserve its room as for a legend
    cax = ax.inset_axes((1.02, 0.0, 0.025, 1.0))
    cb = ax.figure.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax)
    ticks = _labelled_legs(names)
    cb.set_ticks(ticks, labels=[names[i] for i in ticks], fontsize="x-small")
    cb.ax.minorticks_off()
    cb.set_label("leg" + (f" (grey dashed: {note})" if note else ""), fontsize="x-small")
    return cb


def _mark_amputation(ax, amputation_time):
    if amputation_time is not None and np.isfinite(amputation_time):
        ax.axvline(amputation_time, color="k", ls="--", lw=1)


def plot_alpha(ax, t, alpha, names, amputation_time=None, active=None):
    """alpha (T, L) against t (T,) [s], one line per leg.

    active: optional (T, L) bool; a leg's records where it is not active (amputated, its
    learner frozen) are drawn thin, dashed and grey.
    """
    n = len(names)
    frozen = False
    for leg in range(n):
        a = np.asarray(alpha[:, leg], float)
        on = np.ones(len(t), bool) if active is None else np.asarray(active[:, leg], bool)
        ax.plot(t, np.where(on, a, np.nan), lw=1, color=leg_color(leg, n))
        if not on.all():
            frozen = True
            ax.plot(t, np.where(on, np.nan, a), lw=0.8, ls="--", color=FROZEN_COLOR)
    _mark_amputation(ax, amputation_time)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("feedback strength alpha [1]")
    leg_key(ax, names, note="amputated, frozen" if frozen else None)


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
    ax.set_yticks(range(len(names)), names, fontsize="x-small" if len(names) > 10 else None)
    if window is not None:
        ax.set_xlim(*window)
    _mark_amputation(ax, amputation_time)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(
        "leg (black: stance, grey: amputated)"
        if active is not None and not np.all(active)
        else "leg (black: stance)"
    )


def plot_relative_phase(ax, t, theta, names, reference=0, amputation_time=None):
    """Phase of each leg relative to leg ``reference`` [deg], from advancing phases (T, L) [rad]."""
    rel = np.degrees(np.angle(np.exp(1j * (theta[:, [reference]] - theta))))
    others = [leg for leg in range(len(names)) if leg != reference]
    for leg in others:
        ax.plot(t, rel[:, leg], ".", ms=1.5, color=leg_color(leg, len(names)))
    _mark_amputation(ax, amputation_time)
    ax.set_ylim(-180, 180)
    ax.set_yticks([-180, -90, 0, 90, 180])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"lag behind {names[reference]} [deg]")
    leg_key(ax, names, others)


def trial_figure(t, record, names, amputation_time=None, title=""):
    """Three stacked panels of one trial: alpha, gait diagram (last 4 s before the end and,
    if amputated, around the amputation), relative phases. ``record`` holds numpy arrays
    ``alpha`` (T, L), ``contact`` (T, L), ``active`` (T, L), ``o`` (T, L, 2)."""
    theta = -np.arctan2(record["o"][..., 1], record["o"][..., 0])
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), constrained_layout=True)
    plot_alpha(axes[0], t, record["alpha"], names, amputation_time, record["active"])
    axes[0].set_title(title)
    plot_gait_diagram(
        axes[1], t, record["contact"], names, record["active"], window=(t[-1] - 4.0, t[-1])
    )
    axes[1].set_title("stance/swing, last 4 s")
    plot_relative_phase(axes[2], t, theta, names, 0, amputation_time)
    return fig
