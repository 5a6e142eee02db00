"""Where one MJX physics step spends its time: each stage of ``mjx.step`` compiled and timed alone.

    python -m benchmarks.physics_profile --robots 6,20 --batch 128 --jacobian auto,dense \
        --out results/bench/physics_profile.json

The closed loop's cost is almost all physics (BENCHMARKS.md, the physics-stage row), and the
20-legged robot's step costs several times the 6-legged one's, more on the GPU than on CPU
(BENCHMARKS.md, the physics step by stage). This script says which part of the step that is,
and which part of the compile time.

For each robot and Jacobian mode (``Settings.jacobian``: MJX's ``auto`` picks sparse mass-matrix
code from nv >= 60, so the 20-legged robot runs sparse unless told otherwise):

1. a batch of ``--batch`` states is settled: the stand pose with the study's joint jitter, then
   ``SETTLE_S`` of physics steps with the servos holding the stand angles, so every foot carries
   load and the contact set is the one of a standing robot;
2. the step is split into the stages of ``mujoco/mjx/_src/forward.py`` (``mjx.step`` = forward +
   integrate; the split below is that file's call order, regrouped), each applied to the output
   of the one before, so every stage sees the state it sees inside a step;
3. each stage is compiled alone, as ``jit(vmap(...))`` over the batch of a loop that applies
   it REPEATS times (lower s and compile s reported), and timed on its input (median of
   repeated calls, ``block_until_ready``); so is the whole ``mjx.step``. The ``loop`` row is
   the same loop around a stage that does nothing; its time is subtracted from every other
   row, so a row's ``ms`` is one application of its stage to the batch.

Stages run apart lose the fusion across their boundaries, so their sum is not exactly the
step's time; the table shows both. This reads MJX's private modules (``mujoco.mjx._src``), which
a new MJX version may rename: the script then stops with the missing name.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import collision_driver, constraint, forward, sensor, smooth, solver, support

from benchmarks.bench import _ints
from benchmarks.harness import environment, time_calls
from mjx_legs.core import loop as lp
from mjx_legs.core import robots
from mjx_legs.study import provenance

# The profiled body: the as-written one, whose position servos hold the stand pose with a
# constant ctrl (the lab's velocity servos need the servo law every step, which the stages of
# mjx.step do not include).
PROFILE_BODY = "as_written"

# [s] simulated from the jittered stand pose before timing: long enough for the body to settle
# onto its feet, so the contacts and solver state are a standing robot's, not the first step's.
SETTLE_S = 0.46

# [rad] std of the initial joint offsets, as the study's default TrialParams.joint_jitter, so
# the batch's trials are distinct states (an unbatched computation would time as one trial).
JOINT_JITTER = float(lp.TrialParams.joint_jitter)

# Stage applications per timed call: enough that one call's fixed cost (dispatch, moving the
# batch of Data in and out) is small next to the stages, which the "loop" row then removes.
REPEATS = 20


def _seq(*fns):
    def run(m, d):
        for f in fns:
            d = f(m, d)
        return d

    return run


def _integrate(m, d):
    integrators = {
        mjx.IntegratorType.EULER: forward.euler,
        mjx.IntegratorType.RK4: forward.rungekutta4,
        mjx.IntegratorType.IMPLICITFAST: forward.implicit,
    }
    return integrators[m.opt.integrator](m, d)


# (name, stage): mjx.step's calls in order (forward.fwd_position, forward.forward, forward.step).
STAGES = (
    (
        "smooth",  # positions -> bodies, inertia, mass matrix and its factorization
        _seq(
            smooth.kinematics,
            smooth.com_pos,
            smooth.camlight,
            smooth.tendon,
            smooth.crb,
            smooth.tendon_armature,
            smooth.factor_m,
        ),
    ),
    ("collision", collision_driver.collision),  # contact points of every candidate geom pair
    ("constraint", _seq(constraint.make_constraint, smooth.transmission)),  # efc rows: J, D, aref
    (
        "velocity",  # sensors, velocities, passive and bias forces
        _seq(sensor.sensor_pos, forward.fwd_velocity, sensor.sensor_vel),
    ),
    ("actuation", _seq(forward.fwd_actuation, forward.fwd_acceleration)),  # servo forces, qacc0
    ("solve", solver.solve),  # Newton on the constraint rows
    ("integrate", _seq(sensor.sensor_acc, _integrate)),  # touch sensors, Euler step
)


def stage_inputs(m, d) -> list:
    """[d, stage 1 (d), stage 2 (stage 1 (d)), ...]: each stage's input, then the last output,
    which is ``mjx.step(m, d)`` (``profile`` checks that, bit for bit)."""
    out = [d]
    for _, stage in STAGES:
        out.append(stage(m, out[-1]))
    return out


def settled_batch(robot, mx, batch: int, seed: int = 0):
    """``batch`` jittered stand states after SETTLE_S of held-stand steps; returns (data, step)."""
    qadr = jnp.asarray(robot.leg_qpos_adr)
    act = jnp.asarray(robot.leg_actuators)
    stand = jnp.asarray(robot.stand_qpos, jnp.float32)

    def init(key):
        qpos = stand.at[qadr].add(JOINT_JITTER * jax.random.normal(key, qadr.shape))
        d = mjx.make_data(mx).replace(qpos=qpos)
        return d.replace(ctrl=d.ctrl.at[act].set(stand[qadr]))

    keys = provenance.trial_keys(seed, np.arange(batch))  # trials 0..batch-1 of a study
    data = jax.jit(jax.vmap(init))(keys)
    step = jax.jit(jax.vmap(lambda d: mjx.step(mx, d)))
    for _ in range(round(SETTLE_S / float(mx.opt.timestep))):
        data = step(data)
    return jax.block_until_ready(data), step


def profile(
    n_legs: int, jacobian: str, batch: int, min_s: float, stages: tuple[str, ...] | None = None
) -> list[dict]:
    """One row per stage (plus ``loop`` and ``step``) for this robot and Jacobian mode;
    ``stages``: only these of STAGES (default all).

    Every row also says whether the stages, run in order, gave exactly ``mjx.step``'s next
    state (``stages_compose``): if not, the split does not time what a step does.
    """
    robot = robots.load_robot(n_legs, PROFILE_BODY)
    m = lp.physics_model(robot, lp.Settings(jacobian=jacobian))
    mx = mjx.put_model(m, device=jax.local_devices()[0])
    data, step = settled_batch(robot, mx, batch)
    inputs = jax.jit(jax.vmap(lambda x: stage_inputs(mx, x)))(data)
    stepped = step(data)
    composes = all(
        np.array_equal(getattr(inputs[-1], f), getattr(stepped, f))
        for f in ("qpos", "qvel", "qacc", "sensordata", "time")
    )
    sizes = dict(nv=m.nv, ncon=int(data._impl.contact.dist.shape[-1]))
    sizes["nefc"] = int(data._impl.efc_J.shape[-2])
    sizes["sparse"] = bool(support.is_sparse(m))  # the mass-matrix code MJX chose
    sizes["stages_compose"] = composes
    rows = []

    zero = jax.device_put(jnp.float32(0.0))  # a runtime 0 that XLA cannot fold away

    def timed(name, fn, d):
        looped = jax.jit(jax.vmap(lambda x, z: _repeat(lambda y: fn(mx, y), x, z), (0, None)))
        t0 = time.perf_counter()
        lowered = looped.lower(d, zero)
        t1 = time.perf_counter()
        compiled = lowered.compile()
        t2 = time.perf_counter()
        _, times, _ = time_calls(lambda: compiled(d, zero), min_s)
        row = dict(legs=n_legs, jacobian=jacobian, stage=name, batch=batch, **sizes)
        row.update(lower_s=t1 - t0, compile_s=t2 - t1, loop_ms=1e3 * statistics.median(times))
        rows.append(row)

    timed("loop", lambda _m, x: x, data)
    for (name, fn), d in zip(STAGES, inputs, strict=False):
        if stages is None or name in stages:
            timed(name, fn, d)
    timed("step", mjx.step, data)
    loop_ms = rows[0]["loop_ms"]
    for r in rows:
        r["ms"] = (r["loop_ms"] - loop_ms) / REPEATS if r["stage"] != "loop" else loop_ms / REPEATS
        r["us_per_trial"] = 1e3 * r["ms"] / batch
    step_ms = rows[-1]["ms"]
    for r in rows:
        r["share_of_step"] = r["ms"] / step_ms
        print(f"  {n_legs:>2} legs {jacobian:<6} {r['stage']:<10} lower {r['lower_s']:5.1f} s  "
              f"compile {r['compile_s']:5.1f} s  {r['ms']:8.3f} ms  "
              f"{r['us_per_trial']:8.3f} us/trial-step  {r['share_of_step']:5.2f} x step",
              flush=True)  # fmt: skip
    return rows


def _repeat(stage, d, zero):
    """``stage`` applied REPEATS times in a loop, each time to the last output plus ``zero``.

    Adding the runtime zero to every float field keeps every input of the stage loop-variant,
    so XLA cannot hoist the stage out of the loop or merge the repeats; the ``loop`` row (an
    identity stage) times that addition and the loop itself, and is subtracted from the rest.
    """

    def body(_, x):
        y = stage(x)
        return jax.tree.map(lambda a: a + zero.astype(a.dtype) if _is_float(a) else a, y)

    return jax.lax.fori_loop(0, REPEATS, body, d)


def _is_float(a) -> bool:
    return jnp.issubdtype(a.dtype, jnp.floating)


def markdown(rows: list[dict]) -> str:
    head = (
        "| legs | jacobian | sparse M | nv | ncon | nefc | stage | lower s | compile s | ms/call "
    )
    head += "| us/trial-step | x step |"
    lines = [head, "|" + "---:|" * 12]
    for r in rows:
        lines.append(
            f"| {r['legs']} | {r['jacobian']} | {r['sparse']} | {r['nv']} | {r['ncon']} | "
            f"{r['nefc']} | {r['stage']} | {r['lower_s']:.1f} | {r['compile_s']:.1f} | "
            f"{r['ms']:.3f} | {r['us_per_trial']:.3f} | {r['share_of_step']:.2f} |"
        )
    for legs, jac in dict.fromkeys((r["legs"], r["jacobian"]) for r in rows):
        mine = [r for r in rows if (r["legs"], r["jacobian"]) == (legs, jac)]
        stage_ms = [r["ms"] for r in mine if r["stage"] not in ("loop", "step")]
        step = next(r["ms"] for r in mine if r["stage"] == "step")
        same = "exactly" if mine[0]["stages_compose"] else "NOT"
        n, parts = len(stage_ms), sum(stage_ms)
        which = "the stages" if n == len(STAGES) else f"{n} of {len(STAGES)} stages"
        lines.append(f"\n{legs} legs, {jac}: sum of {which} {parts:.3f} ms = "
                     f"{parts / step:.2f} x the whole step ({step:.3f} ms); the stages in order "
                     f"give {same} mjx.step's next state")  # fmt: skip
    return "\n".join(lines)


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", default="6,20", help="leg counts")
    ap.add_argument("--batch", type=int, default=128, help="trials per call")
    ap.add_argument("--jacobian", default="auto,dense", help=f"modes, of {', '.join(lp.JACOBIANS)}")
    ap.add_argument("--min-time", type=float, default=1.0, help="timed seconds per stage")
    names = ", ".join(n for n, _ in STAGES)
    ap.add_argument("--stages", help=f"stages to time (default all: {names})")
    ap.add_argument("--out", type=pathlib.Path, help="JSON file (and a .md table beside it)")
    args = ap.parse_args(argv)
    args.robots = _ints(args.robots)
    for n in args.robots:
        robots.load_robot(
            n, PROFILE_BODY
        )  # a clear error for a robot that does not exist, before compiling
    if args.stages is not None:
        args.stages = tuple(args.stages.split(","))
        if unknown := [s for s in args.stages if s not in dict(STAGES)]:
            ap.error(f"--stages: no stage {', '.join(unknown)}; the stages: {names}")
    args.jacobian = args.jacobian.split(",")
    for j in args.jacobian:
        lp.Settings(jacobian=j)
    if args.batch < 1:
        ap.error(f"--batch must be >= 1, got {args.batch}")
    return args


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    env = environment()
    print(f"device: {env['device_kind']} ({env['platform']}) | jax {env['jax']} | "
          f"mujoco-mjx {env['mujoco_mjx']} | batch {args.batch}")  # fmt: skip
    rows: list[dict] = []
    for n in args.robots:
        for j in args.jacobian:
            sparse = support.is_sparse(
                lp.physics_model(robots.load_robot(n, PROFILE_BODY), lp.Settings())
            )
            if j == "dense" and "auto" in args.jacobian and not sparse:
                print(f"  {n:>2} legs: dense is what auto chose; not run twice")
                continue
            rows += profile(n, j, args.batch, args.min_time, args.stages)
            if args.out:
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps(dict(env=env, rows=rows), indent=1))
    table = markdown(rows)
    print(table)
    if args.out:
        args.out.with_suffix(".md").write_text(table + "\n")
    return rows


if __name__ == "__main__":
    main()
