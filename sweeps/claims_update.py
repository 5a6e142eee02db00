"""Measure some claim parts again on new results and update a claims table in place.

    python sweeps/claims_update.py docs/report/claims.json --parts 3b \
        --intact results/alpha-long/alpha-long-legs4.nc results/alpha-long/alpha-long-legs6.nc
    python sweeps/claims_update.py docs/report/claims.json --parts 2,4a \
        --intact results/intact-c/intact-legs8.nc ... --amputation results/amputation-c/...

Each part named (``3b``, ``4a``, ``2`` for a claim of one part) is measured on the results files
given (intact, amputation, baselines; each file's robot from its attributes) on every robot
they measure it on; every other row of the table stays as it is, with its ``source``. The
aggregate verdicts are recomputed, and the explanations of the claims that changed are written
anew from the new results (mjx_legs.analysis.explain). Writes the JSON and ``claims.md`` beside
it.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

if __package__ in (None, ""):  # run as a script: python sweeps/claims_update.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjx_legs.analysis import claims, explain, phases
from mjx_legs.study import store

KINDS = ("intact", "amputation", "baselines")


def _part(text: str) -> tuple[int, str]:
    """'4a' -> (4, 'a'); '2' -> (2, '')."""
    digits = "".join(c for c in text if c.isdigit())
    letter = text[len(digits) :]
    if not digits or int(digits) not in claims.STATEMENTS:
        raise argparse.ArgumentTypeError(f"{text!r}: a claim part like 4a, 3b or 2")
    if (int(digits), letter) not in {(p.claim, p.letter) for p in claims.PARTS}:
        raise argparse.ArgumentTypeError(f"{text!r}: no such part in the claims table")
    return int(digits), letter


def _nan(row: dict) -> dict:
    """JSON's null back to NaN for the numbers a row holds."""
    return {k: (math.nan if v is None and k in ("value", "ci_low", "ci_high") else v)
            for k, v in row.items()}  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="sweeps/claims_update.py", description=__doc__.split("\n")[0])
    ap.add_argument("table", type=pathlib.Path, help="a claims.json to update in place")
    ap.add_argument("--parts", required=True, type=lambda s: [_part(x) for x in s.split(",")])
    for kind in KINDS:
        ap.add_argument(f"--{kind}", nargs="*", type=pathlib.Path, default=[])
    ap.add_argument(
        "--reclassify", action="store_true",
        help="classify each file's gaits again from its stored phase matrices with the current "
        "classifier (files made before the classifier changed)",
    )  # fmt: skip
    args = ap.parse_args(argv)
    results: dict[int, dict] = {}
    for kind in KINDS:
        for path in getattr(args, kind):
            ds = store.load(path, lazy=False)
            ds = phases.with_current_classes(ds) if args.reclassify else ds
            results.setdefault(int(ds.attrs["n_legs"]), {})[kind] = ds
    if not results:
        ap.error("no results files given")
    previous = [_nan(r) for r in json.loads(args.table.read_text())]
    new = claims.evaluate(results)
    rows = claims.update(previous, new, args.parts)
    changed = {c for c, _ in args.parts}
    reasons = explain.explain(rows, results)
    kept = {r["claim"]: r.get("explanation", "") for r in previous if r["kind"] == "claim"}
    for r in rows:
        if r["kind"] == "claim":
            r["explanation"] = (
                " ".join(reasons.get(r["claim"], [])) if r["claim"] in changed else kept[r["claim"]]
            )
    text = json.dumps(rows, indent=1, default=str)
    store.atomic_write(args.table, lambda tmp: pathlib.Path(tmp).write_text(text))
    md = args.table.with_name("claims.md")
    store.atomic_write(md, lambda tmp: pathlib.Path(tmp).write_text(claims.to_markdown(rows)))
    for r in rows:
        if r["kind"] == "part" and (r["claim"], r["part"]) in args.parts:
            print(f"{r['claim']}{r['part']} {r['robot']} legs: {r['text']} -> {r['verdict']} "
                  f"({r['source']})")  # fmt: skip
    print("overall:", claims.verdicts(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
