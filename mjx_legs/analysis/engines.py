"""The same trials on two engines, side by side: does the C engine give the science MJX gives?

:func:`compare` takes the results of one study run on two engines (the same trial table: the
same per-trial parameters and keys) and returns one row per quantity, each engine's estimate
with its 95 % interval and the difference of the two with its interval:

- fractions (walking, each gait class of the last 3 s): Wilson intervals, the difference by
  Newcombe's score interval (:func:`mjx_legs.analysis.stats.proportion_difference_ci`);
- means over trials (walking speed [m/s], duty factor and alpha, each trial's mean over its
  legs, at the end): Student t intervals, the difference by Welch's interval;
- the gait-formed time: Kaplan-Meier medians with their intervals (no difference interval).

The samples are treated as independent: the trials are paired by their keys, but two float
engines' trajectories part within seconds of a 30 s trial (contact chaos), so pairing does not
narrow the intervals. A difference is flagged (``differs``) when its interval excludes 0; over
the many rows of a table some 5 % of true agreements are flagged by chance.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from mjx_legs.analysis import stats, summary
from mjx_legs.core.gaits import GAIT_CLASSES

# The per-trial means the table compares: row name -> (metric, unit).
MEANS = {
    "walking speed": ("walk_speed_end", "m/s"),
    "duty factor": ("duty_end", "-"),
    "alpha": ("alpha_end", "-"),
}


class TrialsDiffer(ValueError):
    """The two results files do not hold the same trials."""


def same_trials(a: xr.Dataset, b: xr.Dataset) -> None:
    """Raise :class:`TrialsDiffer` unless ``a`` and ``b`` hold the same trials: the same
    robot, trial numbers and per-trial parameters (every coordinate along ``trial``)."""
    if a.sizes.get("leg") != b.sizes.get("leg"):
        raise TrialsDiffer(f"{a.sizes.get('leg')} legs against {b.sizes.get('leg')}")
    if a.sizes["trial"] != b.sizes["trial"]:
        raise TrialsDiffer(f"{a.sizes['trial']} trials against {b.sizes['trial']}")
    for name, coord in a.coords.items():
        if "trial" in coord.dims and name in b.coords:
            if not np.array_equal(coord.values, b[name].values):
                raise TrialsDiffer(f"per-trial parameter {name!r} differs")


def compare(a: xr.Dataset, b: xr.Dataset, names: tuple[str, str] = ("mjx", "c")) -> list[dict]:
    """Rows {robot, quantity, unit, <name>: (estimate, lo, hi) per engine, difference
    (a - b, lo, hi) or None, differs} of two results of the same trials (module docstring)."""
    same_trials(a, b)
    robot = int(a.attrs.get("n_legs", a.sizes["leg"]))
    rows = []

    def row(quantity, unit, ea, eb, diff):
        differs = diff is not None and not (diff[1] <= 0.0 <= diff[2])
        rows.append(dict(robot=robot, quantity=quantity, unit=unit, **{names[0]: ea},
                         **{names[1]: eb}, difference=diff, differs=bool(differs)))  # fmt: skip

    n = a.sizes["trial"]

    def fraction(ka, kb, quantity):
        ea = (ka / n, *stats.proportion_ci(ka, n))
        eb = (kb / n, *stats.proportion_ci(kb, n))
        row(quantity, "-", ea, eb, stats.proportion_difference_ci(ka, n, kb, n))

    fraction(int(summary.walking(a).sum()), int(summary.walking(b).sum()), "walking forward")
    ca, cb = (np.bincount(ds.gait_class_end.values.astype(int), minlength=len(GAIT_CLASSES))
              for ds in (a, b))  # fmt: skip
    for i, cls in enumerate(GAIT_CLASSES):
        if ca[i] or cb[i]:
            fraction(int(ca[i]), int(cb[i]), f"gait {cls}")
    for quantity, (metric, unit) in MEANS.items():
        xa, xb = (_per_trial(ds[metric]) for ds in (a, b))
        row(quantity, unit, stats.mean_ci(xa), stats.mean_ci(xb), stats.mean_difference_ci(xa, xb))
    h = summary.horizon(a)
    ta, tb = (stats.time_to_event(ds.gait_time.values, h) for ds in (a, b))
    row(
        "gait formed (KM median)",
        "s",
        (ta.median, ta.low, ta.high),
        (tb.median, tb.low, tb.high),
        None,
    )
    return rows


def _per_trial(x: xr.DataArray) -> np.ndarray:
    """(trial,) the values of a metric, each trial's mean over its legs if it has a leg axis."""
    return (x.mean("leg") if "leg" in x.dims else x).values


def format_table(rows: list[dict], names: tuple[str, str] = ("mjx", "c")) -> str:
    """A Markdown table of :func:`compare` rows (several robots one after the other)."""

    def cell(e, digits=3):
        if e is None:
            return "-"
        est, lo, hi = e
        if not np.isfinite(est):
            return "never" if est == np.inf else "-"
        band = f" [{lo:.{digits}f}, {hi:.{digits}f}]" if np.isfinite(lo) and np.isfinite(hi) else ""
        return f"{est:.{digits}f}{band}"

    head = f"| legs | quantity | {names[0]} | {names[1]} | {names[0]} - {names[1]} | |"
    lines = [head, "|---:|---|---|---|---|---|"]
    for r in rows:
        digits = 1 if r["unit"] == "s" else 4 if r["quantity"] == "alpha" else 3
        mark = "differs" if r["differs"] else ""
        lines.append(
            f"| {r['robot']} | {r['quantity']} [{r['unit']}] | {cell(r[names[0]], digits)} | "
            f"{cell(r[names[1]], digits)} | {cell(r['difference'], digits)} | {mark} |"
        )
    return "\n".join(lines)
