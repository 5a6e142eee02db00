"""MJX-Warp against MJX-JAX on the closed loop: throughput, agreement, solver and contact counts.

    python -m benchmarks.warp_probe --robots 4,6,20 --batches 1024,4096,16384 --seconds 0.5 \
        --out results/warp_probe.json

Needs warp-lang (``pip install 'mjx_legs[warp]'``) and, for meaningful numbers, a GPU. For each
robot (the default model) it compiles ``jax.jit(jax.vmap(make_rollout(robot, settings)))`` with
``Settings.physics`` "jax" and "warp" at each batch (the programs of :mod:`benchmarks.harness`,
all compiled ahead on threads, XLA options of :func:`benchmarks.variants.base_options`) and
reports, side by side in one process:

- ``steps_per_s``: robot-steps per wall second (physics steps x trials / wall s of one call of
  the compiled program, as :mod:`benchmarks.bench`), and warp / jax at each batch;
- agreement (the smallest batch's two programs, noise off, friction 0.9, 1.0, 1.1 over the
  trials, the same keys): per trial the first tick at which the root position differs by more
  than ``--pos-tol`` [m] or a CPG output by more than ``--o-tol``, and the largest differences
  of position, CPG output and foot load over the first 1, 5 and all ticks;
  ``warp_repeat_max_diff``: two calls of the same Warp program on the same inputs;
- solver and contacts (``--stats-batch`` trials of the closed loop, a loop of this module that
  steps the batched Data itself and reads it after every physics step; Warp on
  ``--stats-robots``, JAX also on ``--stats-jax-robots``): how often the Newton solver stops at
  ``solver_iterations``, the mean iterations, and Warp's largest contact count (all trials) and
  constraint rows (one trial) against its capacity. These rows come last.

``--budget-s``: past this many seconds no new row starts (rows are written as they finish).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import sys
import time

if __package__ in (None, ""):  # run as a script: python benchmarks/warp_probe.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from benchmarks import harness
from benchmarks.c_engine import first_disagreement
from benchmarks.variants import base_options
from mjx_legs.core import loop as lp
from mjx_legs.core import servo as sv
from mjx_legs.core import warp_physics

FRICTIONS = (0.9, 1.0, 1.1)
PHYSICS = ("jax", "warp")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="4,6,20")
    ap.add_argument(
        "--batches",
        action="append",
        help="batch sizes for all robots (1024,4096) or one robot (20=1024,4096); repeatable",
    )
    ap.add_argument("--seconds", type=float, default=0.5, help="simulated s per trial")
    ap.add_argument("--substeps", type=int, default=lp.Settings.substeps)
    ap.add_argument("--pos-tol", type=float, default=1e-3, help="[m] root position")
    ap.add_argument("--o-tol", type=float, default=1e-2, help="CPG outputs")
    ap.add_argument("--stats-batch", type=int, default=1024, help="0: no solver statistics")
    ap.add_argument("--stats-robots", default="4,20")
    ap.add_argument("--stats-jax-robots", default="4")
    ap.add_argument("--min-time", type=float, default=0.0, help="timed s per row")
    ap.add_argument("--compile-workers", type=int, default=16)
    ap.add_argument("--budget-s", type=float, default=None)
    ap.add_argument(
        "--option",
        action="append",
        default=[],
        help="an extra XLA compile option for a second pair of rows at the largest batch of "
        "--option-robots, e.g. xla_gpu_graph_min_graph_size=1; repeatable",
    )
    ap.add_argument("--option-robots", default="4")
    ap.add_argument("--out", default="results/warp_probe.json")
    a = ap.parse_args(argv)
    a.robots = [int(x) for x in a.robots.split(",")]
    a.stats_robots = [int(x) for x in a.stats_robots.split(",") if x]
    a.option_robots = [int(x) for x in a.option_robots.split(",") if x]
    a.stats_jax_robots = [int(x) for x in a.stats_jax_robots.split(",") if x]
    return a


def batch_plan(spec, robots) -> dict[int, list[int]]:
    common = [s for s in spec or ["1024,4096"] if "=" not in s]
    plan = {n: [int(x) for x in common[-1].split(",")] for n in robots}
    for s in spec or []:
        if "=" in s:
            legs, sizes = s.split("=", 1)
            if int(legs) in plan:
                plan[int(legs)] = [int(x) for x in sizes.split(",")]
    return plan


def _option(text: str) -> tuple[str, object]:
    key, _, value = text.partition("=")
    low = value.lower()
    return key, (low == "true") if low in ("true", "false") else int(value)


# --- Agreement ----------------------------------------------------------------------------------


def agreement(n_legs: int, settings: lp.Settings, batch: int, options, a) -> dict:
    """Warp against JAX on the same ``batch``-trial programs, noise off (module docstring)."""
    robot = harness.bench_robot(n_legs)
    p = lp.default_params(robot, noise_std=0.0)
    params = harness.batched(p, batch)
    fr = np.resize(np.asarray(FRICTIONS, np.float32), batch)
    params = dataclasses.replace(params, friction=jnp.asarray(fr))
    keys = harness.trial_keys(batch)
    rec = {}
    for ph in PHYSICS:
        s = dataclasses.replace(settings, physics=ph)
        c = harness.compile_rollout(n_legs, s, batch, None, options)
        rec[ph] = jax.device_get(c.fn(params, keys))
        if ph == "warp":
            again = jax.device_get(c.fn(params, keys))
    j, w = rec["jax"], rec["warp"]
    n = len(FRICTIONS)
    pos = first_disagreement(np.asarray(j.pos[:n]), np.asarray(w.pos[:n]), a.pos_tol)
    o = first_disagreement(np.asarray(j.o[:n]), np.asarray(w.o[:n]), a.o_tol)

    def diff(field, ticks):
        x, y = np.asarray(getattr(j, field)[:n]), np.asarray(getattr(w, field)[:n])
        return float(np.abs(x - y)[:, :ticks].max())

    row = dict(
        legs=n_legs,
        batch=batch,
        frictions=list(FRICTIONS),
        records=settings.n_records,
        agree_ticks=np.minimum(pos, o).tolist(),
        pos_ticks=pos.tolist(),
        o_ticks=o.tolist(),
        warp_repeat_max_diff=float(
            max(np.abs(np.asarray(x, float) - np.asarray(y, float)).max(initial=0.0)
                for x, y in zip(jax.tree.leaves(rec["warp"]), jax.tree.leaves(again), strict=True))
        ),
        finite_warp=bool(np.isfinite(np.asarray(w.pos)).all()),
    )  # fmt: skip
    for ticks in (1, 5, 27):
        for field in ("pos", "o", "load"):
            row[f"max_{field}_diff_{ticks}t"] = diff(field, ticks)
    return row


# --- Solver and contact statistics ---------------------------------------------------------------


def stats_program(n_legs: int, settings: lp.Settings, physics: str, batch: int):
    """``run(params, keys) -> per-step statistics``: the closed loop of ``make_rollout`` (same
    model, servo law, sensing and controllers), stepping a batched Data itself so that every
    physics step's solver iterations and contact counts can be read."""
    robot = harness.bench_robot(n_legs)
    # the physics' own model: under Warp, physics_model takes the sparse path above nv = 60
    m = lp.physics_model(robot, dataclasses.replace(settings, physics=physics))
    mx = mjx.put_model(m, impl=physics)
    if physics == "warp":
        from mujoco.mjx.third_party.mujoco_warp import OverflowType

        warn = int(OverflowType.ALL) & ~warp_physics.WARP_SOLVER_LIMIT_FLAGS
        mx = mx.replace(opt=mx.opt.replace(_impl=mx.opt._impl.replace(warn_overflow=warn)))
        ncon, nefc = warp_physics.warp_capacity(m)
        d0 = mjx.make_data(m, impl="warp", naconmax=batch * ncon, njmax=nefc)
    else:
        d0 = mjx.make_data(mx)
    loop = lp.make_loop(robot, settings)
    servo = jax.tree.map(lambda x: jnp.asarray(x[0]), loop.servos)
    ranges = jnp.asarray(loop.ranges, jnp.float32)
    span = ranges[:, 1] - ranges[:, 0]
    qadr, dadr = jnp.asarray(robot.leg_qpos_adr), jnp.asarray(robot.leg_dof_adr)
    act, touch = jnp.asarray(robot.leg_actuators), jnp.asarray(robot.touch_adr)
    implicit = settings.servo_scheme == "implicit"
    torque = jax.vmap(
        lambda tg, q, qd: sv.servo_torque(tg, q, qd, span, servo, implicit), in_axes=(0, 0, 0)
    )
    step = jax.vmap(mjx.step, in_axes=(None, 0))
    control = jax.vmap(loop.control, in_axes=(0, 0, None, 0, 0))
    it = settings.solver_iterations

    def run(params, keys):
        qpos, state, noise_key = jax.vmap(loop.init)(params, keys)
        d = jax.vmap(lambda q: d0.replace(qpos=q))(qpos)

        def tick(carry, k):
            d, state = carry

            def sub(d, _):
                vel = jax.vmap(torque)(state.targets, d.qpos[:, qadr], d.qvel[:, dadr])
                ctrl = jnp.where(servo.velocity > 0.5, vel, state.targets)
                d = step(mx, d.replace(ctrl=d.ctrl.at[:, act].set(ctrl)))
                niter = d._impl.solver_niter
                out = dict(niter_mean=niter.mean(), at_limit=(niter >= it).mean())
                if physics == "warp":
                    out.update(nacon=d._impl.nacon[0], nefc_max=d._impl.nefc.max())
                return d, out

            d, out = jax.lax.scan(sub, d, None, settings.substeps)
            state, _ = control(params, noise_key, k, d.sensordata[:, touch], state)
            return (d, state), out

        return jax.lax.scan(tick, (d, state), jnp.arange(settings.n_ticks))[1]

    meta = dict(ncon_capacity=batch * ncon, nefc_capacity=nefc) if physics == "warp" else {}
    return run, meta


def stats_row(n_legs: int, settings: lp.Settings, physics: str, batch: int, options) -> dict:
    run, meta = stats_program(n_legs, settings, physics, batch)
    robot = harness.bench_robot(n_legs)
    args = harness.call_args(robot, batch)
    t0 = time.perf_counter()
    out = jax.jit(run).lower(*args).compile(compiler_options=dict(options))
    compile_s = time.perf_counter() - t0
    s = jax.device_get(out(*args))  # {name: (ticks, substeps)}
    row = dict(legs=n_legs, physics=physics, batch=batch, steps=int(s["at_limit"].size))
    row.update(compile_s=compile_s, **meta)
    row.update(
        at_limit_fraction=float(s["at_limit"].mean()),
        at_limit_first_tick=float(s["at_limit"][0].mean()),
        niter_mean=float(s["niter_mean"].mean()),
    )
    if physics == "warp":
        row.update(nacon_max=int(s["nacon"].max()), nacon_mean=float(s["nacon"].mean()))
        row.update(nefc_max=int(s["nefc_max"].max()))
    return row


# --- The run ------------------------------------------------------------------------------------


def main(argv=None) -> dict:
    a = parse_args(argv)
    t_start = time.perf_counter()
    warp_physics.require_warp()
    env = harness.environment()
    import importlib.metadata

    env["warp_lang"] = importlib.metadata.version("warp-lang")
    opts = base_options(env["platform"])
    settings = lp.Settings(seconds=a.seconds, substeps=a.substeps)
    plan = batch_plan(a.batches, a.robots)
    extra = tuple(_option(o) for o in a.option)
    result = dict(env=env, args=vars(a), settings=dataclasses.asdict(settings), base_options=opts)
    result.update(rows=[], ratios=[], agreement=[], stats=[], errors=[])
    out = pathlib.Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    head = (
        f"{env['device_kind']} ({env['platform']}), jax {env['jax']}, mujoco-mjx "
        f"{env['mujoco_mjx']}, warp-lang {env['warp_lang']}, {env['cpu_count']} CPUs; "
        f"{settings.substeps} substeps, {settings.n_ticks} ticks a trial"
    )
    print(head, flush=True)

    def save():
        result["total_s"] = time.perf_counter() - t_start
        out.write_text(json.dumps(result, indent=1, default=str))

    def over() -> bool:
        return bool(a.budget_s) and time.perf_counter() - t_start > a.budget_s

    # Every program, compiled ahead in the order the rows need them.
    jobs = []
    for n in a.robots:
        for b in plan[n]:
            jobs += [
                (n, dataclasses.replace(settings, physics=ph), b, None, opts) for ph in PHYSICS
            ]
        if extra and n in a.option_robots:
            b = max(plan[n])
            jobs += [(n, dataclasses.replace(settings, physics=ph), b, None, opts + extra)
                     for ph in PHYSICS]  # fmt: skip

    def compiled(job, c):
        n, s, b, _, o = job
        what = f"{n} legs {s.physics} x {b} ({s.n_ticks} ticks{', +opt' if o != opts else ''})"
        if isinstance(c, Exception):
            print(f"  compile {what}: {type(c).__name__}: {str(c)[:300]}", flush=True)
        else:
            print(f"  compiled {what}: lower {c.lower_s:.1f} s, compile {c.compile_s:.1f} s "
                  f"(at {time.perf_counter() - t_start:.0f} s)", flush=True)  # fmt: skip

    futures = harness.compile_ahead(jobs, a.compile_workers, compiled)

    def ready(*job):
        """Wait for a program compiled ahead (harness.compile_rollout's cache then has it)."""
        if job in futures:
            futures[job].result()

    def guarded(what: str, fn):
        if over():
            print(f"  {what}: skipped (budget)", flush=True)
            result["errors"].append(dict(what=what, error="skipped (budget)"))
            return None
        t0 = time.perf_counter()
        try:
            r = fn()
        except Exception as e:
            msg = f"{type(e).__name__}: {str(e)[:2000]}"
            print(f"  {what}: FAILED {msg}", flush=True)
            result["errors"].append(dict(what=what, error=msg))
            save()
            return None
        print(f"  {what}: {time.perf_counter() - t0:.1f} s", flush=True)
        return r

    for n in a.robots:
        small = min(plan[n])

        def agree(n=n, small=small):
            for ph in PHYSICS:
                ready(n, dataclasses.replace(settings, physics=ph), small, None, opts)
            return agreement(n, settings, small, opts, a)

        r = guarded(f"agreement {n} legs", agree)
        if r:
            result["agreement"].append(r)
            print(f"    agree ticks {r['agree_ticks']} (pos {r['pos_ticks']}, o {r['o_ticks']}); "
                  f"max pos diff 1/5/27 ticks {r['max_pos_diff_1t']:.1e} "
                  f"{r['max_pos_diff_5t']:.1e} {r['max_pos_diff_27t']:.1e} m; load "
                  f"{r['max_load_diff_1t']:.1e} {r['max_load_diff_5t']:.1e}; warp repeat "
                  f"{r['warp_repeat_max_diff']:.1e}", flush=True)  # fmt: skip
        save()
        sets = [(b, opts, "base") for b in plan[n]]
        if extra and n in a.option_robots:
            sets.append((max(plan[n]), opts + extra, "+" + ",".join(a.option)))
        for b, o, label in sets:
            pair = {}
            for ph in PHYSICS:
                s = dataclasses.replace(settings, physics=ph)
                name = ph + ("" if label == "base" else label)

                def one_row(n=n, s=s, b=b, o=o, name=name):
                    ready(n, s, b, None, o)
                    return harness.bench_mjx(n, s, b, a.min_time, None, o, name)

                row = guarded(f"{n} legs {ph} x {b} {label}", one_row)
                if row:
                    row["physics"], row["options"] = ph, label
                    result["rows"].append(row)
                    pair[ph] = row
                    if row["status"] == "ok":
                        r = row
                        print(
                            f"    {r['steps_per_s']:.3e} steps/s, wall {r['wall_s']:.2f} s, first "
                            f"call {r['first_call_s']:.1f} s, peak {r['peak_mb']:.0f} MB",
                            flush=True,
                        )
                save()
            if all(ph in pair and pair[ph]["status"] == "ok" for ph in PHYSICS):
                ratio = pair["warp"]["steps_per_s"] / pair["jax"]["steps_per_s"]
                result["ratios"].append(dict(legs=n, batch=b, options=label, warp_over_jax=ratio))
    stats = [(n, "warp") for n in a.stats_robots] + [(n, "jax") for n in a.stats_jax_robots]
    for n, ph in stats if a.stats_batch else ():
        r = guarded(
            f"solver statistics {n} legs {ph} x {a.stats_batch}",
            lambda n=n, ph=ph: stats_row(n, settings, ph, a.stats_batch, opts),
        )
        if r:
            result["stats"].append(r)
            print(f"    {r}", flush=True)
        save()
    save()
    print("\n| legs | batch | options | jax steps/s | warp steps/s | warp / jax |")
    print("|---:|---:|---|---:|---:|---:|")
    for q in result["ratios"]:
        key = (q["legs"], q["batch"], q["options"])
        rows = {
            r["physics"]: r for r in result["rows"] if (r["legs"], r["batch"], r["options"]) == key
        }
        print(f"| {q['legs']} | {q['batch']} | {q['options']} | {rows['jax']['steps_per_s']:.3e} | "
              f"{rows['warp']['steps_per_s']:.3e} | {q['warp_over_jax']:.2f} |")  # fmt: skip
    print(f"wrote {out} in {result['total_s']:.0f} s", flush=True)
    return result


if __name__ == "__main__":
    main()
    os._exit(0)  # compile threads of rows skipped by the budget may still run: do not wait
