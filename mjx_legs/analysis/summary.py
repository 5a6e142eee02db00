"""Per-robot, per-group summary of study results (the table the sweep scripts print).

Groups: the ``group`` coordinate (``Dataset.groupby``), rows in the order the groups first
appear in the file.
Walking: a trial walks if it did not fall, did not diverge and its walking speed over the
last 3 s (``walk_speed_end``: velocity along the body's current heading, after the amputation if
there was one) exceeds WALKING_MIN_SPEED.
Speeds and turning, each over the last 3 s: mean over the trials with a finite value, with the
half-width of its 95 % Student t interval (:func:`mjx_legs.analysis.stats.mean_ci`), of the
walking speed ``walk_speed_end`` [m/s], the net speed ``speed_end`` [m/s] (displacement along
the trial's initial heading per second: a robot that turns while it walks has a smaller one) and
the magnitude of the turn rate ``|turn_rate_end|`` [deg/s] (a signed mean over trials would let
left and right turners cancel).
Heading over the whole trial (``heading_change``, unwrapped): the median of its magnitude [deg]
and the fraction of trials that end within HEADING_STRAIGHT_DEG of their initial heading.
A file of an older version, without the walking speed, reads the net speed in its place
(:func:`mjx_legs.study.store.metric`); its rows carry a ``note`` that the table prints under it.
Gait-formed time: Kaplan-Meier median of ``gait_time``
(:func:`mjx_legs.analysis.stats.time_to_event`),
a trial that never formed a gait (+inf) right-censored at the trial's length (:func:`horizon`);
"never" when the median is not reached (half or more never formed one). "formed" = fraction
with a finite gait time. Re-adaptation time: the same over the amputated trials (finite or
+inf ``readapt_time``), censored at the time left after the amputation. Gait classes: counts
of ``gait_class_end`` (the last 3 s).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping

import numpy as np
import xarray as xr

from mjx_legs.analysis import stats
from mjx_legs.core.gaits import GAIT_CLASSES
from mjx_legs.study import store
from mjx_legs.study.presets import mean_converged_alpha  # noqa: F401  (the tables' statistic)

# [m/s] a walking robot's walking speed (along its heading) over the last 3 s exceeds this:
# 2 cm/s, about a tenth of the 6-legged robot's intact speed and well above the drift of a robot
# that only treads in place.
WALKING_MIN_SPEED = 0.02
# [deg] a trial "keeps its heading" if it ends within this of its initial heading: an eighth of
# a turn, far outside the few degrees a straight walker drifts, far inside a turn about.
HEADING_STRAIGHT_DEG = 45.0


def heading_change_deg(ds: xr.Dataset) -> np.ndarray:
    """(trial,) [deg] the unwrapped heading change over each trial (> 0: left)."""
    return np.degrees(np.asarray(ds.heading_change.values, float))


def keeps_heading(ds: xr.Dataset) -> np.ndarray:
    """(trial,) bool: the trial ends within HEADING_STRAIGHT_DEG of its initial heading."""
    return np.abs(heading_change_deg(ds)) <= HEADING_STRAIGHT_DEG


def walking(ds: xr.Dataset) -> xr.DataArray:
    """(trial,) bool: not fell, not diverged and walk_speed_end > WALKING_MIN_SPEED."""
    return ~ds.fell & ~ds.diverged & (store.metric(ds, "walk_speed_end") > WALKING_MIN_SPEED)


def horizon(ds: xr.Dataset) -> float:
    """[s] simulated time per trial, from the study JSON in the file (else the last record)."""
    try:
        return float(json.loads(ds.attrs["study"])["seconds"])
    except (KeyError, TypeError, ValueError):
        if "time" in ds.coords and ds.sizes.get("time", 0):
            return float(ds.time.values[-1])
        return math.inf


def summarize(ds: xr.Dataset) -> list[dict]:
    """One row per group of a results Dataset (see the module docstring)."""
    n_legs = int(ds.attrs.get("n_legs", ds.sizes["leg"]))
    h = horizon(ds)
    rows = {label: _group_row(g, n_legs, h) for label, g in ds.groupby("group")}
    return [rows[label] for label in dict.fromkeys(ds.group.values.tolist())]  # file order


# The motion columns of the summary and fidelity tables: row key -> the metric it reads.
MOTION = {"walk_speed": "walk_speed_end", "net_speed": "speed_end", "turn_abs": "turn_rate_end"}
# ... of which these are read as magnitudes (left and right alike).
MAGNITUDES = ("turn_abs",)


def motion_values(ds: xr.Dataset, key: str) -> np.ndarray:
    """(trial,) the values of the MOTION column ``key``: |turn rate| for the turning."""
    x = np.asarray(store.metric(ds, MOTION[key]).values, float)
    return np.abs(x) if key in MAGNITUDES else x


def _group_row(g: xr.Dataset, n_legs: int, h: float) -> dict:
    gait = stats.time_to_event(g.gait_time.values, h)
    classes = np.bincount(g.gait_class_end.values.astype(int), minlength=len(GAIT_CLASSES))
    row = {
        "robot": n_legs,
        "group": str(g.group.values[0]),
        "trials": int(g.sizes["trial"]),
        "walking": float(walking(g).mean()),
    }
    for key in MOTION:
        mean, _, hi = stats.mean_ci(motion_values(g, key))
        row[key], row[f"{key}_ci"] = mean, hi - mean  # half-width of the t interval
    row["heading_abs_median"] = float(np.median(np.abs(heading_change_deg(g))))
    row["keeps_heading"] = float(keeps_heading(g).mean())
    row |= {
        "formed": gait.formed,
        "gait_time_median": gait.median,
        "classes": {GAIT_CLASSES[i]: int(c) for i, c in enumerate(classes) if c},
    }
    readapt = g.readapt_time.values
    amputated = g.n_amputated.values > 0  # the one encoding of an amputation: a disabled leg
    if amputated.any():
        left = h - g.amputation_time.values[amputated]
        row["readapt_median"] = stats.time_to_event(readapt[amputated], left).median
    if note := store.older_version_note(g):
        row["note"] = note
    return row


def summarize_files(paths: Mapping[int, str | os.PathLike]) -> list[dict]:
    """Rows of every results file (robot by robot)."""
    rows = []
    for _, path in sorted(paths.items()):
        with store.load(path) as ds:
            rows += summarize(ds.load())
    return rows


def _time(x: float) -> str:
    return "never" if not np.isfinite(x) else f"{x:.1f} s"


def _mean(row: dict, key: str, digits: int) -> str:
    """'+0.123 ± 0.004' of a row's mean and CI half-width; '-' when not measured."""
    mean, ci = row[key], row[f"{key}_ci"]
    if not np.isfinite(mean):
        return "-"
    return f"{mean:+.{digits}f}" + (f" ± {ci:.{digits}f}" if np.isfinite(ci) else "")


def format_table(rows: list[dict]) -> str:
    """A plain-text table of summary rows; the notes of rows from older files (marked *)
    under it."""
    header = (
        "legs",
        "group",
        "trials",
        "walking",
        "walking speed [m/s]",
        "net speed [m/s]",
        "|turn| [deg/s]",
        "|heading| t50",
        f"within {HEADING_STRAIGHT_DEG:.0f}°",
        "formed",
        "gait t50",
        "re-adapt t50",
        "gait classes (last 3 s)",
    )
    lines = []
    for r in rows:
        lines.append(
            (
                str(r["robot"]),
                r["group"],
                str(r["trials"]),
                f"{r['walking']:.0%}",
                _mean(r, "walk_speed", 3) + ("*" if "note" in r else ""),
                _mean(r, "net_speed", 3),
                _mean(r, "turn_abs", 1).lstrip("+"),
                f"{r['heading_abs_median']:.0f}°",
                f"{r['keeps_heading']:.0%}",
                f"{r['formed']:.0%}",
                _time(r["gait_time_median"]),
                _time(r["readapt_median"]) if "readapt_median" in r else "-",
                " ".join(f"{k}:{v}" for k, v in r["classes"].items()),
            )
        )
    widths = [max(len(x) for x in col) for col in zip(header, *lines, strict=True)]
    fmt = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True))  # noqa: E731
    notes = [f"* {n}" for n in dict.fromkeys(r["note"] for r in rows if "note" in r)]
    body = [fmt(header), fmt(["-" * w for w in widths])] + [fmt(x) for x in lines]
    return "\n".join(body + notes)
