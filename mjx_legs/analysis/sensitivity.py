"""The sensitivity table: one row per grid point of a sensitivity study, with its spread.

Sensitivity studies (``sweeps/sensitivity.py``): a group named ``<plane>-<condition>-...`` is
one grid point; the plane's axes are the trial parameters (PARAMETERS) that vary between its
groups, read from the trial coordinates, so nothing here needs to know the grid.
:mod:`mjx_legs.presentation.sensitivity_figures` draws the table, ``mjx-legs report`` writes it
to ``sensitivity.csv``.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from mjx_legs.analysis import stats
from mjx_legs.analysis.claims import Results
from mjx_legs.analysis.summary import MOTION, horizon
from mjx_legs.study import schema, store
from mjx_legs.study import spec as st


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
    ("walk_speed", "walking speed, last 3 s, median [m/s]"),
    ("net_speed", "net speed (initial heading), last 3 s, median [m/s]"),
    ("alpha", "converged alpha, median [1]"),
    ("reformed", "new gait after amputation [fraction]"),
    ("readapt_time", "re-adaptation time, median [s]"),
)
FRACTION_OUTPUTS = ("formed", "reformed")  # fractions of trials, in [0, 1]
AMPUTATION_OUTPUTS = ("reformed", "readapt_time")  # only amputated trials have them


def median_iqr(x) -> tuple[float, float, float]:
    """(median, first quartile, third quartile) of the finite values of ``x`` (NaN if none)."""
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
    3 s before an amputation, or of the trial) so amputated legs do not enter. Speeds over the
    last 3 s [m/s]: the walking speed (along the body's heading, ``walk_speed_end``; a file of
    an older version reads the net speed in its place) and the net speed (along the initial
    heading, ``speed_end``); failed trials are left out.
    """
    h = horizon(ds)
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
        row["gait_time"], row["gait_time_lo"], row["gait_time_hi"] = median_iqr(
            np.where(formed, gt, h)
        )
        for key in ("walk_speed", "net_speed"):
            speed = np.where(failed, np.nan, store.metric(sel, MOTION[key]).values)
            row[key], row[f"{key}_lo"], row[f"{key}_hi"] = median_iqr(speed)
        alpha = np.where(failed, np.nan, sel.alpha_pre.values.mean(axis=1))
        row["alpha"], row["alpha_lo"], row["alpha_hi"] = median_iqr(alpha)
        nan3 = (math.nan, math.nan, math.nan)
        if amputated:
            rt = np.where(failed, np.inf, sel.readapt_time.values)
            reformed = np.isfinite(rt)
            row["reformed"] = float(reformed.mean())
            row["reformed_lo"], row["reformed_hi"] = stats.proportion_ci(int(reformed.sum()), n)
            left = h - sel.amputation_time.values
            row["readapt_time"], row["readapt_time_lo"], row["readapt_time_hi"] = median_iqr(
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


def sensitivity_rows(results: Results) -> list[dict]:
    """Every robot's sensitivity table, robots in order ([] without a sensitivity study)."""
    return [
        r
        for n in sorted(results)
        if "sensitivity" in results[n]
        for r in sensitivity_table(results[n]["sensitivity"])
    ]
