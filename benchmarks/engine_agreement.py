"""MJX against the C engine on the closed loop: for how many ticks the two engines agree.

    python benchmarks/engine_agreement.py                   # the four robots, default model
    python benchmarks/engine_agreement.py --robots 4,6 --seconds 4 --out agreement.json

Each robot runs the same trials (intact, adaptive, the study's rates; noise and pose jitter off,
so the only differences are the engines' own) on MJX (float32, one compiled program) and on the
C engine (float64). Per trial it reports the first tick at which the root position differs by
more than ``--pos-tol`` [m] or a CPG output by more than ``--o-tol``: contact dynamics are
chaotic, so any round-off difference grows, and the question is how long the engines compute
the same trial. Friction varies per trial (0.9, 1.0, 1.1) so the trials differ.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys

if __package__ in (None, ""):  # run as a script: python benchmarks/engine_agreement.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import jax
import numpy as np

from benchmarks.c_engine import first_disagreement
from mjx_legs.core import engines, models, robots
from mjx_legs.core import loop as lp

FRICTIONS = (0.9, 1.0, 1.1)


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="benchmarks/engine_agreement.py",
                                 description=__doc__.split("\n")[0])  # fmt: skip
    ap.add_argument("--robots", default="4,6,8,20")
    ap.add_argument("--model", default=models.DEFAULT_MODEL)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--pos-tol", type=float, default=1e-3, help="[m] root position")
    ap.add_argument("--o-tol", type=float, default=1e-2, help="CPG outputs")
    ap.add_argument("--out", type=pathlib.Path, default=None)
    a = ap.parse_args(argv)
    a.robots = [robots.validate_leg_count(int(x)) for x in a.robots.split(",")]
    models.resolve(a.model)
    return a


def compare(n_legs: int, model: str, seconds: float, pos_tol: float, o_tol: float) -> dict:
    m = models.resolve(model)
    robot = robots.load_robot(n_legs, m.body, m.pairs_per_segment)
    settings = lp.Settings(seconds=seconds)
    p = lp.default_params(robot, noise_std=0.0, sensing=models.sensing_params(m.sensing))
    params = jax.tree.map(lambda x: np.stack([x] * len(FRICTIONS)), p)
    params = dataclasses.replace(params, friction=np.asarray(FRICTIONS, np.float32))
    keys = jax.vmap(jax.random.key)(np.arange(len(FRICTIONS)))
    mjx_rec = engines.get("mjx").run_trials(robot, settings, params, keys)
    c_rec = engines.get("c").run_trials(robot, settings, params, keys, workers=1)
    pos = first_disagreement(np.asarray(mjx_rec.pos), c_rec.pos, pos_tol)
    o = first_disagreement(np.asarray(mjx_rec.o), c_rec.o, o_tol)
    ticks = np.minimum(pos, o)
    return {
        "robot": n_legs,
        "model": model,
        "substeps": settings.substeps,
        "servo_scheme": settings.servo_scheme,
        "records": settings.n_records,
        "agree_ticks": ticks.tolist(),
        "pos_ticks": pos.tolist(),
        "o_ticks": o.tolist(),
        "max_pos_diff_first_s": float(np.abs(np.asarray(mjx_rec.pos) - c_rec.pos)[:, :27].max()),
    }


def main(argv=None) -> int:
    a = parse_args(argv)
    rows = []
    print(f"| robot | model | records | ticks agreeing (pos {a.pos_tol} m, o {a.o_tol}), "
          "per trial | max root-position difference in the first second [m] |")  # fmt: skip
    print("|---|---|---|---|---|")
    for n in a.robots:
        r = compare(n, a.model, a.seconds, a.pos_tol, a.o_tol)
        rows.append(r)
        print(f"| {n} | {a.model} | {r['records']} | {', '.join(map(str, r['agree_ticks']))} | "
              f"{r['max_pos_diff_first_s']:.1e} |", flush=True)  # fmt: skip
    if a.out:
        a.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
