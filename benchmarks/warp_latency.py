"""Where a MuJoCo Warp physics step's time goes: milliseconds per batched step, by program.

    python -m benchmarks.warp_latency --robots 4,20 --batch 1024 --seconds 0.5 \
        --out results/bench/warp_latency.json

MJX-Warp's step takes about the same time at batch 256 and 16,384 (BENCHMARKS.md): it is bound
by latency, not by the batch. This probe splits one step's time, side by side in one process,
for each robot at one batch (ms per batched step = wall s of one call / physics steps):

- ``loop``: the closed loop (:func:`mjx_legs.core.rollout.make_rollout` under ``jit(vmap)``),
  as studies run it;
- ``physics``: the same tick loop over :func:`mjx_legs.core.warp_physics.make_warp_tick`, but
  its substeps only call ``mjx.step`` under an open-loop command written to the actuators
  directly (no servo law, sensing, controllers or record; the robot moves differently): what
  Warp's step costs inside the same loop structure;
- variants of each: ``unroll`` (substeps per iteration of the compiled substep loop: fewer
  iterations of XLA's while loop), XLA options (``--option-set name:flag=value,...``, e.g.
  ``xla_gpu_graph_min_graph_size=1``), and MJX-Warp's CUDA-graph mode
  (``--graph-modes``: ``WARP``, the default on a GPU, ``WARP_STAGED``, ``WARP_STAGED_EX``,
  ``JAX``: Warp's kernels captured into XLA's own command buffers, ``NONE``: kernels launched
  one by one, no graph).

Each row also counts, in the compiled program's text, the instructions a step's loop carries:
custom calls (Warp's FFI calls), copies and while loops. Rows are printed as they finish and
written to ``--out`` (JSON) with the device and versions. Needs warp-lang and, for timings
that mean anything, a GPU. ``--launches`` instead counts the kernel launches of one MuJoCo
Warp step per robot (:func:`launch_counts`; on any device, a CPU included):

    python -m benchmarks.warp_latency --robots 4,6,8,20 --launches
"""

from __future__ import annotations

import argparse
import contextlib
import json
import pathlib
import re
import sys
import time

if __package__ in (None, ""):  # run as a script: python benchmarks/warp_latency.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import jax
import jax.numpy as jnp
from mujoco import mjx

from benchmarks import harness
from benchmarks.variants import OPEN_LOOP_AMPLITUDE, OPEN_LOOP_HZ, base_options, parse_value
from mjx_legs.core import loop as lp
from mjx_legs.core import rollout, warp_physics

PROGRAMS = ("loop", "physics")
GRAPH_MODES = ("WARP", "WARP_STAGED", "WARP_STAGED_EX", "JAX", "NONE")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="4,20", help="leg counts")
    ap.add_argument("--batch", type=int, default=1024, help="trials per call")
    ap.add_argument("--seconds", type=float, default=0.5, help="simulated time per call")
    ap.add_argument("--programs", default="loop,physics", help=f"of {', '.join(PROGRAMS)}")
    ap.add_argument("--unroll", default="1", help="comma-separated unroll values")
    ap.add_argument("--graph-modes", default="WARP", help=f"of {', '.join(GRAPH_MODES)}")
    ap.add_argument(
        "--option-set",
        action="append",
        default=[],
        help="name:flag=value[,flag=value]: XLA options of an extra row (repeatable)",
    )
    ap.add_argument("--budget-s", type=float, default=1e9, help="no new row after this")
    ap.add_argument(
        "--launches",
        action="store_true",
        help="count Warp's kernel launches per physics step (any device; nothing is timed)",
    )
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/warp_latency.json"))
    args = ap.parse_args(argv)
    args.robots = [int(r) for r in args.robots.split(",")]
    args.programs = args.programs.split(",")
    args.unroll = [int(u) for u in args.unroll.split(",")]
    args.graph_modes = args.graph_modes.split(",")
    bad = set(args.programs) - set(PROGRAMS) | set(args.graph_modes) - set(GRAPH_MODES)
    if bad:
        ap.error(f"unknown program or graph mode {sorted(bad)}")
    args.option_sets = {"default": ()}
    for text in args.option_set:
        name, _, flags = text.partition(":")
        pairs = [f.split("=", 1) for f in re.split(r",(?=\w+=)", flags) if f]
        if not name or not pairs or any(len(p) != 2 for p in pairs):
            ap.error(f"--option-set {text!r}: expected name:flag=value[,flag=value]")
        args.option_sets[name] = tuple((k, parse_value(v)) for k, v in pairs)
    return args


@contextlib.contextmanager
def graph_mode(name: str):
    """MJX-Warp models put with CUDA-graph mode ``name`` while tracing (WARP: MJX's default)."""
    if name == "WARP":
        yield
        return
    from mujoco.mjx.warp import types as mjxw_types

    mode = getattr(mjxw_types.GraphMode, name)
    put = warp_physics.mjx.put_model

    def put_with_mode(m, *a, **k):
        return put(m, *a, graph_mode=mode, **k)

    warp_physics.mjx.put_model = put_with_mode
    try:
        yield
    finally:
        warp_physics.mjx.put_model = put


def physics_only(robot, settings: lp.Settings):
    """``run(params, key) -> root positions (n_ticks, 3)``: the tick loop of the closed loop on
    MuJoCo Warp with ``mjx.step`` alone in its substeps, under an open-loop command."""
    m = lp.physics_model(robot, settings)
    (model,) = warp_physics.put_models([m], jax.local_devices()[0])
    act = jnp.asarray(robot.leg_actuators).reshape(-1)
    stand = jnp.asarray(robot.stand_qpos, jnp.float32)[jnp.asarray(robot.leg_qpos_adr)].reshape(-1)

    def physics(model, d, targets, servo):
        del servo
        d = d.replace(ctrl=d.ctrl.at[act].set(targets))
        step = lambda d, _: (mjx.step(model, d), None)  # noqa: E731
        return jax.lax.scan(step, d, None, settings.substeps, unroll=settings.unroll)[0]

    tick = warp_physics.make_warp_tick(m, physics)

    def run(params, key):
        del params, key
        state = warp_physics.WarpState.initial(m, jnp.asarray(robot.stand_qpos, jnp.float32))

        def body(state, k):
            phase = 2 * jnp.pi * OPEN_LOOP_HZ * k * settings.control_dt
            state = tick(model, state, stand + OPEN_LOOP_AMPLITUDE * jnp.sin(phase), None)
            return state, state.xpos[robot.root_body]

        return jax.lax.scan(body, state, jnp.arange(settings.n_ticks))[1]

    return run


def hlo_counts(compiled) -> dict:
    """Instructions of the compiled program: in all (custom calls, copies, while loops), and in
    the computation that holds Warp's step (the substep loop's body, run once per step):
    its instructions, copies and fusions, each one a kernel or a copy per physics step."""
    text = compiled.as_text() or ""
    pat = {"custom_calls": r"custom-call\(", "copies": r"= \S+ copy\(", "whiles": r"while\("}
    out = {k: len(re.findall(p, text)) for k, p in pat.items()}
    bodies, lines = [], []
    for line in text.splitlines():
        if line and not line[0].isspace():  # a computation's header or its closing brace
            if lines and any("custom-call(" in x for x in lines):
                bodies.append(lines)
            lines = []
        elif "=" in line:
            lines.append(line)
    step = max(bodies, key=len, default=[])
    out["step_body"] = dict(
        instructions=len(step),
        copies=sum(" copy(" in x for x in step),
        fusions=sum(" fusion(" in x for x in step),
        custom_calls=sum("custom-call(" in x for x in step),
    )
    return out


def row(n_legs: int, program: str, unroll: int, mode: str, options: dict, args) -> list[dict]:
    """Rows of one traced program, one per XLA option set (compiled from the same lowering)."""
    robot = harness.bench_robot(n_legs)
    settings = lp.Settings(seconds=args.seconds, physics="warp", jacobian="auto", unroll=unroll)
    t0 = time.perf_counter()
    with graph_mode(mode):
        make = rollout.make_rollout if program == "loop" else physics_only
        fn = make(robot, settings)
        call = harness.call_args(robot, args.batch, device=False)
        lowered = jax.jit(jax.vmap(fn)).lower(*call)
    lower_s = time.perf_counter() - t0
    call = jax.device_put(call)
    steps = settings.n_ticks * settings.substeps
    rows = []
    for name, extra in options.items():
        r = dict(legs=n_legs, program=program, unroll=unroll, graph_mode=mode, options=name,
                 batch=args.batch, steps=steps, lower_s=round(lower_s, 1))  # fmt: skip
        try:
            t0 = time.perf_counter()
            opts = dict(base_options(jax.default_backend()) + extra)
            compiled = lowered.compile(compiler_options=opts)
            r["compile_s"] = round(time.perf_counter() - t0, 1)
            r.update(hlo_counts(compiled))
            first, times, _ = harness.time_calls(lambda c=compiled: c(*call), min_s=2.0)
            wall = sorted(times)[len(times) // 2]
            r.update(first_s=round(first, 2), wall_s=round(wall, 4),
                     ms_per_step=round(1e3 * wall / steps, 4),
                     steps_per_s=args.batch * steps / wall, status="ok")  # fmt: skip
        except Exception as e:  # a graph mode or option XLA or Warp refuses: say which
            r.update(status="error", error=f"{type(e).__name__}: {str(e).splitlines()[0][:300]}")
        print(json.dumps(r), flush=True)
        rows.append(r)
    return rows


def launch_counts(n_legs: int, worlds: int = 4) -> dict:
    """Kernel launches of one MuJoCo Warp step of the robot's default model (the study's
    settings, physics "warp"), by kernel: ``warp.launch`` and ``warp.launch_tiled`` wrapped
    while ``mujoco_warp.step`` runs once, after a first step that compiles the kernels.

    Launches whose work is empty still count: they are nodes of the step's CUDA graph. Where
    the solver's loops run on the host (a CPU device), their launches are counted per
    iteration executed from the stand pose.
    """
    import collections

    import mujoco
    import warp as wp
    from mujoco.mjx.third_party import mujoco_warp as mjw

    robot = harness.bench_robot(n_legs)
    m = lp.physics_model(robot, lp.Settings(physics="warp"))
    d = mujoco.MjData(m)
    d.qpos[:] = robot.stand_qpos
    counts: collections.Counter = collections.Counter()
    wrapped = {name: getattr(wp, name) for name in ("launch", "launch_tiled")}

    def counting(name):
        def launch(kernel, *a, **k):
            counts[getattr(kernel, "key", str(kernel))] += 1
            return wrapped[name](kernel, *a, **k)

        return launch

    ncon, nefc = warp_physics.warp_capacity(m)  # the study's capacities: nothing overflows
    mw = mjw.put_model(m)
    dw = mjw.put_data(m, d, nworld=worlds, naconmax=worlds * ncon, njmax=nefc)
    mjw.step(mw, dw)  # compiles (or loads) the kernels
    try:
        for name in wrapped:
            setattr(wp, name, counting(name))
        mjw.step(mw, dw)
    finally:
        for name, f in wrapped.items():
            setattr(wp, name, f)
    return dict(legs=n_legs, nv=m.nv, launches=sum(counts.values()), kernels=len(counts),
                most=counts.most_common(5))  # fmt: skip


def main(argv=None) -> None:
    args = parse_args(argv)
    warp_physics.require_warp()
    if args.launches:
        for n_legs in args.robots:
            print(json.dumps(launch_counts(n_legs)), flush=True)
        return
    start = time.perf_counter()
    rows: list[dict] = []
    out = dict(environment=harness.environment(), args=vars(args) | {"out": str(args.out)})
    for n_legs in args.robots:
        for program in args.programs:
            for unroll in args.unroll:
                for mode in args.graph_modes:
                    if time.perf_counter() - start > args.budget_s:
                        print(f"budget: skipped {n_legs} legs {program} {unroll} {mode}")
                        continue
                    # XLA option rows for the default graph mode and unroll only
                    first = mode == args.graph_modes[0] and unroll == args.unroll[0]
                    sets = args.option_sets if first else {"default": ()}
                    rows += row(n_legs, program, unroll, mode, sets, args)
                    args.out.parent.mkdir(parents=True, exist_ok=True)
                    args.out.write_text(json.dumps(out | {"rows": rows}, indent=1, default=str))
    print(f"\n{'legs':>4} {'program':>8} {'unroll':>6} {'graph':>14} {'options':>10} "
          f"{'ms/step':>8} {'steps/s':>9} {'body ops':>8} {'copies':>6} status")  # fmt: skip
    for r in rows:
        body = r.get("step_body", {})
        print(f"{r['legs']:>4} {r['program']:>8} {r['unroll']:>6} {r['graph_mode']:>14} "
              f"{r['options']:>10} {r.get('ms_per_step', float('nan')):>8.3f} "
              f"{r.get('steps_per_s', float('nan')):>9.3g} {body.get('instructions', '-'):>8} "
              f"{body.get('copies', '-'):>6} {r['status']} {r.get('error', '')}")  # fmt: skip
    print(f"wrote {args.out} in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
