"""The fidelity ablation: which modelling ingredient makes (or breaks) the gaits.

From "as_written" (the model as first implemented) one lab ingredient is added at a time;
from "lab" (lab-faithful in every ingredient) one is left out at a time. Ingredients are the
sensing map, the body ingredients of :mod:`mjx_legs.robots` (legs, servo, contact,
body_joint) and the physics timestep; a last cell is the default model. Every cell is an
intact, adaptive trial group at the study's learner rates. Cells of one timestep form one
study (one compiled program per robot: the body variants are stacked, sensing is traced), so
the ablation compiles two programs per robot.

This module defines the cells and their studies, and turns results files into the ablation
table and figures. ``sweeps/fidelity.py`` runs it.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from mjx_legs import metrics
from mjx_legs import rollout as ro
from mjx_legs import study as st

# Substeps per 1/27 s tick: as first written and the default (4.63 ms), and the nearest to the
# lab's 0.01 s (9.26 ms).
AS_WRITTEN_SUBSTEPS = 8
LAB_SUBSTEPS = 4
INGREDIENTS = (*ro.MODEL_INGREDIENTS, "timestep")
# The gait each robot is expected to show (the study's claim 2). Waves count in either
# direction here; the direction is reported separately.
EXPECTED_GAIT = {4: ("trot",), 6: ("bipod",), 8: ("wave_forward", "wave_backward")}
EXPECTED_GAIT_LARGE = ("wave_forward", "wave_backward")


@dataclasses.dataclass(frozen=True)
class Cell:
    """One cell of the ablation: a group name, the model it runs and its substeps."""

    name: str
    model: str
    substeps: int


def cells() -> tuple[Cell, ...]:
    """The ablation's cells in table order: as_written, +each ingredient, lab, -each, and
    the default (the lab's model with the study's body joints at the default timestep)."""
    out = [Cell("as_written", "as_written", AS_WRITTEN_SUBSTEPS)]
    for i in INGREDIENTS:
        if i == "timestep":
            out.append(Cell("add-timestep", "as_written", LAB_SUBSTEPS))
        else:
            out.append(Cell(f"add-{i}", f"as_written+{i}", AS_WRITTEN_SUBSTEPS))
    out.append(Cell("lab", "lab", LAB_SUBSTEPS))
    for i in INGREDIENTS:
        if i == "timestep":
            out.append(Cell("drop-timestep", "lab", AS_WRITTEN_SUBSTEPS))
        else:
            out.append(Cell(f"drop-{i}", f"lab-{i}", LAB_SUBSTEPS))
    out.append(Cell("default", ro.DEFAULT_MODEL, ro.Settings.substeps))
    return tuple(out)


PRESETS = {
    # CPU: the 4-legged robot, 2 trials per cell, 8 s (two programs, about 2-3 min on 2 cores).
    "quick": dict(robots=(4,), trials=2, seconds=8.0, save_series=1),
    # GPU: the four robots, 64 trials per cell, 30 s.
    "paper": dict(robots=(4, 6, 8, 20), trials=64, seconds=30.0, save_series=2),
}


def studies(
    preset: str = "quick",
    *,
    robots: tuple[int, ...] | None = None,
    trials: int | None = None,
    seconds: float | None = None,
    seed: int = 0,
) -> list[st.Study]:
    """The ablation's studies (one per substeps value), validated."""
    if preset not in PRESETS:
        raise st.StudyError(f"fidelity preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    p = dict(PRESETS[preset])
    p["robots"] = robots or p["robots"]
    p["trials"] = trials or p["trials"]
    p["seconds"] = seconds or p["seconds"]
    out = []
    for substeps in (AS_WRITTEN_SUBSTEPS, LAB_SUBSTEPS):
        groups = tuple(
            st.Group(name=c.name, trials=p["trials"], model=c.model)
            for c in cells()
            if c.substeps == substeps
        )
        study = st.Study(
            name=f"fidelity-substeps{substeps}",
            groups=groups,
            robots=tuple(p["robots"]),
            seed=seed,
            seconds=p["seconds"],
            substeps=substeps,
            save_series=p["save_series"],
        )
        out.append(st.validate(study, "fidelity"))
    return out


# --- Analysis ---------------------------------------------------------------------------------


def expected_gaits(n_legs: int) -> tuple[str, ...]:
    return EXPECTED_GAIT.get(n_legs, EXPECTED_GAIT_LARGE)


def _circ_mean_deg(angles: np.ndarray) -> float:
    """Circular mean [deg] of angles [rad] (any shape)."""
    return float(np.degrees(np.angle(np.mean(np.exp(1j * np.asarray(angles))))))


def cell_row(ds, group: str) -> dict:
    """The ablation's measures of one cell (a group of an intact results Dataset).

    Fractions of each gait class (end window), speed (mean, sd, fraction > 0), median
    gait-formed time (+inf counts as never), converged alpha and duty factor (means over legs
    and trials), and the circular-mean contralateral (L_j vs R_j) and ipsilateral (L_j vs
    L_j+1) phase differences [deg], each averaged over the leg pairs.
    """
    sel = ds.where(ds["group"] == group, drop=True)
    n_legs = ds.sizes["leg"]
    k = n_legs // 2
    cls = np.asarray(sel["gait_class_end"].values, int)
    speed = np.asarray(sel["speed_end"].values, float)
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
            np.isin(cls, [metrics.GAIT_CLASSES.index(g) for g in expected_gaits(n_legs)]).mean()
        ),
        **{f"frac_{g}": float((cls == i).mean()) for i, g in enumerate(metrics.GAIT_CLASSES)},
        "speed_mean": float(np.nanmean(speed)),
        "speed_sd": float(np.nanstd(speed)),
        "forward": float(np.mean(speed > 0)),
        "formed_median_s": float(np.median(gait_time)),
        "formed_frac": float(np.mean(np.isfinite(gait_time))),
        "alpha": float(np.nanmean(sel["alpha_end"].values)),
        "duty": float(np.nanmean(sel["duty_end"].values)),
        "contra_deg": _circ_mean_deg(contra),
        "contra_abs_deg": float(np.degrees(np.mean(np.abs(np.angle(np.exp(1j * contra)))))),
        "ipsi_deg": _circ_mean_deg(ipsi) if ipsi.size else float("nan"),
        "fell": float(np.mean(sel["fell"].values)),
    }
    return row


def table(paths: list[pathlib.Path]) -> list[dict]:
    """Rows of every cell of every robot from the ablation's results files, in cell order."""
    from mjx_legs import store

    order = {c.name: i for i, c in enumerate(cells())}
    rows = []
    for p in paths:
        ds = store.load(p)
        for g in dict.fromkeys(str(x) for x in ds["group"].values):
            rows.append(cell_row(ds, g))
    return sorted(rows, key=lambda r: (r["n_legs"], order.get(r["cell"], len(order))))


def _top_gaits(r: dict) -> str:
    fr = sorted(
        ((r[f"frac_{g}"], g) for g in metrics.GAIT_CLASSES if r[f"frac_{g}"] > 0), reverse=True
    )
    return ", ".join(f"{g} {f:.0%}" for f, g in fr[:3])


def markdown(rows: list[dict]) -> str:
    """The ablation table in markdown (one row per robot and cell)."""
    head = (
        "| legs | cell | model | n | expected gait | classes (end window) | speed m/s | forward "
        "| formed (median, frac) | alpha | duty | contra | \\|contra\\| | ipsi |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        lines.append(
            f"| {r['n_legs']} | {r['cell']} | {r['model']} | {r['trials']} | {r['expected']:.0%} "
            f"| {_top_gaits(r)} | {r['speed_mean']:+.3f} ± {r['speed_sd']:.3f} "
            f"| {r['forward']:.0%} | {r['formed_median_s']:.1f} s, {r['formed_frac']:.0%} "
            f"| {r['alpha']:.3f} | {r['duty']:.2f} | {r['contra_deg']:+.0f}° "
            f"| {r['contra_abs_deg']:.0f}° | {r['ipsi_deg']:+.0f}° |"
        )
    return head + "\n".join(lines) + "\n"


def figure(rows: list[dict], path: pathlib.Path) -> pathlib.Path:
    """Two heatmaps, cells x robots: fraction of trials in the expected gait, and mean speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [c.name for c in cells()]
    legs = sorted({r["n_legs"] for r in rows})
    grid = {(r["cell"], r["n_legs"]): r for r in rows}
    names = [n for n in names if any((n, k) in grid for k in legs)]
    fig, axes = plt.subplots(1, 2, figsize=(2.2 + 1.3 * len(legs) * 2, 0.42 * len(names) + 1.6))
    for ax, key, title, cmap, lim in (
        (axes[0], "expected", "fraction in the expected gait", "viridis", (0, 1)),
        (axes[1], "speed_mean", "mean forward speed [m/s]", "RdBu", None),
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
    cells_shown=("as_written", "default", "lab"),
    window_s: float = 4.0,
) -> pathlib.Path:
    """Stance/swing diagrams of the first saved trial of some cells, one row per robot, over
    the last ``window_s`` seconds, each titled with the trial's gait class and speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjx_legs import plots, store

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
            cls = metrics.GAIT_CLASSES[int(ds["gait_class_end"].values[trial])]
            ax.set_title(
                f"{n} legs, {cell}: {cls}, {float(ds['speed_end'].values[trial]):+.2f} m/s",
                fontsize=9,
            )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
