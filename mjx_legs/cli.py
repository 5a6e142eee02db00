"""Command line: ``mjx-legs walk`` (a few trials, summary + figure), ``study``, ``report``,
``video``.

Every argument is validated before anything is compiled: a bad value fails in milliseconds
with a message naming it, not after a minute of XLA compilation.
"""

# The sweep scripts (sweeps/intact.py, ...) enter through sweep_main, `mjx-legs study` through
# the same run_sweep. Every subcommand's module is imported explicitly: a broken import fails
# loudly instead of silently dropping its subcommand.

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from collections.abc import Sequence

import jax
import numpy as np

from mjx_legs.analysis import summary
from mjx_legs.core import engines, gaits, robots
from mjx_legs.presentation import plots, report, video
from mjx_legs.study import compile as cp
from mjx_legs.study import options, presets, schema
from mjx_legs.study import plan as pl
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb

# --- mjx-legs walk ----------------------------------------------------------------------------

WALK = presets.trial_study_base("walk")


def _add_walk(sub):
    p = sub.add_parser(
        "walk",
        help="run a few closed-loop trials on each robot given; print a summary, write a figure",
        description="Trial i is trial i of a one-group study with the options given (the same "
        "schema and expansion as every study): its parameters and its JAX key "
        "fold_in(key(seed), i). It runs through the study program, padded to the engine's tile.",
    )
    options.add_trial_arguments(p, WALK)
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/walk"))
    p.set_defaults(func=walk)


def walk(args) -> int:
    """``mjx-legs walk``: the trials of the one-group study of the options
    (options.trial_study) on each of its robots, run as the study runner runs them: by the
    study program (compile.program), or by an engine without one (the C engine) through its
    run_trials (compile.run_trials_engine)."""
    study = options.trial_study(args)  # every check happens before jax compiles anything
    settings = study.settings()
    engine = engines.get(study.engine)
    devices = jax.local_devices()[:1]
    where = f"{engine.label} on {engine.hardware(devices)[1]}"
    args.out.mkdir(parents=True, exist_ok=True)
    g = study.groups[0]
    for n in study.robots:
        table = tb.expand(study, n)
        robot = robots.load_set(n, table.variants)
        t0 = time.perf_counter()
        if engine.study_program:
            plan = pl.make_plan(robot, settings, len(table), devices)
            exe = cp.compile_program(robot, settings, table, plan.tile, devices, "device")
            t_compile = time.perf_counter() - t0
            t0 = time.perf_counter()
            out = cp.run_trials(exe, table, table.trial, plan, devices, series=table.trial)
        else:  # e.g. MuJoCo's C engine: nothing to compile but the controllers
            t_compile = 0.0
            out = cp.run_trials_engine(engine, robot, settings, table, table.trial,
                                       series=table.trial)  # fmt: skip
        t_run = time.perf_counter() - t0
        steps = len(table) * settings.n_ticks * settings.substeps
        names = robot.leg_names
        print(
            f"{n}-legged robot, model {g.model}, {len(table)} trial(s) x {study.seconds:g} s, "
            f"mode {g.mode}; compile {t_compile:.1f} s, run {t_run:.1f} s "
            f"({steps / t_run:,.0f} physics steps/s, {where})"
        )
        summaries = []
        for i in range(len(table)):
            m = {k[2:]: v[i] for k, v in out.items() if k.startswith("m.")}
            summaries.append(_summary(m, names, _amputation_time(table, i)))
            print(f"\ntrial {i} (seed {study.seed}, key {i}):\n" + summaries[-1]["text"])
        fig = plots.trial_figure(
            settings.record_times(),
            {k: out[f"s.{k}"][0] for k in ("alpha", "contact", "active", "o")},
            names,
            _amputation_time(table, 0),
            title=f"{n} legs, trial 0, mode {g.mode}",
        )
        png = args.out / f"walk-{n}legs.png"
        fig.savefig(png, dpi=120)
        (args.out / f"walk-{n}legs.json").write_text(
            json.dumps([{k: v for k, v in s.items() if k != "text"} for s in summaries], indent=1)
        )
        print(f"\nwrote {png}")
    return 0


def _amputation_time(table: tb.TrialTable, i: int) -> float | None:
    """[s] trial i's amputation time, None when it disables no leg."""
    return float(table.amputation_time[i]) if table.n_amputated[i] > 0 else None


def _summary(m: dict, names, amputation_time) -> dict:
    def deg(x):
        return " ".join(f"{n}:{v:+4.0f}" for n, v in zip(names, np.degrees(x), strict=True))

    def fmt_time(x):
        return "never" if not np.isfinite(x) else f"{x:.1f} s"

    # (label, metric, unit, format, what) of the speed lines, windows "pre" and "end"
    motion = (
        ("walking speed", "walk_speed", "m/s", "+.3f", " (along the body's heading)"),
        ("net speed", "speed", "m/s", "+.3f", " (along the initial heading)"),
        ("turn rate", "turn_rate", "deg/s", "+.1f", " (> 0: left)"),
    )

    def motion_lines(windows):
        return [
            f"  {label:<15}"
            + ", ".join(f"{w} {m[f'{key}_{k}']:{f}} {unit}" for k, w in windows.items())
            + what
            for label, key, unit, f, what in motion
        ]

    out = {f"{key}_{k}": float(m[f"{key}_{k}"]) for _, key, *_ in motion for k in ("pre", "end")}
    out |= {
        "gait_time": float(m["gait_time"]),
        "gait_pre": gaits.GAIT_CLASSES[int(m["gait_class_pre"])],
        "gait_end": gaits.GAIT_CLASSES[int(m["gait_class_end"])],
        "alpha_pre": m["alpha_pre"].round(4).tolist(),
        "alpha_end": m["alpha_end"].round(4).tolist(),
        "phase_pre_deg": np.degrees(m["rel_phase_pre"][0]).round(1).tolist(),
        "phase_end_deg": np.degrees(m["rel_phase_end"][0]).round(1).tolist(),
        "fell": bool(m["fell"]),
        "diverged": bool(m["diverged"]),
    }
    lines = []
    if amputation_time is not None:
        out["readapt_time"] = float(m["readapt_time"])
        lines += motion_lines({"pre": "before amputation", "end": "last 3 s"}) + [
            f"  gait formed    {fmt_time(m['gait_time'])} ({out['gait_pre']}); "
            f"re-formed {fmt_time(m['readapt_time'])} after the amputation ({out['gait_end']})",
        ]
    else:
        lines += motion_lines({"end": "last 3 s"}) + [
            f"  gait formed    {fmt_time(m['gait_time'])}; gait at the end: {out['gait_end']}",
        ]
    out["heading_change_deg"] = float(np.degrees(m["heading_change"]))
    lines += [
        f"  heading        {out['heading_change_deg']:+.0f} deg over the trial (unwrapped: a "
        "full circle is 360; > 0: left)",
        f"  alpha (last 3 s{' before amputation' if amputation_time is not None else ''}): "
        + " ".join(f"{n}:{a:.4f}" for n, a in zip(names, m["alpha_pre"], strict=True)),
        f"  phase lag behind {names[0]} [deg], last 3 s: {deg(m['rel_phase_end'][0])}",
        "  duty factor, last 3 s: "
        + " ".join(f"{n}:{d:.2f}" for n, d in zip(names, m["duty_end"], strict=True)),
    ]
    if out["fell"] or out["diverged"]:
        lines.append(f"  FLAGGED: fell={out['fell']} diverged={out['diverged']}")
    out["text"] = "\n".join(lines)
    return out


# --- mjx-legs study and the sweep scripts -----------------------------------------------------


def _add_study(sub) -> None:
    """``mjx-legs study --kind intact|amputation|baselines``."""
    p = sub.add_parser("study", help="run a study (intact, amputation or baselines)")
    p.add_argument("--kind", choices=presets.KINDS, default="intact")
    options.add_arguments(p, "all")  # every sweep option; those of other kinds are ignored
    p.set_defaults(func=lambda args: run_sweep(args.kind, args, p))


def sweep_main(kind: str, argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sweeps/<kind>.py``: parse options, run, print the summary table."""
    parser = argparse.ArgumentParser(
        prog=f"sweeps/{kind}.py", description=f"The {kind} study of docs/model.md §5 (mjx_legs)."
    )
    options.add_arguments(parser, kind)
    args = parser.parse_args(argv)
    return run_sweep(kind, args, parser)


def run_sweep(
    kind: str,
    args: argparse.Namespace,
    parser: argparse.ArgumentParser,
    study: st.Study | None = None,
) -> int:
    """Run a parsed sweep (also used by ``mjx-legs study``); prints the summary table.

    study: the validated study to run (default: the one of the options, options.from_args);
    ``args`` gives the run options (--out, --chunk-size, --tile, --no-progress, --intact, ...).
    """
    try:
        study = study if study is not None else options.from_args(kind, args)
        opts = dict(chunk_size=args.chunk_size, tile=args.tile, progress=not args.no_progress)
        if kind == "baselines" and st.unresolved(study):
            alpha = runner.fixed_alpha_reference(
                study, args.out, args.intact, args.reference_trials, args.preset, **opts
            )
            study = presets.with_fixed_alpha(study, alpha)
            print(
                "fixed alpha (mean converged alpha of intact runs): "
                + ", ".join(f"{n} legs {a:.4f}" for n, a in alpha.items())
            )
        paths = runner.run_study(study, args.out, **opts)
    except (schema.StudyError, FileNotFoundError) as e:
        parser.exit(2, f"{parser.prog}: error: {e}\n")
    if jax.process_index() == 0:
        print(summary.format_table(summary.summarize_files(paths)))
    return 0


# --- mjx-legs ---------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mjx-legs", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_walk(sub)
    _add_study(sub)
    report.add_cli(sub)
    video.add_cli(sub)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:
        parser.exit(2, f"mjx-legs {args.command}: error: {e}\n")


if __name__ == "__main__":
    sys.exit(main())
