"""Why the robots turn (REPORT.md §8): the mechanism, window by window, and the ablation.

    python sweeps/turning.py mechanism --robots 4,6 --trials 64 --out results/turning
    python sweeps/turning.py ablation --robots 4,6 --trials 32 --out results/turning
    python sweeps/turning.py report --out results/turning --intact results/intact-c \
        --report docs/report/turning

``mechanism`` runs the first N trials of the paper-scale intact study (the same parameters and
keys) on the C engine, recording joint positions, and writes each trial's 3-s window measures
(mjx_legs.analysis.turning) to ``<out>/mechanism-legs<n>.npz``. ``ablation`` runs the cells of
mjx_legs.study.turning (one resumable study per cell, C engine). ``report`` writes the tables
(mechanism.md, ablation.md, their JSON) and figures into ``--report``: heading against time and
body paths from the intact results in ``--intact`` (for robots without one, the ablation's
default cell), the mechanism's scatter, the ablation's bars.
Each part skips what is already on disk.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

if __package__ in (None, ""):  # run as a script: python sweeps/turning.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import jax
import mujoco
import numpy as np

from mjx_legs.analysis import fidelity as cells_table
from mjx_legs.analysis import phases, turning
from mjx_legs.core import engines, metrics, robots
from mjx_legs.presentation import turning as figures
from mjx_legs.study import presets, provenance, store
from mjx_legs.study import run as runner
from mjx_legs.study import table as tb
from mjx_legs.study import turning as ablation
from mjx_legs.study.schema import split_numbers


def mechanism(n_legs: int, trials: int, out: pathlib.Path) -> pathlib.Path:
    """Window measures of the first ``trials`` intact paper-scale trials of ``n_legs``."""
    path = out / f"mechanism-legs{n_legs}.npz"
    if path.exists():
        return path
    study = presets.with_trials(presets.preset("paper", "intact", engine="c"), trials)
    study = study.for_robot(n_legs)
    table = tb.expand(study, n_legs)
    rows = np.arange(len(table))
    params = table.params(rows)
    keys = jax.vmap(provenance.trial_key)(
        table.seed[rows].astype(np.uint32), table.trial[rows].astype(np.uint32)
    )
    rset = robots.load_set(n_legs, table.bodies)
    settings = dataclasses.replace(study.settings(), record_qpos=True)
    t0 = time.perf_counter()
    record = engines.get(study.engine).run_trials(rset, settings, params, keys)
    print(
        f"{n_legs} legs: {trials} trials with joint positions in {time.perf_counter() - t0:.0f} s"
    )
    robot = rset.members[0]
    m = robot.mj_model
    names = robot.leg_names
    feet = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_foot") for n in names])
    joint_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    yaw_joints = [j for j, name in enumerate(joint_names) if name.endswith("_yaw")]
    yaw_adr = m.jnt_qposadr[yaw_joints]
    signs = turning.bend_signs(m.jnt_pos[yaw_joints, 0])
    tc_adr = robot.leg_qpos_adr[:, 0]
    dt = settings.record_dt
    per_trial = []
    for i in range(trials):
        q = np.asarray(record.qpos[i], float)
        per_trial.append(
            turning.window_measures(
                record.o[i], record.contact[i], record.load[i], record.yaw[i],
                record.alpha[i], dt,
                tc=q[:, tc_adr], feet=turning.foot_positions(m, q, feet),
                body_yaw=q[:, yaw_adr] * signs,
            )
        )  # fmt: skip
    arrays = {k: np.stack([w[k] for w in per_trial]) for k in per_trial[0]}
    arrays["heading_change"] = np.array(
        [np.degrees(metrics.unwrapped_heading(y)[-1]) for y in record.yaw]
    )

    def write(tmp):
        with open(tmp, "wb") as f:  # a file object: np.savez would add ".npz" to a name
            np.savez(f, **arrays)

    store.atomic_write(path, write)
    return path


def load_windows(path: pathlib.Path) -> list[dict]:
    """The per-trial window measures of a mechanism file, one dict per trial."""
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files if k != "heading_change"}
    n = next(iter(arrays.values())).shape[0]
    return [{k: v[i] for k, v in arrays.items()} for i in range(n)]


def mechanism_markdown(rows_by_robot: dict[int, list[dict]], trials: dict[int, int]) -> str:
    head = (
        "| legs | trials | measure | windows | Spearman rho [95 % CI] | same sign as the turn "
        "(windows turning > 5°) |\n|---|---|---|---|---|---|\n"
    )
    lines = []
    for n, rows in sorted(rows_by_robot.items()):
        for r in rows:
            if not np.isfinite(r.get("rho", np.nan)):
                continue
            lines.append(
                f"| {n} | {trials[n]} | {r['measure']} | {r['n']} | {r['rho']:+.2f} "
                f"[{r['lo']:+.2f}, {r['hi']:+.2f}] | {r['same_sign']:.0%} "
                f"[{r['same_sign_lo']:.0%}, {r['same_sign_hi']:.0%}] of {r['n_turning']} |"
            )
    return head + "\n".join(lines) + "\n"


def report(out: pathlib.Path, intact: pathlib.Path | None, dest: pathlib.Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    files = {int(p.stem.rsplit("legs", 1)[1]): p for p in out.glob("turning-default-legs*.nc")}
    if intact is not None:  # an intact study's robots replace the ablation's default cell
        files |= {int(p.stem.rsplit("legs", 1)[1]): p for p in intact.glob("intact-legs*.nc")}
    if files:
        datasets = {n: store.load(p) for n, p in sorted(files.items())}
        if datasets:
            figures.heading_figure(datasets, dest / "heading.png")
            figures.paths_figure(datasets, dest / "paths.png")
    mech = {int(p.stem.rsplit("legs", 1)[1]): p for p in out.glob("mechanism-legs*.npz")}
    if mech:
        windows = {n: load_windows(p) for n, p in sorted(mech.items())}
        rows = {n: turning.correlations(w) for n, w in windows.items()}
        trials = {n: len(w) for n, w in windows.items()}
        (dest / "mechanism.md").write_text(mechanism_markdown(rows, trials))
        (dest / "mechanism.json").write_text(json.dumps(rows, indent=1))
        figures.mechanism_figure(windows, dest / "mechanism.png", turning.MEASURES)
        print(mechanism_markdown(rows, trials))
    cell_rows = []
    for c in ablation.CELLS:
        for p in sorted(out.glob(f"turning-{c.name}-legs*.nc")):
            # cells run before the classifier changed read its current classes
            ds = phases.with_current_classes(store.load(p, lazy=False))
            cell_rows.append(cells_table.cell_row(ds, c.name))
    if cell_rows:
        cell_rows.sort(key=lambda r: r["n_legs"])
        (dest / "ablation.md").write_text(cells_table.markdown(cell_rows))
        (dest / "ablation.json").write_text(json.dumps(cell_rows, indent=1))
        figures.ablation_figure(cell_rows, dest / "ablation.png")
        print(cells_table.markdown(cell_rows))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="sweeps/turning.py", description=__doc__.split("\n")[0])
    ap.add_argument("part", choices=("mechanism", "ablation", "report"))
    ap.add_argument("--robots", type=lambda s: split_numbers(s, int), default=(4, 6))
    ap.add_argument("--trials", type=int, default=None, help="mechanism 64, ablation 32")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/turning"))
    ap.add_argument("--intact", type=pathlib.Path, default=None)
    ap.add_argument("--report", type=pathlib.Path, default=pathlib.Path("docs/report/turning"))
    names = [c.name for c in ablation.CELLS]
    ap.add_argument(
        "--cells", type=lambda s: s.split(","), default=names,
        help=f"ablation cells to run, in this order (default: all): {', '.join(names)}",
    )  # fmt: skip
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.part == "mechanism":
        for n in args.robots:
            print(mechanism(n, args.trials or 64, args.out))
    elif args.part == "ablation":
        if unknown := set(args.cells) - set(names):
            ap.error(f"--cells: unknown cell {sorted(unknown)[0]!r}; allowed: {', '.join(names)}")
        by_name = {s.name.removeprefix("turning-"): s for s in ablation.studies(
            tuple(args.robots), args.trials or 32)}  # fmt: skip
        for study in (by_name[c] for c in args.cells):
            t0 = time.perf_counter()
            runner.run_study(study, args.out, progress=False)
            print(f"{study.name}: {time.perf_counter() - t0:.0f} s", flush=True)
    else:
        report(args.out, args.intact, args.report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
