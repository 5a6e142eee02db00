"""Per-robot, per-group summary of study results (the table the sweep scripts print).

Walking: a trial walks if it did not fall, did not diverge and its forward speed over the
last 3 s (``speed_end``, after the amputation if there was one) exceeds WALKING_MIN_SPEED.
Speed: mean of ``speed_end`` over the trials with a finite speed, with a 95 % confidence
interval from the normal approximation, mean +- 1.96 sd / sqrt(n) (for n < 30 this is up to
about 20 % narrower than Student's t: at n = 8, t = 2.36).
Gait-formed time: median of ``gait_time`` over all trials, a trial that never formed a gait
counting as +inf ("never" when more than half never did); "formed" = fraction with a finite
gait time. Gait classes: counts of ``gait_class_end`` (the last 3 s).
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np
import xarray as xr

from mjx_legs.core.metrics import GAIT_CLASSES
from mjx_legs.study import store

# [m/s] a walking robot moves forward faster than this over the last 3 s: 2 cm/s, about a
# tenth of the 6-legged robot's intact speed and well above the drift of a robot that only
# treads in place.
WALKING_MIN_SPEED = 0.02
Z95 = 1.96  # two-sided 95 % quantile of the normal distribution


def walking(ds: xr.Dataset) -> xr.DataArray:
    """(trial,) bool: not fell, not diverged and speed_end > WALKING_MIN_SPEED."""
    return ~ds.fell & ~ds.diverged & (ds.speed_end > WALKING_MIN_SPEED)


def mean_ci(x: np.ndarray) -> tuple[float, float]:
    """(mean, half-width of the 95 % CI) of the finite values of x; NaN if there are none."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan")
    half = Z95 * x.std(ddof=1) / np.sqrt(x.size) if x.size > 1 else float("nan")
    return float(x.mean()), float(half)


def mean_converged_alpha(ds: xr.Dataset) -> float:
    """Mean alpha over legs and trials at the end (alpha_end) of trials that did not fail."""
    ok = ~ds.fell & ~ds.diverged
    if not bool(ok.any()):
        raise ValueError(f"no trial of {ds.attrs.get('study_name')} ran without failing")
    return float(ds.alpha_end.where(ok).mean())


def summarize(ds: xr.Dataset) -> list[dict]:
    """One row per group of a results Dataset (see the module docstring)."""
    rows = []
    for group in dict.fromkeys(ds.group.values.tolist()):  # groups in file order
        g = ds.isel(trial=np.flatnonzero(ds.group.values == group))
        speed, ci = mean_ci(g.speed_end.values)
        gait_time = g.gait_time.values
        classes = np.bincount(g.gait_class_end.values.astype(int), minlength=len(GAIT_CLASSES))
        row = {
            "robot": int(ds.attrs.get("n_legs", ds.sizes["leg"])),
            "group": str(group),
            "trials": int(g.sizes["trial"]),
            "walking": float(walking(g).mean()),
            "speed": speed,
            "speed_ci": ci,
            "formed": float(np.isfinite(gait_time).mean()),
            "gait_time_median": float(np.median(gait_time)),
            "classes": {GAIT_CLASSES[i]: int(c) for i, c in enumerate(classes) if c},
        }
        readapt = g.readapt_time.values
        if np.any(~np.isnan(readapt)):
            row["readapt_median"] = float(np.nanmedian(readapt))
        rows.append(row)
    return rows


def summarize_files(paths: Mapping[int, str | os.PathLike]) -> list[dict]:
    """Rows of every results file (robot by robot)."""
    rows = []
    for _, path in sorted(paths.items()):
        with store.load(path) as ds:
            rows += summarize(ds.load())
    return rows


def _time(x: float) -> str:
    return "never" if not np.isfinite(x) else f"{x:.1f} s"


def format_table(rows: list[dict]) -> str:
    """A plain-text table of summary rows."""
    header = (
        "legs",
        "group",
        "trials",
        "walking",
        "speed [m/s]",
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
                f"{r['speed']:+.3f} ± {r['speed_ci']:.3f}",
                f"{r['formed']:.0%}",
                _time(r["gait_time_median"]),
                _time(r["readapt_median"]) if "readapt_median" in r else "-",
                " ".join(f"{k}:{v}" for k, v in r["classes"].items()),
            )
        )
    widths = [max(len(x) for x in col) for col in zip(header, *lines, strict=True)]
    fmt = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True))  # noqa: E731
    return "\n".join([fmt(header), fmt(["-" * w for w in widths])] + [fmt(x) for x in lines])
