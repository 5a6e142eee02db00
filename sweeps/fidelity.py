"""The fidelity ablation (mjx_legs.study.fidelity): as_written + one lab ingredient at a time, and
lab - one ingredient at a time, and the default model, intact adaptive trials on every robot.

    python sweeps/fidelity.py --preset quick --out results/fidelity      # smoke run, 4 legs
    python sweeps/fidelity.py --preset cpu --out results/fidelity        # C engine: 4, 6 x 16
    python sweeps/fidelity.py --preset paper --out results/fidelity      # GPU: 4 robots x 64

Runs one study (every cell at the default physics; on MJX one compiled program per robot),
resumable like every sweep, then writes ``<out>/fidelity.md`` (the
table), ``fidelity.json`` (its rows), ``fidelity.png`` (cells x robots: fraction in the
expected gait, and speed), ``fidelity-diagrams.png`` (stance/swing of a few trials) and
``fidelity-trials-legs<N>.csv`` (per-trial scalar metrics).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

if __package__ in (None, ""):  # run as a script: python sweeps/fidelity.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjx_legs.analysis import fidelity as table
from mjx_legs.presentation import fidelity as figures
from mjx_legs.study import compile as cp
from mjx_legs.study import fidelity, options, schema, store, validation
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="sweeps/fidelity.py", description=__doc__.split("\n")[0])
    ap.add_argument("--preset", choices=tuple(fidelity.PRESETS), default="quick")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/fidelity"))
    ap.add_argument("--no-deterministic", action="store_true", help="GPU: faster kernels")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument(
        "--table-only", action="store_true", help="run nothing: tabulate the results in --out"
    )
    options.add_parameters(
        ap,
        only=PARAMETERS,
        description="Each sets its field in every cell (default: the preset's).",
    )
    return ap.parse_args(argv)


# The study parameters this sweep sets in every cell (options generated from the schema).
PARAMETERS = ("robots", "trials", "seconds", "seed", "engine")


def build(args: argparse.Namespace) -> list[st.Study]:
    """The validated studies of ``args`` (errors before anything compiles)."""
    return [
        validation.validate(options.apply(s, args), "command line")
        for s in fidelity.studies(args.preset)
    ]


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        plan = build(args)
    except schema.StudyError as e:
        print(f"sweeps/fidelity.py: error: {e}", file=sys.stderr)
        return 2
    paths, t0 = [], time.perf_counter()
    if args.table_only:
        paths = [
            p
            for s in plan
            for n in s.robots
            if (p := store.result_path(args.out, s.name, n)).exists()
        ]
        if not paths:
            print(f"sweeps/fidelity.py: error: no results in {args.out}", file=sys.stderr)
            return 2
    else:
        if not args.no_deterministic:
            cp.request_deterministic_gpu()
        for study in plan:
            files = runner.run_study(study, args.out, progress=not args.no_progress,
                                     deterministic=not args.no_deterministic)  # fmt: skip
            paths += list(files.values())
            print(f"{study.name}: done at {time.perf_counter() - t0:.1f} s", flush=True)
    rows = table.table(paths)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fidelity.md").write_text(table.markdown(rows))
    (args.out / "fidelity.json").write_text(json.dumps(rows, indent=1))
    figures.figure(rows, args.out / "fidelity.png")
    figures.diagram_figure(paths, args.out / "fidelity-diagrams.png")
    for n in sorted({r["n_legs"] for r in rows}):
        mine = [p for p in paths if p.name.endswith(f"-legs{n}.nc")]
        store.trials_csv(mine, args.out / f"fidelity-trials-legs{n}.csv")
    print(table.markdown(rows))
    print(f"fidelity ablation: {time.perf_counter() - t0:.1f} s in all; written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
