"""What a physics setting costs per trial: wall seconds per simulated 30 s trial on each engine.

    python benchmarks/step_cost.py                         # 4 and 6 legs, CPU, both engines
    python benchmarks/step_cost.py --robots 4,6,8,20 --engines c --out cost.json

For each robot and physics setting (servo scheme and substeps per tick), the same intact trials
of the default model run through each engine's ``run_trials`` (:mod:`mjx_legs.core.engines`):
on the C engine (``--c-workers`` processes, one trial after another in each) and on MJX (its
compiled ``jit(vmap(rollout))`` at batch ``--batch``), each timed on a second call, the first
(MJX: compilation) reported apart. Times are scaled to a 30 s trial. The table prints side by
side the settings measured in this one run, so their ratio is meaningful on any machine; the
absolute figures belong to the machine that ran it (its platform and device are printed).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

if __package__ in (None, ""):  # run as a script: python benchmarks/step_cost.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import jax
import numpy as np

from mjx_legs.core import cengine, engines, robots
from mjx_legs.core import loop as lp

TRIAL_S = 30.0  # [s] the study's trial, to which every time is scaled
SETTINGS = ("implicit:8", "explicit:64")  # the former default and the converged one


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="benchmarks/step_cost.py", description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="4,6")
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), metavar="SCHEME:SUBSTEPS")
    ap.add_argument("--engines", default="c,mjx", help=f"of {', '.join(engines.ENGINES)}")
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds timed")
    ap.add_argument("--trials", type=int, default=4, help="C-engine trials per worker")
    ap.add_argument("--c-workers", type=int, default=1)
    ap.add_argument("--batch", type=int, default=16, help="MJX trials per call")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="write the rows as JSON")
    a = ap.parse_args(argv)
    a.robots = [robots.validate_leg_count(int(x)) for x in a.robots.split(",")]
    a.engines = a.engines.split(",")
    for e in a.engines:
        try:
            engines.get(e)
        except ValueError as err:
            ap.error(f"--engines: {err}")
    parsed = []
    for item in a.settings:
        scheme, _, n = item.partition(":")
        if scheme not in lp.SERVO_SCHEMES or not n.isdigit() or int(n) < 1:
            ap.error(f"--settings: {item!r} must read SCHEME:SUBSTEPS, SCHEME one of "
                     f"{', '.join(lp.SERVO_SCHEMES)}")  # fmt: skip
        parsed.append((scheme, int(n)))
    a.settings = parsed
    return a


def _batch(robot, n: int):
    p = lp.default_params(robot, joint_jitter=0.02, yaw_jitter=0.05)
    return jax.tree.map(lambda x: np.stack([x] * n), p), jax.vmap(jax.random.key)(np.arange(n))


def time_engine(name: str, robot, settings, n: int, **options) -> dict:
    """Wall seconds of ``n`` trials on engine ``name``, timed on a second call with the same
    batch: the first compiles (MJX: its program; the C engine: the controllers, once per batch
    shape), and its time is ``first_s``."""
    engine = engines.get(name)
    params, keys = _batch(robot, n)
    t0 = time.perf_counter()
    engine.run_trials(robot, settings, params, keys, **options)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    engine.run_trials(robot, settings, params, keys, **options)
    return {"wall_s": time.perf_counter() - t0, "trials": n, "first_s": first}


def time_c(robot, settings, trials: int, workers: int) -> dict:
    t = time_engine("c", robot, settings, trials * workers, workers=workers)
    return t | {"s_per_trial_core": t["wall_s"] * workers / t["trials"]}


def time_mjx(robot, settings, batch: int) -> dict:
    t = time_engine("mjx", robot, settings, batch)
    return t | {"s_per_trial": t["wall_s"] / batch, "compile_s": t["first_s"]}


def main(argv=None) -> int:
    a = parse_args(argv)
    d = jax.devices()[0]
    print(f"MJX device: {d.platform} {d.device_kind}; C engine: {cengine.host_cores()} host cores")
    rows = []
    for n_legs in a.robots:
        robot = robots.load_robot(n_legs)
        for scheme, substeps in a.settings:
            settings = lp.Settings(seconds=a.seconds, substeps=substeps, servo_scheme=scheme)
            scale = TRIAL_S / a.seconds
            row = {"robot": n_legs, "scheme": scheme, "substeps": substeps}
            if "c" in a.engines:
                c = time_c(robot, settings, a.trials, a.c_workers)
                row["c_s_per_trial_core"] = c["s_per_trial_core"] * scale
                row["c_steps_per_s_core"] = settings.n_ticks * substeps / c["s_per_trial_core"]
            if "mjx" in a.engines:
                m = time_mjx(robot, settings, a.batch)
                row["mjx_s_per_trial"] = m["s_per_trial"] * scale
                row["mjx_compile_s"] = m["compile_s"]
                row["mjx_steps_per_s"] = settings.n_ticks * substeps / m["s_per_trial"]
            rows.append(row)
            print(json.dumps(row), flush=True)
    mjx_head = f"MJX s/trial (batch {a.batch}, {d.platform})"
    c_head = "C engine s/trial (1 core)"
    print(f"\n| robot | scheme | substeps | {c_head} | {mjx_head} | MJX compile s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        c = f"{r['c_s_per_trial_core']:.2f}" if "c_s_per_trial_core" in r else "–"
        m = f"{r['mjx_s_per_trial']:.2f}" if "mjx_s_per_trial" in r else "–"
        mc = f"{r['mjx_compile_s']:.0f}" if "mjx_compile_s" in r else "–"
        print(f"| {r['robot']} | {r['scheme']} | {r['substeps']} | {c} | {m} | {mc} |")
    if a.out:
        a.out.write_text(json.dumps({"device": f"{d.platform} {d.device_kind}", "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
