"""The whole study of model.md §5 in one process: intact, amputation and baselines on every robot.

    python sweeps/paper.py --out results/paper                     # GPU: everything, 4 robots
    python sweeps/paper.py --kinds intact,amputation --out DIR     # the 4 x 700-trial core
    python sweeps/paper.py --preset quick --out results/quick      # the CPU-sized version
    python sweeps/paper.py --preset quick --trials 2 --seconds 1 --out DIR   # a smoke run

Intact and amputation run together through mjx_legs.study.run.run_studies: on each robot their
trials form one table, so they share tiles and calls (on a GPU a call of 512 trials costs
about as much as one of 1024: fewer, fuller calls). The baselines run after them, with their
fixed alpha from the intact results just written. ``--separate`` runs each kind alone, as
the single-kind sweeps do. One tile per robot serves every call (by default the tile of the
intact + amputation call), so each robot compiles ONE program. All robots compile at once at
the start (the engine's compile ahead). With ``JAX_COMPILATION_CACHE_DIR`` set (run.sh sets
it) a second run of the same robots and settings loads the programs instead of compiling
them (JAX's cache and mjx_legs.study.executables).

Prints each call's wall time and each kind's summary table, and writes
``<out>/paper-timing.json`` (wall time per call and in total, tiles, the device and what ran on
it: model, substeps, engine, physics). Rerunning
resumes like every sweep.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

if __package__ in (None, ""):  # run as a script: python sweeps/paper.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import jax

from mjx_legs.analysis import summary
from mjx_legs.core import engines, robots
from mjx_legs.study import compile as cp
from mjx_legs.study import options, presets, schema, store, validation
from mjx_legs.study import plan as pl
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb

# The study parameters this driver sets in every kind (options generated from the schema).
PARAMETERS = ("robots", "seconds", "save_series", "engine", "physics", "trials")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="sweeps/paper.py", description=__doc__.split("\n")[0])
    ap.add_argument("--preset", choices=presets.PRESETS, default="paper")
    ap.add_argument(
        "--kinds", default=",".join(presets.KINDS), help="comma-separated, in this order"
    )
    ap.add_argument("--tile", type=int, help="trials per device and call, for every robot")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/paper"))
    ap.add_argument("--separate", action="store_true", help="run each kind alone (more calls)")
    ap.add_argument(
        "--no-deterministic",
        action="store_true",
        help="GPU: faster kernels (BENCHMARKS.md) whose results differ from run "
        "to run; such a run is never resumed",
    )
    ap.add_argument("--no-progress", action="store_true")
    options.add_parameters(
        ap, only=PARAMETERS, description="Each sets its field in every kind's preset study."
    )
    return ap.parse_args(argv)


def studies(args: argparse.Namespace) -> list[st.Study]:
    """The validated studies of ``args``, in run order (errors before anything compiles)."""
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    for k in kinds:
        if k not in presets.KINDS:
            raise schema.StudyError(
                f"--kinds: {k!r} is not a study kind; one of {', '.join(presets.KINDS)}"
            )
    if "baselines" in kinds and "intact" not in kinds:
        raise schema.StudyError("--kinds: baselines need intact (their fixed alpha comes from it)")
    if "baselines" in kinds and kinds.index("baselines") < kinds.index("intact"):
        raise schema.StudyError("--kinds: intact must run before baselines")
    if args.tile is not None and args.tile < 1:
        raise schema.StudyError(f"--tile = {args.tile}: a whole number >= 1")
    # Each kind's preset with the parameters given, as its own sweep script builds it.
    return [
        validation.validate(options.apply(presets.preset(args.preset, k), args), "command line")
        for k in kinds
    ]


def steps(plan: list[st.Study], separate: bool = False) -> list[list[st.Study]]:
    """The studies in run order, grouped into the calls of runner.run_studies: intact and
    amputation together (one table per robot: fewer, fuller calls), then the baselines, which
    need the intact results first. ``separate``: every study alone."""
    if separate:
        return [[s] for s in plan]
    first = [s for s in plan if s.name != "baselines"]
    rest = [[s] for s in plan if s.name == "baselines"]
    return ([first] if first else []) + rest


def shared_tiles(groups: list[list[st.Study]], tile: int | None) -> dict[int, int]:
    """{n_legs: tile}: ``tile``, or per robot the tile of its largest call of studies that
    are not baselines (the baselines take it too, so one program serves every call)."""
    sizes = {}
    for group in groups:
        if group[0].name == "baselines" and len(groups) > 1:
            continue
        for n in group[0].robots:
            sizes[n] = max(sizes.get(n, 0), sum(len(tb.expand(s, n)) for s in group))
    if tile:
        return {n: tile for n in sizes}
    device = jax.local_devices()[0]
    settings = groups[0][0].settings()
    return {
        n: pl.choose_tile(robots.load_robot(n), settings, size, device) for n, size in sizes.items()
    }


def robot_timing(paths: dict) -> dict[int, dict]:
    """{n_legs: compile_wait_s, run_s, program} of this process, from the results files
    (empty for a robot whose results were already on disk)."""
    names = ("compile_wait_s", "run_s", "program")
    out = {}
    for n, path in paths.items():
        attrs = store.read_attrs(path)
        out[n] = {k: attrs[k] for k in names if k in attrs}
    return out


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        plan = studies(args)
    except schema.StudyError as e:
        print(f"sweeps/paper.py: error: {e}", file=sys.stderr)
        return 2
    if not args.no_deterministic:
        cp.request_deterministic_gpu()  # before the first device is touched (choose_tile)
    groups = steps(plan, args.separate)
    tiles = shared_tiles(groups, args.tile)
    print("tiles: " + ", ".join(f"{n} legs {t}" for n, t in tiles.items()), flush=True)
    head = plan[0]
    platform, device = engines.get(head.engine).hardware()
    timing = dict(
        device=device,
        platform=platform,
        # what the wall time is of: the groups' models, the settings every kind shares
        study=dict(
            model=",".join(sorted({g.model for s in plan for g in s.groups})),
            substeps=head.substeps,
            engine=head.engine,
            physics=head.physics,
            robots=list(head.robots),
        ),
        tiles=tiles,
        kinds={},
        total_s=0.0,
    )
    t_start = time.perf_counter()
    for group in groups:
        t0 = time.perf_counter()
        if group[0].name == "baselines":
            s = group[0]
            alpha = runner.fixed_alpha_reference(s, args.out, args.out)
            group = [presets.with_fixed_alpha(s, alpha)]
        name = "+".join(s.name for s in group)

        def chunk_done(n_legs, chunk, name=name):  # a timeline that survives a killed run
            at = time.perf_counter() - t_start
            print(f"  {name} {n_legs} legs: chunk {chunk} written at {at:.1f} s", flush=True)

        paths = runner.run_studies(group, args.out, tile=tiles, progress=not args.no_progress,
                                   on_chunk=chunk_done,
                                   deterministic=not args.no_deterministic)  # fmt: skip
        wall = time.perf_counter() - t0
        trials = {n: sum(len(tb.expand(s, n)) for s in group) for n in group[0].robots}
        first = paths[group[0].name]  # studies run together share their timing attributes
        timing["kinds"][name] = dict(wall_s=wall, trials=trials, robots=robot_timing(first))
        timing["total_s"] = time.perf_counter() - t_start
        print(f"\n{name}: {sum(trials.values())} trials in {wall:.1f} s")
        for s in group:
            print(f"{s.name}:")
            print(summary.format_table(summary.summarize_files(paths[s.name])), flush=True)
        args.out.mkdir(parents=True, exist_ok=True)  # after every call: a cut run keeps it
        (args.out / "paper-timing.json").write_text(json.dumps(timing, indent=1))
    print(f"\npaper study ({', '.join(timing['kinds'])}): {timing['total_s']:.1f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
