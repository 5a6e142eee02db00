"""Relative phases of the legs of every intact study in a results directory: figures and a table.

    python sweeps/phases.py results/intact-c results/phases

Reads every ``intact-legs<n>.nc`` in RESULTS_DIR (only reads it) and writes to OUT_DIR:
``phases-histograms.png`` (neighbour lag per side, contralateral offset, per robot),
``phases-along-body.png`` (the neighbour lag along the body, per side), ``phases-in-time.png``
(one saved trial's lags in successive 2-cycle windows after its gait formed),
``phases.json`` (:func:`mjx_legs.analysis.phases.summary` per robot) and ``phases.md`` (the
same numbers as a table). Angles in degrees, [25 %, 50 %, 75 %] circular quartiles.
"""

from __future__ import annotations

import json
import pathlib
import re
import sys

if __package__ in (None, ""):  # run as a script: python sweeps/phases.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjx_legs.analysis import phases
from mjx_legs.presentation import phases as figures
from mjx_legs.study import store

RESULT = re.compile(r"^intact-legs(?P<n>\d+)\.nc$")


def _q(x) -> str:
    """[q25, median, q75] -> 'median [q25, q75]'."""
    return f"{x[1]:+.0f} [{x[0]:+.0f}, {x[2]:+.0f}]" if x else "-"


def _s(x) -> str:
    """[q25, median, q75] [s] -> 'median [q25, q75]'."""
    return f"{x[1]:.1f} [{x[0]:.1f}, {x[2]:.1f}]" if x else "-"


def _classes(f: dict) -> str:
    return ", ".join(f"{k} {v:.0%}" for k, v in f.items())


def markdown(summaries: dict[int, dict]) -> str:
    """The table of ``phases.md``: one row per robot, then the lag along the body."""
    lines = [
        "# Relative phases of the intact studies",
        "",
        "Angles in degrees, median [25 %, 75 %] (circular), last 3 s of each trial. Neighbour "
        "lag = theta_behind - theta_front (> 0: the wave runs to the front); contralateral "
        "offset = theta_R - theta_L per segment. Bands: forward / backward = |lag| in "
        "[22.5°, 157.5°], near 0 / near 180 = outside it. Sides: what each side does "
        "(analysis.phases.side_patterns: a forward or backward metachronal wave, a neighbour "
        "pair in phase, a reversal of direction along the side, alternating, irregular lags). "
        "Spread = largest deviation of a "
        "side's neighbour lag from the side's mean lag; trend = slope of the lag along the "
        "side [deg per pair]; in time = over 2-cycle windows of the saved series after the "
        "gait formed (wander: largest deviation of a pair's window lag from its mean; drift: "
        "last window minus first; formed: the gait-formed time; settled: the first window "
        "from which every later one's lags and offsets stay within 22.5° of the last's).",
        "",
        "| robot | trials | neighbour lag | L | R | bands fwd/bwd/0/180 | sides | contralateral "
        "| abs(L - R) side lag | spread | trend | wander (series) | drift | formed [s] "
        "| settled [s] | classes stored "
        "| classes now |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n, s in sorted(summaries.items()):
        b = s["lag_bands"]
        bands = "/".join(f"{b.get(k, 0):.0%}" for k in ("forward", "backward", "near_0", "near_pi"))
        t = s.get("in_time", {})
        lines.append(
            f"| {n} | {s['trials']} | {_q(s['ipsi_lag'])} | {_q(s['ipsi_lag_by_side']['L'])} | "
            f"{_q(s['ipsi_lag_by_side']['R'])} | {bands} | {_classes(s['side_patterns'])} | "
            f"{_q(s['contra'])} | "
            f"{_q(s['side_lag_difference'])} | {_q(s['side_spread'])} | {_q(s['side_trend'])} | "
            f"{_q(t.get('lag_wander'))} ({t.get('series', 0)}) | {_q(t.get('lag_drift_abs'))} | "
            f"{_s(t.get('gait_time'))} | {_s(t.get('settled_time'))} | "
            f"{_classes(s['classes_stored'])} | {_classes(s['classes_reclassified'])} |"
        )
    lines += ["", "## Neighbour lag along the body (median [25 %, 75 %] over trials)", ""]
    for n, s in sorted(summaries.items()):
        pairs = list(s["along_body"]["L"])
        lines += [
            f"### {n} legs",
            "",
            "| side | " + " | ".join(pairs) + " |",
            "|---|" + "---|" * len(pairs),
        ]
        for side, per in s["along_body"].items():
            cells = " | ".join(f"{v[1]:+.0f} [{v[0]:+.0f}, {v[2]:+.0f}]" for v in per.values())
            lines.append(f"| {side} | {cells} |")
        lines += [
            "",
            "Stored -> reclassified: " + ", ".join(f"{k} {v}" for k, v in s["transitions"].items()),
            "",
        ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python sweeps/phases.py RESULTS_DIR OUT_DIR", file=sys.stderr)
        return 2
    results, out = pathlib.Path(args[0]), pathlib.Path(args[1])
    paths = {int(m["n"]): p for p in results.glob("intact-legs*.nc") if (m := RESULT.match(p.name))}
    if not paths:
        print(f"sweeps/phases.py: error: no intact-legs*.nc in {results}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    tables, alongs, times, summaries = {}, {}, {}, {}
    for n, path in sorted(paths.items()):
        ds = store.load(path, lazy=False)
        tables[n] = phases.phase_table(ds)
        alongs[n] = phases.along_body(tables[n])
        if "o" in ds and ds.sizes.get("series", 0) > 0:
            times[n] = phases.lag_in_time(ds)
        summaries[n] = phases.summary(ds)
        print(f"{path}: {n} legs, {ds.sizes['trial']} trials")
    written = []
    for name, fig in (
        ("phases-histograms.png", figures.phase_histograms(tables)),
        ("phases-along-body.png", figures.lag_along_body(alongs)),
        *([("phases-in-time.png", figures.lag_in_time(times))] if times else []),
    ):
        fig.savefig(out / name, dpi=120)
        written.append(out / name)
    (out / "phases.json").write_text(json.dumps(summaries, indent=1, sort_keys=True) + "\n")
    (out / "phases.md").write_text(markdown(summaries))
    for p in [*written, out / "phases.json", out / "phases.md"]:
        print("wrote", p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
