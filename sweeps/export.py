"""Per-trial metrics of a results directory as small CSV files (for docs/report/).

    python sweeps/export.py results/paper docs/report/paper

Writes ``<out>/<study>-trials.csv`` for every study in the results directory: one row per
trial and robot, with the trial's coordinates (group, model, pattern, ...), every scalar
metric and the leg means of per-leg metrics (mjx_legs.study.store.trials_csv).
"""

from __future__ import annotations

import pathlib
import re
import sys

if __package__ in (None, ""):  # run as a script: python sweeps/export.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjx_legs.study import store

RESULT = re.compile(r"^(?P<study>.+)-legs(?P<n>\d+)\.nc$")


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python sweeps/export.py RESULTS_DIR OUT_DIR", file=sys.stderr)
        return 2
    results, out = pathlib.Path(args[0]), pathlib.Path(args[1])
    studies: dict[str, list[pathlib.Path]] = {}
    for p in sorted(results.glob("*-legs*.nc"), key=lambda p: (p.name.split("-legs")[0], p)):
        if m := RESULT.match(p.name):
            studies.setdefault(m["study"], []).append(p)
    if not studies:
        print(f"sweeps/export.py: error: no results files in {results}", file=sys.stderr)
        return 2
    for name, paths in studies.items():
        paths.sort(key=lambda p: int(RESULT.match(p.name)["n"]))
        print("wrote", store.trials_csv(paths, out / f"{name}-trials.csv"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
