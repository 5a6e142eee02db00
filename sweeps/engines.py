"""The same intact study on MJX and on the C engine, side by side, with confidence intervals.

    python sweeps/engines.py --robots 4,6 --trials 64 --out results/engines      # runs both
    python sweeps/engines.py --robots 4,6,8,20 --trials 200 --out results/engines \\
        --from mjx=results/paper-gpu --from c=results/paper-c                  # reads both

Per robot, the paper preset's intact study (30 s, the default model) with ``--trials`` trials
runs on each engine into ``<out>/<engine>/`` (resumable, like every sweep), or is read from a
directory given with ``--from ENGINE=DIR`` (``intact-legs<n>.nc`` there; nothing runs, and the
file must hold the same trials: the same per-trial parameters, hence the same keys). Then
:func:`mjx_legs.analysis.engines.compare` sets the two side by side: fractions walking forward
and per gait class, mean walking speed, duty factor and alpha, the gait-formed time, each with
its 95 % interval and the interval of the difference. Prints the table and writes
``<out>/engines.md`` and ``<out>/engines.json``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

if __package__ in (None, ""):  # run as a script: python sweeps/engines.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjx_legs.analysis import engines as en
from mjx_legs.core import robots
from mjx_legs.core.engines import ENGINES  # the two engines compared: mjx, c
from mjx_legs.study import presets, store, validation
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="sweeps/engines.py", description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="4,6", help="leg counts, e.g. 4,6,8,20")
    ap.add_argument("--trials", type=int, default=64, help="intact trials per robot")
    ap.add_argument("--seconds", type=float, default=30.0, help="trial length [s]")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/engines"))
    ap.add_argument(
        "--from",
        dest="sources",
        action="append",
        default=[],
        metavar="ENGINE=DIR",
        help="read this engine's results from DIR instead of running it (repeatable)",
    )
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        a.robots = [robots.validate_leg_count(int(x)) for x in a.robots.split(",") if x.strip()]
    except ValueError as e:
        ap.error(f"--robots {a.robots!r}: {e}")
    if a.trials < 2:
        ap.error(f"--trials {a.trials}: at least 2 (an interval needs two trials)")
    a.dirs = {}
    for item in a.sources:
        engine, eq, where = item.partition("=")
        if not eq or engine not in ENGINES:
            ap.error(f"--from {item!r}: ENGINE=DIR with ENGINE one of {', '.join(ENGINES)}")
        a.dirs[engine] = pathlib.Path(where)
    return a


def study(engine: str, args: argparse.Namespace) -> st.Study:
    """The intact study both engines run: the paper preset with ``--trials`` and ``--robots``."""
    s = presets.preset("paper", "intact", robots=tuple(args.robots), seconds=args.seconds,
                       engine=engine)  # fmt: skip
    return validation.validate(st.override(s, group=dict(trials=args.trials)), "command line")


def results(engine: str, args: argparse.Namespace) -> dict[int, pathlib.Path]:
    """{n_legs: results file} of ``engine``: read from ``--from`` (checked to exist), or run."""
    s = study(engine, args)
    if engine in args.dirs:
        paths = {n: store.result_path(args.dirs[engine], s.name, n) for n in args.robots}
        if missing := [str(p) for p in paths.values() if not p.exists()]:
            raise FileNotFoundError(f"--from {engine}: no results file {', '.join(missing)}")
        return paths
    return runner.run_study(s, args.out / engine, progress=not args.no_progress)


def main(argv=None) -> int:
    args = parse_args(argv)
    for e in ENGINES:
        study(e, args)  # every error before anything runs
    paths = {e: results(e, args) for e in ENGINES}
    rows = []
    for n in args.robots:
        a, b = (store.load(paths[e][n], lazy=False) for e in ENGINES)
        want = study("mjx", args).groups[0].trials
        if a.sizes["trial"] != want or b.sizes["trial"] != want:
            print(f"error: {n} legs: {a.sizes['trial']} / {b.sizes['trial']} trials in the "
                  f"files, --trials {want}", file=sys.stderr)  # fmt: skip
            return 2
        try:
            rows += en.compare(a, b, ENGINES)
        except en.TrialsDiffer as e:
            print(f"error: {n} legs: the two engines' files hold other trials ({e})",
                  file=sys.stderr)  # fmt: skip
            return 2
        for e, ds in zip(ENGINES, (a, b), strict=True):
            print(f"{n} legs, {e}: {ds.attrs.get('device_kind') or ds.attrs.get('platform')}, "
                  f"{ds.sizes['trial']} trials")  # fmt: skip
    table = en.format_table(rows, ENGINES)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "engines.md").write_text(table + "\n")
    sources = {e: {n: str(p) for n, p in paths[e].items()} for e in ENGINES}
    (args.out / "engines.json").write_text(json.dumps(dict(rows=rows, files=sources), indent=1))
    print(f"wrote {args.out / 'engines.md'} and engines.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
