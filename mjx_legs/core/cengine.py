"""The closed loop on MuJoCo's C engine: the second engine of the same trials.

:func:`run_trials` runs a batch of trials, given as every engine takes them (batched
:class:`mjx_legs.core.loop.TrialParams` and one JAX key per trial), and returns the same
:class:`mjx_legs.core.loop.Record` as the MJX engine, as numpy arrays (the engine "c" of
:mod:`mjx_legs.core.engines`). Only the physics differs:

- physics: ``mujoco.mj_step`` in float64 on the model of :func:`loop.physics_model` (same
  timestep, solver, iterations and servo scheme), one ``MjData`` per trial, the trial's own
  friction; a velocity servo's torque is recomputed before every physics step from the joint
  state (the numpy twin :func:`mjx_legs.core.servo.np_servo_torque`), a position servo takes its
  target once per tick;
- sensing and control: the very functions the MJX rollout traces (:func:`loop.make_loop`),
  jitted on the host and vmapped over the trials of a worker, one call per tick; the initial
  pose and the sensor noise come from the same per-trial keys, so both engines draw the same
  numbers.

Trials are split into contiguous chunks over worker processes (one per core by default), kept
for the later calls of the process, so that they start and compile their controllers once. A
trial's result does not depend on the chunking: each trial has its own ``MjData`` and the
controllers of different trials never interact.

MuJoCo's own mass-matrix layout (``jacobian = "auto"``) is used whatever the settings say: it
changes round-off only, and it is the faster layout for the C engine.
"""

from __future__ import annotations

import concurrent.futures
import copy
import dataclasses
import functools
import multiprocessing
import os
from concurrent.futures.process import BrokenProcessPool

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_legs.core import loop as lp
from mjx_legs.core import robots as rb
from mjx_legs.core.servo import np_servo_torque

C_JACOBIAN = "auto"


def host_cores() -> int:
    """Cores this process may run on (its affinity mask, which may be less than cpu_count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def chunk_bounds(n: int, k: int) -> list[tuple[int, int]]:
    """(lo, hi) of ``min(k, n)`` contiguous, near-equal chunks of ``range(n)``."""
    bounds = np.linspace(0, n, max(1, min(k, n)) + 1).round().astype(int)
    return [(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]


def run_trials(
    robot: rb.Robot | rb.RobotSet,
    settings: lp.Settings,
    params: lp.TrialParams,
    keys: jax.Array,
    workers: int | None = None,
) -> lp.Record:
    """Run N trials on the C engine: the MJX rollout's inputs in, its Record out (numpy).

    params: TrialParams with a leading trial axis N on every leaf; keys: (N,) JAX keys (typed
    keys or raw uint32 key data). workers: processes (default: one per core, at most N);
    1 runs in this process. Returns a :class:`loop.Record` of numpy arrays, (N, T, ...).
    Variants of several segment layouts (kinematic trees) run one layout after the other.
    """
    params = jax.tree.map(np.asarray, params)
    keys = np.asarray(jax.random.key_data(keys) if _typed(keys) else keys)
    n = keys.shape[0]
    rset = rb.robot_set(robot)
    if len(rset.layouts()) > 1:
        return _run_by_layout(rset, settings, params, keys, workers)
    workers = min(workers or host_cores(), n)
    if workers <= 1:
        return _run_chunk(rset, settings, params, keys)
    parts = chunk_bounds(n, workers)
    take = lambda lo, hi: jax.tree.map(lambda x: x[lo:hi], params)  # noqa: E731
    pool = _pool(workers)
    futures = [
        pool.submit(_run_chunk, rset, settings, take(lo, hi), keys[lo:hi]) for lo, hi in parts
    ]
    try:
        records = [f.result() for f in futures]
    except BrokenProcessPool:
        _POOLS.pop(workers, None)  # a worker died (killed, out of memory): start afresh next time
        raise
    return jax.tree.map(lambda *xs: np.concatenate(xs), *records)


def _run_by_layout(
    rset: rb.RobotSet, settings: lp.Settings, params, keys: np.ndarray, workers: int | None
) -> lp.Record:
    """:func:`run_trials` of a set whose members differ in segment layout: the trials of each
    layout as one call on the members of that layout, the records put back in trial order."""
    if settings.record_qpos:
        raise ValueError(
            "record_qpos: the joint positions of robots of different segment layouts "
            f"({', '.join(r.label for r in rset.members)}) differ in size; run them apart"
        )
    body = np.asarray(params.body).astype(int)
    parts = []
    for index in rset.layouts().values():
        rows = np.flatnonzero(np.isin(body, index))
        if not rows.size:
            continue
        remap = np.zeros(len(rset.members), np.float32)
        remap[list(index)] = np.arange(len(index))
        sub = jax.tree.map(lambda x: x[rows], params)  # noqa: B023
        sub = dataclasses.replace(sub, body=remap[body[rows]])
        members = rb.RobotSet(tuple(rset.members[i] for i in index))
        parts.append((rows, run_trials(members, settings, sub, keys[rows], workers)))

    def gather(*xs):
        out = np.zeros((len(body), *xs[0].shape[1:]), xs[0].dtype)
        for (rows, _), x in zip(parts, xs, strict=True):
            out[rows] = x
        return out

    return jax.tree.map(gather, *[r for _, r in parts])


def _typed(keys) -> bool:
    return isinstance(keys, jax.Array) and jnp.issubdtype(keys.dtype, jax.dtypes.prng_key)


# Worker pools of this process by size, kept between calls: a worker keeps its jitted
# controllers (_controllers), so later calls (a study's next chunk) neither start processes
# nor compile again.
_POOLS: dict[int, concurrent.futures.ProcessPoolExecutor] = {}


def _pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    if workers not in _POOLS:
        ctx = multiprocessing.get_context("spawn")  # fork is unsafe once JAX has started threads
        _POOLS[workers] = concurrent.futures.ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_worker_init, initargs=(_worker_xla_flags(),)
        )
    return _POOLS[workers]


def _worker_init(xla_flags: str) -> None:
    # Before the worker's first JAX call: the host CPU only (a worker on a GPU host would
    # otherwise reserve device memory), one XLA thread (the workers fill the cores, one each).
    os.environ["XLA_FLAGS"] = xla_flags
    jax.config.update("jax_platforms", "cpu")


def _worker_xla_flags() -> str:
    extra = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    return f"{os.environ.get('XLA_FLAGS', '')} {extra}".strip()


@functools.cache
def _controllers(rset: rb.RobotSet, settings: lp.Settings):
    """(loop, init, control): the loop's functions jitted and vmapped over trials, kept for
    later calls of this process (a new closure would compile again)."""
    loop = lp.make_loop(rset, settings)
    init = jax.jit(jax.vmap(loop.init))
    control = jax.jit(jax.vmap(loop.control, in_axes=(0, 0, None, 0, 0)))
    return loop, init, control


def _run_chunk(
    rset: rb.RobotSet, settings: lp.Settings, params: lp.TrialParams, key_data: np.ndarray
) -> lp.Record:
    """The closed loop of one chunk of trials, in this process."""
    first = rset.members[0]
    n, n_legs = key_data.shape[0], first.n_legs
    loop, init, control = _controllers(rset, settings)
    keys = jax.random.wrap_key_data(jnp.asarray(key_data))
    qpos0, state, noise_keys = init(params, keys)
    qpos0 = np.asarray(qpos0, np.float64)

    c_settings = dataclasses.replace(settings, jacobian=C_JACOBIAN)
    base = [lp.physics_model(r, c_settings) for r in rset.members]
    body = np.asarray(params.body).astype(int)
    models, datas = [], []
    for i in range(n):
        m = copy.deepcopy(base[body[i]])
        m.geom_friction[:, 0] *= float(params.friction[i])
        d = mujoco.MjData(m)
        d.qpos[:] = qpos0[i]
        models.append(m)
        datas.append(d)

    servo = jax.tree.map(lambda x: x[body], loop.servos)  # (N, ...) per trial
    velocity = np.asarray(servo.velocity) > 0.5  # (N,)
    vel_idx = np.flatnonzero(velocity)
    pos_idx = np.flatnonzero(~velocity)
    # (Nv, 1, 1) scalars and (Nv, 1, 3) damp: broadcast over (Nv, L, 3) joints
    vservo = jax.tree.map(
        lambda x: np.asarray(x, np.float64)[vel_idx].reshape(
            len(vel_idx), 1, x.shape[1] if x.ndim > 1 else 1
        ),
        servo,
    )
    implicit = settings.servo_scheme == "implicit"
    ranges = loop.ranges
    span = ranges[:, 1] - ranges[:, 0]
    act = first.leg_actuators.ravel()
    qadr, dadr = first.leg_qpos_adr.ravel(), first.leg_dof_adr.ravel()
    touch_adr, root = first.touch_adr, first.root_body

    T = settings.n_records
    nq_rec = first.mj_model.nq if settings.record_qpos else 0
    out = {
        "pos": np.zeros((n, T, 3), np.float32),
        "yaw": np.zeros((n, T), np.float32),
        "up_z": np.zeros((n, T), np.float32),
        "qpos": np.zeros((n, T, nq_rec), np.float32),
    }
    frames: dict[str, np.ndarray] = {}
    force = np.zeros((n, n_legs))
    q = np.zeros((len(vel_idx), n_legs * 3))
    qd = np.zeros_like(q)

    for k in range(settings.n_ticks):
        targets = np.asarray(state.targets, np.float64)  # (N, L, 3)
        # 1. physics with last tick's targets
        for i in pos_idx:
            datas[i].ctrl[act] = targets[i].ravel()
            mujoco.mj_step(models[i], datas[i], nstep=settings.substeps)
        if len(vel_idx):
            vt = targets[vel_idx]
            for _ in range(settings.substeps):
                for j, i in enumerate(vel_idx):
                    q[j] = datas[i].qpos[qadr]
                    qd[j] = datas[i].qvel[dadr]
                tau = np_servo_torque(
                    vt, q.reshape(vt.shape), qd.reshape(vt.shape), span, vservo, implicit
                ).reshape(len(vel_idx), -1)
                for j, i in enumerate(vel_idx):
                    datas[i].ctrl[act] = tau[j]
                    mujoco.mj_step(models[i], datas[i])
        for i, d in enumerate(datas):
            force[i] = d.sensordata[touch_adr]
        # 2-3. sensing and control (the MJX rollout's functions)
        state, frame = control(params, noise_keys, k, force.astype(np.float32), state)
        if (k + 1) % settings.record_every:
            continue
        r = k // settings.record_every
        for i, d in enumerate(datas):
            xmat = d.xmat[root]
            out["pos"][i, r] = d.xpos[root]
            out["yaw"][i, r] = np.arctan2(xmat[3], xmat[0])
            out["up_z"][i, r] = xmat[8]
            if nq_rec:
                out["qpos"][i, r] = d.qpos
        for name, x in frame.items():
            x = np.asarray(x)
            if name not in frames:
                frames[name] = np.zeros((n, T, *x.shape[1:]), x.dtype)
            frames[name][:, r] = x
    return lp.Record(**out, **frames)
