"""Where alpha settles (REPORT.md §9): tables and figures of the long intact trials.

    python sweeps/intact.py --spec sweeps/alpha_long.toml --out results/alpha-long   # the runs
    python sweeps/alpha_long.py results/alpha-long docs/report/alpha-long            # this

Reads every ``alpha-long-legs<n>.nc`` in the results directory and writes ``alpha-long.md``
and ``alpha-long.json`` (per robot: alpha and its error term at 15, 30, 60, 90 and 120 s,
when alpha settles, and claim 3b's reading at 30, 60 and 120 s) and ``alpha-long.png``.
"""

from __future__ import annotations

import json
import pathlib
import sys

if __package__ in (None, ""):  # run as a script: python sweeps/alpha_long.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import numpy as np

from mjx_legs.analysis import alpha, claims
from mjx_legs.presentation import alpha as figures
from mjx_legs.study import store

TIMES = (15.0, 30.0, 60.0, 90.0, 120.0)
NAMES = ("alpha", "steady", "error", "error_stance", "error_swing", "expected_swing", "duty")


def drift_at(w: dict, t: float) -> float:
    """Claim 3b's measure at time t: the median over trials of the relative change of mean
    alpha between the two 3-s windows ending at t (the last two windows of a t-s trial)."""
    k = int(np.argmin(np.abs(w["t_end"] - t)))
    a1, a0 = w["alpha"][:, k], w["alpha"][:, k - 1]
    return float(np.median(np.abs(a1 - a0) / a1))


def robot_summary(n: int, ds) -> tuple[dict, dict]:
    w = alpha.windows(ds)
    settle = alpha.settle_times(w["alpha"], w["t_end"], claims.ALPHA_DRIFT_MAX)
    out = {
        "n_legs": n,
        "trials": int(w["alpha"].shape[0]),
        "seconds": float(w["t_end"][-1]),
        "rows": alpha.at_times(w, TIMES, NAMES),
        "settle_drift_median_s": float(np.median(settle["drift"])),
        "settle_band_median_s": float(np.median(settle["band"])),
        "settle_band_q3_s": float(np.percentile(settle["band"], 75)),
        "drift_3b": {f"{t:.0f}": drift_at(w, t) for t in (30.0, 60.0, 120.0)},
        "rise_30_to_120": float(np.median(w["alpha"][:, -1] / w["alpha"][:, 9] - 1)),
    }
    return out, w


def markdown(summaries: list[dict]) -> str:
    lines = [
        "| legs | trials | t [s] | alpha | steady alpha of the error | error | in stance "
        "| in swing | G in swing | duty |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        for r in s["rows"]:
            lines.append(
                f"| {s['n_legs']} | {s['trials']} | {r['t_end']:.0f} "
                f"| {r['alpha']:.4f} [{r['alpha_q1']:.4f}, {r['alpha_q3']:.4f}] "
                f"| {r['steady']:.4f} | {r['error']:.3f} | {r['error_stance']:.3f} "
                f"| {r['error_swing']:.3f} | {r['expected_swing']:.2f} | {r['duty']:.2f} |"
            )
    lines += [
        "",
        "| legs | alpha settles (3b reading), median | within 5 % of its 120-s value, median "
        "[q3] | 3b drift at 30 / 60 / 120 s | alpha rise 30 -> 120 s |",
        "|---|---|---|---|---|",
    ]
    for s in summaries:
        d = s["drift_3b"]
        lines.append(
            f"| {s['n_legs']} | {s['settle_drift_median_s']:.0f} s "
            f"| {s['settle_band_median_s']:.0f} s [{s['settle_band_q3_s']:.0f} s] "
            f"| {d['30']:.1%} / {d['60']:.1%} / {d['120']:.1%} | {s['rise_30_to_120']:+.1%} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: sweeps/alpha_long.py RESULTS_DIR OUT_DIR", file=sys.stderr)
        return 2
    src, dest = pathlib.Path(argv[0]), pathlib.Path(argv[1])
    files = {int(p.stem.rsplit("legs", 1)[1]): p for p in src.glob("alpha-long-legs*.nc")}
    if not files:
        print(f"sweeps/alpha_long.py: error: no alpha-long-legs*.nc in {src}", file=sys.stderr)
        return 2
    dest.mkdir(parents=True, exist_ok=True)
    summaries, windows = [], {}
    for n, p in sorted(files.items()):
        s, w = robot_summary(n, store.load(p, lazy=False))
        summaries.append(s)
        windows[n] = w
    (dest / "alpha-long.md").write_text(markdown(summaries))
    (dest / "alpha-long.json").write_text(json.dumps(summaries, indent=1))
    figures.figure(windows, dest / "alpha-long.png")
    print(markdown(summaries))
    return 0


if __name__ == "__main__":
    sys.exit(main())
