"""The convergence study of docs/model.md §4: the same intact trials at step h and h/2, per servo
scheme, judged by the criterion of §4.1.

    python sweeps/convergence.py --out results/convergence --table docs/report/convergence
    python sweeps/convergence.py --robots 4,6 --schemes implicit:8,16,32 explicit:32,64,128

Each cell (robot, model, scheme, substeps) runs the intact study's first ``--trials`` trials
(the same table and keys at every step) on the C engine (or ``--engine mjx``), and its
per-trial metrics go to ``<out>/cell-<...>.npz`` (written atomically; a rerun skips finished
cells). The table compares each step with the next finer one of the same scheme:
``<table>/convergence.md`` and ``convergence.json`` (one row per cell: every quantity with its
spread, its difference to h/2 with a 95 % bootstrap interval, and the verdict), and
``diagrams.png`` (stance/swing of trial 0 per cell, the last 4 s).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import time

if __package__ in (None, ""):  # run as a script: python sweeps/convergence.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import numpy as np

# Tolerances between h and h/2 (docs/model.md §4.1); alpha's is relative.
TOLERANCE = {
    "duty": 0.02,
    "walk_speed": 0.05,
    "forward": 0.15,
    "formed_median": 1.0,
    "class_fraction": 0.15,
    "contra_abs": 15.0,
    "alpha_rel": 0.10,
}
DIAGRAM_S = 4.0  # [s] of trial 0 kept per cell for the stance/swing diagrams
BOOT = 1000  # bootstrap resamples of each difference
DEFAULT_SCHEMES = ("implicit:8,16,32,64", "explicit:32,64,128")


def parse_args(argv=None) -> argparse.Namespace:
    from mjx_legs.core import engines

    ap = argparse.ArgumentParser(prog="sweeps/convergence.py", description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="4,6", help="leg counts, e.g. 4,6,8,20")
    ap.add_argument("--model", default=None, help="model name (default: the default model)")
    ap.add_argument(
        "--schemes", nargs="+", default=list(DEFAULT_SCHEMES), metavar="SCHEME:N,N,...",
        help="servo scheme and its substeps per tick (default: %(default)s)",
    )  # fmt: skip
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--engine", choices=engines.ENGINES, default="c")
    ap.add_argument("--workers", type=int, default=None, help="C engine processes (default: cores)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/convergence"))
    ap.add_argument("--table", type=pathlib.Path, default=None, help="write the table here")
    ap.add_argument("--table-only", action="store_true", help="run nothing: tabulate --out")
    ap.add_argument(
        "--table-sets", nargs="+", default=None, metavar="MODEL:TRIALS",
        help="tabulate these models and trial counts (default: --model at --trials)",
    )  # fmt: skip
    a = ap.parse_args(argv)
    a.table_sets_arg = a.table_sets
    a.robots = [int(x) for x in str(a.robots).split(",") if x.strip()]
    a.cells = []
    from mjx_legs.core import loop as lp
    from mjx_legs.core import robots as rb

    for r in a.robots:
        try:
            rb.validate_leg_count(r)
        except ValueError as e:
            ap.error(f"--robots: {e}")
    for item in a.schemes:
        scheme, _, subs = item.partition(":")
        if scheme not in lp.SERVO_SCHEMES:
            ap.error(f"--schemes: unknown scheme {scheme!r} in {item!r}; allowed: "
                     f"{', '.join(lp.SERVO_SCHEMES)}")  # fmt: skip
        try:
            steps = [int(x) for x in subs.split(",")]
        except ValueError:
            ap.error(f"--schemes: {item!r} must read SCHEME:N,N,... with whole numbers N >= 1")
        if not steps or min(steps) < 1:
            ap.error(f"--schemes: {item!r} needs substeps >= 1")
        a.cells += [(scheme, n) for n in sorted(set(steps))]
    if a.workers is not None and "workers" not in engines.get(a.engine).options:
        ap.error(f"--workers: the {a.engine} engine runs no worker processes")
    if a.trials < 2:
        ap.error(f"--trials must be >= 2, got {a.trials}")
    if not (a.seconds > 6):
        ap.error(f"--seconds must be > 6 (two 3 s windows), got {a.seconds}")
    return a


def cell_path(out: pathlib.Path, n_legs: int, model: str, scheme: str, substeps: int, trials: int):
    return out / f"cell-legs{n_legs}-{model}-{scheme}-{substeps}-n{trials}.npz"


def run_cell(a, n_legs: int, model: str, scheme: str, substeps: int) -> dict:
    """Run one cell; returns its per-trial metrics (numpy) and timing."""
    import jax

    from mjx_legs.core import engines, robots
    from mjx_legs.core.loop import Settings
    from mjx_legs.study import presets, provenance, table
    from mjx_legs.study.spec import Group

    # The intact study's trials (randomization, keys) with this cell's model.
    group = Group(name="intact", trials=a.trials, model=model)
    study = presets.preset("paper", "intact", seed=a.seed, robots=(n_legs,), groups=(group,))
    rows = table.expand(study, n_legs)
    robot = robots.load_set(n_legs, rows.variants)
    params = jax.tree.map(np.asarray, rows.params())
    keys = provenance.trial_keys(a.seed, rows.trial)
    settings = Settings(seconds=a.seconds, substeps=substeps, servo_scheme=scheme)
    t0 = time.perf_counter()
    engine = engines.get(a.engine)
    record = engine.run_trials(robot, settings, params, keys, workers=a.workers)
    wall = time.perf_counter() - t0
    m = engines.record_metrics(settings)(record, params.disabled, params.amputation_time)
    m = {k: np.asarray(v) for k, v in m.items()}
    keep = int(round(DIAGRAM_S * 27))
    end = slice(-int(round(3.0 * 27)), None)
    contact, o = np.asarray(record.contact), np.asarray(record.o)
    theta = np.unwrap(-np.arctan2(o[..., 1], o[..., 0]), axis=1)
    cycles = (theta[:, -1] - theta[:, end.start]) / (2 * np.pi)  # (N, L) over the end window
    rises = np.sum(contact[:, end][:, 1:] & ~contact[:, end][:, :-1], axis=1)  # (N, L)
    m["touchdowns_per_cycle"] = rises / np.maximum(cycles, 1e-6)
    m["diagram"] = contact[0, -keep:]
    m["wall_s"] = np.float64(wall)
    m["physics_steps"] = np.int64(settings.n_ticks * substeps * len(rows))
    m["n_legs"] = np.int64(n_legs)
    return m


def save_atomic(path: pathlib.Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **data)
    os.replace(tmp, path)


# --- The quantities and the verdicts ------------------------------------------------------


def quantities(m: dict, seconds: float) -> dict[str, np.ndarray | float]:
    """Per-trial values of each quantity of §4.1 (formed time: its KM median, one number)."""
    from mjx_legs.core import gaits

    n_legs = int(m["n_legs"])
    k = n_legs // 2
    rel = np.degrees(m["rel_phase_end"])  # (N, L, L)
    contra = np.mean([np.abs(rel[:, j, j + k]) for j in range(k)], axis=0)
    q = {
        "duty": np.nanmean(m["duty_end"], axis=1),
        "walk_speed": m["walk_speed_end"],
        "forward": (m["walk_speed_end"] > 0).astype(float),
        "turn_rate": m["turn_rate_end"],
        "turn_abs": np.abs(m["turn_rate_end"]),
        "net_speed": m["speed_end"],
        "contra_abs": contra,
        "alpha": np.mean(m["alpha_end"], axis=1),
        "touchdowns": np.nanmean(m["touchdowns_per_cycle"], axis=1),
        "gait_time": m["gait_time"],
    }
    for c, name in enumerate(gaits.GAIT_CLASSES):
        q[f"class_{name}"] = (m["gait_class_end"] == c).astype(float)
    return q


def km_median(times: np.ndarray, seconds: float) -> float:
    from mjx_legs.analysis import stats

    return stats.time_to_event(times, seconds).median


def statistic(name: str, x: np.ndarray, seconds: float) -> float:
    if name == "gait_time":
        return km_median(x, seconds)
    return float(np.nanmean(x))


def boot_diff(name, x, y, seconds, rng) -> tuple[float, float]:
    """95 % percentile bootstrap interval of statistic(x) - statistic(y), trials resampled."""
    d = []
    for _ in range(BOOT if name != "gait_time" else BOOT // 4):
        xi = x[rng.integers(0, len(x), len(x))]
        yi = y[rng.integers(0, len(y), len(y))]
        d.append(statistic(name, xi, seconds) - statistic(name, yi, seconds))
    d = np.asarray(d, float)
    d = d[np.isfinite(d)]
    if not d.size:
        return (math.nan, math.nan)
    return tuple(float(v) for v in np.percentile(d, [2.5, 97.5]))


def judge(name: str, diff: float, fine: float) -> bool:
    if name == "duty":
        return abs(diff) <= TOLERANCE["duty"]
    if name == "walk_speed":
        return abs(diff) <= TOLERANCE["walk_speed"]
    if name == "forward":
        return abs(diff) <= TOLERANCE["forward"]
    if name == "gait_time":
        if math.isinf(diff) or math.isnan(diff):
            return False
        return abs(diff) <= TOLERANCE["formed_median"]
    if name.startswith("class_"):
        return abs(diff) <= TOLERANCE["class_fraction"]
    if name == "contra_abs":
        return abs(diff) <= TOLERANCE["contra_abs"]
    if name == "alpha":
        return abs(diff) <= TOLERANCE["alpha_rel"] * abs(fine)
    return True  # reported, not judged


JUDGED = ("duty", "walk_speed", "forward", "gait_time", "contra_abs", "alpha")


def tabulate(a) -> list[dict]:
    rows = []
    for model, trials in a.table_sets:
        rows += _tabulate(a, model, trials)
    return rows


def _tabulate(a, model: str, trials: int) -> list[dict]:
    rows = []
    rng = np.random.default_rng(0)
    for n_legs in a.robots:
        for scheme in dict.fromkeys(s for s, _ in a.cells):
            steps = sorted(n for s, n in a.cells if s == scheme)
            data = {}
            for n in steps:
                p = cell_path(a.out, n_legs, model, scheme, n, trials)
                if p.exists():
                    data[n] = dict(np.load(p))
            for n in steps:
                if n not in data:
                    continue
                m = data[n]
                q = quantities(m, a.seconds)
                row = {
                    "robot": n_legs, "model": model, "scheme": scheme, "substeps": n,
                    "timestep_ms": 1000.0 / (27 * n), "trials": int(len(q["duty"])),
                    "fell": int(np.sum(m["fell"])), "diverged": int(np.sum(m["diverged"])),
                    "wall_s_per_trial": float(m["wall_s"]) / len(q["duty"]),
                    "steps_per_s": float(m["physics_steps"]) / float(m["wall_s"]),
                    "engine": a.engine,
                }  # fmt: skip
                for name, x in q.items():
                    row[name] = statistic(name, x, a.seconds)
                    if name != "gait_time":
                        row[f"{name}_sd"] = float(np.nanstd(x))
                finer = 2 * n
                if finer in data:
                    qf = quantities(data[finer], a.seconds)
                    row["compared_with"] = finer
                    verdicts = {}
                    for name in q:
                        if name in ("turn_rate", "turn_abs", "net_speed", "touchdowns"):
                            continue
                        d = statistic(name, q[name], a.seconds) - statistic(
                            name, qf[name], a.seconds
                        )
                        lo, hi = boot_diff(name, q[name], qf[name], a.seconds, rng)
                        row[f"diff_{name}"] = d
                        row[f"diff_{name}_ci"] = [lo, hi]
                        if name in JUDGED or name.startswith("class_"):
                            verdicts[name] = judge(name, d, statistic(name, qf[name], a.seconds))
                    row["failed"] = [k for k, ok in verdicts.items() if not ok]
                    row["converged"] = not row["failed"]
                rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    from mjx_legs.core import gaits

    head = (
        "| robot | model | scheme | substeps | h [ms] | n | duty | walk speed m/s | forward | "
        "formed (KM median) | classes | \\|contra\\| | alpha | touchdowns/cycle | \\|turn\\| °/s | "
        "s/trial | vs h/2: failed (Δ) |\n|" + "---|" * 17 + "\n"
    )
    out = head
    for r in rows:
        classes = ", ".join(
            f"{c} {r[f'class_{c}']:.0%}" for c in gaits.GAIT_CLASSES if r[f"class_{c}"] > 0
        )
        if "compared_with" in r:
            if r["converged"]:
                verdict = "**converged** (Δduty {:+.3f}, Δspeed {:+.3f})".format(
                    r["diff_duty"], r["diff_walk_speed"]
                )
            else:
                verdict = ", ".join(f"{k} ({r[f'diff_{k}']:+.3g})" for k in r["failed"])
        else:
            verdict = "—"
        out += (
            f"| {r['robot']} | {r['model']} | {r['scheme']} | {r['substeps']} | "
            f"{r['timestep_ms']:.3f} | {r['trials']} | {r['duty']:.3f} ± {r['duty_sd']:.3f} | "
            f"{r['walk_speed']:+.3f} ± {r['walk_speed_sd']:.3f} | {r['forward']:.0%} | "
            f"{r['gait_time']:.1f} s | {classes} | {r['contra_abs']:.0f}° | {r['alpha']:.4f} | "
            f"{r['touchdowns']:.2f} | {r['turn_abs']:.1f} | {r['wall_s_per_trial']:.2f} | "
            f"{verdict} |\n"
        )
    return out


def diagrams(rows: list[dict], a, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # Before and after: the former default's physics and the converged one, first set only.
    first = a.table_sets[0]
    shown = {("implicit", 8), ("explicit", 64)}
    cells = [
        r for r in rows
        if (r["model"], r["trials"]) == first and (r["scheme"], r["substeps"]) in shown
    ]  # fmt: skip
    if not cells:
        return
    fig, axes = plt.subplots(len(cells), 1, figsize=(8, 0.9 + 0.55 * len(cells) * 1.6))
    axes = np.atleast_1d(axes)
    from mjx_legs.core import robots as rb

    for ax, r in zip(axes, cells, strict=True):
        m = np.load(
            cell_path(a.out, r["robot"], r["model"], r["scheme"], r["substeps"], r["trials"])
        )
        c = m["diagram"].T  # (L, T)
        t = np.arange(c.shape[1]) / 27.0
        ax.imshow(c, aspect="auto", cmap="Greys", interpolation="nearest",
                  extent=(t[0], t[-1] + 1 / 27, c.shape[0] - 0.5, -0.5))  # fmt: skip
        ax.set_yticks(range(c.shape[0]), rb.leg_names(r["robot"]), fontsize=5)
        title = f"{r['robot']} legs, {r['model']}, {r['scheme']}, {r['substeps']} substeps"
        ax.set_title(f"{title}: {r['touchdowns']:.2f} touchdowns per cycle (mean)", fontsize=7)
        ax.tick_params(labelsize=6)
    axes[-1].set_xlabel("time in the last 4 s of trial 0 [s] (black: foot on the ground)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    a = parse_args(argv)
    from mjx_legs.core import models

    a.model_name = a.model or models.DEFAULT_MODEL
    models.resolve(a.model_name)  # a clear error before anything runs
    a.table_sets = [(a.model_name, a.trials)]
    if a.table_sets_arg:
        a.table_sets = []
        for item in a.table_sets_arg:
            model, _, n = item.rpartition(":")
            models.resolve(model)
            a.table_sets.append((model, int(n)))
    if not a.table_only:
        for n_legs in a.robots:
            for scheme, n in a.cells:
                path = cell_path(a.out, n_legs, a.model_name, scheme, n, a.trials)
                if path.exists():
                    continue
                t0 = time.perf_counter()
                m = run_cell(a, n_legs, a.model_name, scheme, n)
                save_atomic(path, m)
                print(
                    f"{n_legs} legs {scheme} {n:4d} substeps: {time.perf_counter() - t0:6.1f} s, "
                    f"duty {np.nanmean(m['duty_end']):.3f}, "
                    f"walk speed {np.nanmean(m['walk_speed_end']):+.3f} m/s, "
                    f"fell {int(m['fell'].sum())}, diverged {int(m['diverged'].sum())}",
                    flush=True,
                )
    rows = tabulate(a)
    md = markdown(rows)
    print(md)
    if a.table:
        a.table.mkdir(parents=True, exist_ok=True)
        (a.table / "convergence.md").write_text(md)
        (a.table / "convergence.json").write_text(json.dumps(rows, indent=1, default=float))
        diagrams(rows, a, a.table / "diagrams.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
