"""Figures of the legs' relative phases per robot (:mod:`mjx_legs.analysis.phases`).

Each function takes ``{n_legs: Dataset}`` of the analysis (``phase_table``, ``along_body``,
``lag_in_time``) and returns a matplotlib Figure; angles are shown in degrees. The grey band
in each panel of lags marks docs/model.md §6's edges (|lag| < 22.5° or > 157.5°): a neighbour
pair near 0 steps with its neighbour, and no metachronal wave runs through it; near 180° it
alternates, and its order is not read.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from mjx_legs.core import gaits  # noqa: E402

BINS = np.linspace(-180, 180, 37)  # 10° bins [deg]
SIDE_COLORS = {"L": "tab:blue", "R": "tab:orange"}


def _no_direction(ax, horizontal: bool = False):
    """Shade |angle| < MIN_WAVE_LAG and > 180° - MIN_WAVE_LAG."""
    edge = np.degrees(gaits.MIN_WAVE_LAG)
    span = ax.axhspan if horizontal else ax.axvspan
    for lo, hi in ((-edge, edge), (180 - edge, 180), (-180, -180 + edge)):
        span(lo, hi, color="0.9", zorder=0)


def phase_histograms(tables: dict[int, xr.Dataset]) -> plt.Figure:
    """One row per robot: the neighbour lag theta_behind - theta_front per side (> 0: each leg
    steps after the leg behind it) and the contralateral offset theta_R - theta_L, over every
    trial and pair (``phase_table``)."""
    robots = sorted(tables)
    fig, axes = plt.subplots(len(robots), 2, figsize=(9, 2.3 * len(robots)), squeeze=False)
    for row, n in zip(axes, robots, strict=True):
        t = tables[n]
        ax = row[0]
        _no_direction(ax)
        for side in t["side"].values:
            lag = np.degrees(t["lag"].sel(side=side).values.ravel())
            ax.hist(
                lag[np.isfinite(lag)],
                BINS,
                histtype="step",
                lw=1.5,
                color=SIDE_COLORS[str(side)],
                label=f"{side} side",
            )
        ax.set_title(
            f"{n} legs: ipsilateral neighbour lag ({t.sizes['trial']} trials)", fontsize="medium"
        )
        ax.set_ylabel("pairs")
        ax.legend(fontsize="small", frameon=False)
        ax = row[1]
        c = np.degrees(t["contra"].values.ravel())
        ax.hist(c[np.isfinite(c)], BINS, color="0.4")
        ax.set_title(f"{n} legs: contralateral offset", fontsize="medium")
        for a in row:
            a.set_xlim(-180, 180)
            a.set_xticks(np.arange(-180, 181, 90))
    axes[-1, 0].set_xlabel("theta_behind - theta_front [deg] (> 0: wave runs to the front)")
    axes[-1, 1].set_xlabel("theta_R - theta_L per segment [deg]")
    fig.tight_layout()
    return fig


def lag_along_body(alongs: dict[int, xr.Dataset]) -> plt.Figure:
    """One panel per robot: the neighbour lag's circular median and quartiles over trials at
    each position along the body, front to hind, per side (``along_body``)."""
    robots = sorted(alongs)
    fig, axes = plt.subplots(1, len(robots), figsize=(3.6 * len(robots), 3.2), squeeze=False)
    for ax, n in zip(axes[0], robots, strict=True):
        a = alongs[n]
        x = np.arange(a.sizes["pair"])
        _no_direction(ax, horizontal=True)
        for side in a["side"].values:
            med = np.degrees(a["median"].sel(side=side).values)
            lo = np.degrees(a["q25"].sel(side=side).values)
            hi = np.degrees(a["q75"].sel(side=side).values)
            # the quartiles lie around the median within 180°: draw them unwrapped about it
            lo = med - np.mod(med - lo, 360)
            hi = med + np.mod(hi - med, 360)
            color = SIDE_COLORS[str(side)]
            ax.plot(x, med, "o-", color=color, label=f"{side} side")
            ax.fill_between(x, lo, hi, color=color, alpha=0.2)
        ax.set_xticks(x, a["pair"].values, rotation=90 if len(x) > 5 else 0, fontsize="small")
        ax.set_ylim(-180, 180)
        ax.set_yticks(np.arange(-180, 181, 45))
        ax.set_xlabel("neighbour pair (segments, front to hind)")
        ax.set_title(f"{n} legs", fontsize="medium")
    axes[0, 0].set_ylabel("theta_behind - theta_front [deg]")
    axes[0, -1].legend(fontsize="small", frameon=False)
    fig.tight_layout()
    return fig


def lag_in_time(times: dict[int, xr.Dataset], series: int = 0) -> plt.Figure:
    """One panel per robot: each neighbour pair's lag in successive windows after the gait
    formed, for the ``series``-th saved trial (``lag_in_time``); one line per pair, left side
    solid, right side dashed."""
    robots = sorted(times)
    fig, axes = plt.subplots(1, len(robots), figsize=(3.6 * len(robots), 3.2), squeeze=False)
    for ax, n in zip(axes[0], robots, strict=True):
        tm = times[n]
        _no_direction(ax, horizontal=True)
        if tm.sizes["series"] <= series:
            ax.set_title(f"{n} legs: no saved series", fontsize="medium")
            continue
        one = tm.isel(series=series)
        t = one["t_start"].values
        n_pair = one.sizes["pair"]
        for side, ls in (("L", "-"), ("R", "--")):
            for i in range(n_pair):
                lag = np.degrees(one["lag"].sel(side=side).values[:, i])
                color = plt.get_cmap("viridis")(i / max(n_pair - 1, 1))
                ax.plot(t, lag, ls, color=color, lw=1)
        ax.set_ylim(-180, 180)
        ax.set_yticks(np.arange(-180, 181, 45))
        ax.set_xlabel("window start [s]")
        ax.set_title(f"{n} legs, trial {int(one['series'])}", fontsize="medium")
    axes[0, 0].set_ylabel("theta_behind - theta_front [deg]")
    fig.tight_layout()
    return fig
