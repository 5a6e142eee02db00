"""The fidelity ablation's table: the measures of each cell from its results files.

The cells and their studies are :mod:`mjx_legs.study.fidelity`; the figures
:mod:`mjx_legs.presentation.fidelity`. ``sweeps/fidelity.py`` runs the ablation.
"""

from __future__ import annotations

import pathlib

import numpy as np

from mjx_legs.analysis import summary
from mjx_legs.analysis.measures import expected_gaits  # claim 2's gait per robot
from mjx_legs.analysis.summary import MOTION
from mjx_legs.core import gaits
from mjx_legs.study import fidelity as ablation
from mjx_legs.study import store


def _nan_stat(fn, x: np.ndarray) -> float:
    """``fn`` (np.nanmean, np.nanstd) of x; NaN without a warning when nothing is finite."""
    return float(fn(x)) if np.isfinite(x).any() else float("nan")


def _circ_mean_deg(angles: np.ndarray) -> float:
    """Circular mean [deg] of angles [rad] (any shape)."""
    return float(np.degrees(np.angle(np.mean(np.exp(1j * np.asarray(angles))))))


def cell_row(ds, group: str) -> dict:
    """The ablation's measures of one cell (a group of an intact results Dataset).

    Fractions of each gait class (end window); over the end window, mean and sd of the walking
    speed [m/s] (along the body's heading, ``walk_speed_end``), of the net speed [m/s] (along
    the initial heading, ``speed_end``) and of the magnitude of the turn rate [deg/s]
    (``|turn_rate_end|``), the fraction walking forward (walking speed > 0); median
    gait-formed time (+inf counts as never), converged alpha and duty factor (means over legs
    and trials), and the circular-mean contralateral (L_j vs R_j) and ipsilateral (L_j vs
    L_j+1) phase differences [deg], each averaged over the leg pairs. ``note``: what a file of
    an older version reads in place of the metrics it lacks ('' if none).
    """
    sel = ds.where(ds["group"] == group, drop=True)
    n_legs = ds.sizes["leg"]
    k = n_legs // 2
    cls = np.asarray(sel["gait_class_end"].values, int)
    motion = {k: summary.motion_values(sel, k) for k in MOTION}
    rel = np.asarray(sel["rel_phase_end"].values, float)  # (N, L, L)
    contra = rel[:, np.arange(k), np.arange(k) + k]
    ipsi = rel[:, np.arange(k - 1), np.arange(1, k)] if k > 1 else np.zeros((len(cls), 0))
    gait_time = np.asarray(sel["gait_time"].values, float)
    row = {
        "n_legs": n_legs,
        "cell": group,
        "model": str(sel["model"].values[0]),
        "trials": len(cls),
        "expected": float(
            np.isin(cls, [gaits.GAIT_CLASSES.index(g) for g in expected_gaits(n_legs)]).mean()
        ),
        **{f"frac_{g}": float((cls == i).mean()) for i, g in enumerate(gaits.GAIT_CLASSES)},
        **{f"{k}_mean": _nan_stat(np.nanmean, x) for k, x in motion.items()},
        **{f"{k}_sd": _nan_stat(np.nanstd, x) for k, x in motion.items()},
        "forward": float(np.mean(motion["walk_speed"] > 0)),
        "keeps_heading": float(summary.keeps_heading(sel).mean()),
        "heading_abs_median": float(np.median(np.abs(summary.heading_change_deg(sel)))),
        "formed_median_s": float(np.median(gait_time)),
        "formed_frac": float(np.mean(np.isfinite(gait_time))),
        "alpha": float(np.nanmean(sel["alpha_end"].values)),
        "duty": float(np.nanmean(sel["duty_end"].values)),
        "contra_deg": _circ_mean_deg(contra),
        "contra_abs_deg": float(np.degrees(np.mean(np.abs(np.angle(np.exp(1j * contra)))))),
        "ipsi_deg": _circ_mean_deg(ipsi) if ipsi.size else float("nan"),
        "fell": float(np.mean(sel["fell"].values)),
        "note": store.older_version_note(ds),
    }
    return row


def table(paths: list[pathlib.Path]) -> list[dict]:
    """Rows of every cell of every robot from the ablation's results files, in cell order."""
    order = {c.name: i for i, c in enumerate(ablation.cells())}
    rows = []
    for p in paths:
        ds = store.load(p)
        for g in dict.fromkeys(str(x) for x in ds["group"].values):
            rows.append(cell_row(ds, g))
    return sorted(rows, key=lambda r: (r["n_legs"], order.get(r["cell"], len(order))))


def _top_gaits(r: dict) -> str:
    fr = sorted(
        ((r[f"frac_{g}"], g) for g in gaits.GAIT_CLASSES if r[f"frac_{g}"] > 0), reverse=True
    )
    return ", ".join(f"{g} {f:.0%}" for f, g in fr[:3])


def _mean_sd(r: dict, key: str, digits: int) -> str:
    """'+0.123 ± 0.004' of a row's mean and sd of ``key``; '–' when not measured."""
    mean, sd = r[f"{key}_mean"], r[f"{key}_sd"]
    return f"{mean:+.{digits}f} ± {sd:.{digits}f}" if np.isfinite(mean) else "–"


def markdown(rows: list[dict]) -> str:
    """The ablation table in markdown (one row per robot and cell), the notes of rows from
    files of an older version (marked *) under it."""
    head = (
        "| legs | cell | model | n | expected gait | classes (end window) | walking speed m/s "
        "| forward | net speed m/s | \\|turn\\| °/s | \\|heading\\| median | within 45° "
        "| formed (median, frac) | alpha | duty | contra | \\|contra\\| | ipsi |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        older = "\\*" if r.get("note") else ""
        lines.append(
            f"| {r['n_legs']} | {r['cell']} | {r['model']} | {r['trials']} | {r['expected']:.0%} "
            f"| {_top_gaits(r)} | {_mean_sd(r, 'walk_speed', 3)}{older} "
            f"| {r['forward']:.0%} | {_mean_sd(r, 'net_speed', 3)} "
            f"| {_mean_sd(r, 'turn_abs', 1).lstrip('+')} "
            f"| {r['heading_abs_median']:.0f}° | {r['keeps_heading']:.0%} "
            f"| {r['formed_median_s']:.1f} s, {r['formed_frac']:.0%} "
            f"| {r['alpha']:.3f} | {r['duty']:.2f} | {r['contra_deg']:+.0f}° "
            f"| {r['contra_abs_deg']:.0f}° | {r['ipsi_deg']:+.0f}° |"
        )
    notes = [f"\\* {n}" for n in dict.fromkeys(r["note"] for r in rows if r.get("note"))]
    text = head + "\n".join(lines) + "\n"
    return text + ("\n" + "\n\n".join(notes) + "\n" if notes else "")
