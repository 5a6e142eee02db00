"""The CPU peer to beat: the same closed loop on the MuJoCo C engine, all host cores.

The same MJCF (``mjx_legs.core.rollout.physics_model``: same timestep, solver and iterations) is
stepped by ``mujoco.mj_step`` in float64, one ``MjData`` per trial, spread over a
``ThreadPoolExecutor`` (``mj_step`` releases the GIL, so the threads run the physics in
parallel), or over processes (:func:`run_peer_processes`, for hosts with many cores, where the
threads' per-tick Python work queues for the GIL). The per-leg controller of
:mod:`mjx_legs.core.controller` runs as its numpy reference (``tests/reference.py``, the one the
controller's tests check it against), vectorized over trials x legs.
Each thread owns a contiguous chunk of trials and runs it through the whole horizon (physics of
each trial, then one numpy controller call for the chunk), so threads never wait for each other
at a tick and one thread's numpy work overlaps the others' physics.

One controller tick mirrors ``mjx_legs.core.rollout`` step by step:

1. physics: ``substeps`` C-engine steps per trial (``mj_step(m, d, nstep=substeps)``) with the
   joint targets of the previous tick held;
2. sensing: touch ``sensordata`` / weight per leg (x ``load_unit``), clipped to [0, 1], plus
   Gaussian noise of std ``noise_std``;
3. control: every leg's controller ticks (same equations, same order); legs disabled by an
   amputation keep their frozen state and a held posture.

Why a thread pool and not ``mujoco.rollout``: ``mujoco.rollout`` restarts every call from a
``mjSTATE_FULLPHYSICS`` state, which does not include the solver warm start
(``qacc_warmstart``), and it does not return the final one. A closed loop calls it once per tick,
so the Newton solver (3 iterations) would start cold every tick, unlike MJX and unlike
``mj_step``: a different computation. Persistent ``MjData`` keep the warm start, as MJX does.

Randomness: noise comes from ``numpy.random.default_rng(seed)`` per trial, not from JAX's
stream, so noisy runs agree with MJX in distribution only; with ``noise_std = 0`` and no jitter
they compute the same thing up to float32 round-off (BENCHMARKS.md, tests/bench/test_cpu_peer.py).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
import time
from collections.abc import Callable

import jax
import mujoco
import numpy as np

from mjx_legs.core import rollout as rl
from mjx_legs.core import sensing as sn
from mjx_legs.core.cengine import chunk_bounds
from mjx_legs.core.robots import Robot
from mjx_legs.core.robots import load_robot as _load_robot
from tests.reference import (
    NpControllerParams,
    NpLegState,
    np_command_to_angle,
    np_init_state,
    np_leg_step,
    np_motor_commands,
)

# The C engine keeps MuJoCo's own mass-matrix choice ("auto": sparse from nv >= 60), whatever
# the MJX settings say: for the C engine it is the faster layout of the 20-legged model
# (BENCHMARKS.md, "Figures formerly in the code"). The layout changes round-off only, so the
# trajectories still agree (BENCHMARKS.md).
PEER_JACOBIAN = "auto"

# The peer implements the as-written model (position servos; one load signal, clip(force /
# weight per leg, 0, 1) + noise, for CPG and error): benchmarks time that model on both sides.
PEER_BODY = "as_written"
PEER_SENSING = sn.AS_WRITTEN


def load_robot(n_legs: int) -> Robot:
    """The peer's robot: the as-written body of ``n_legs`` legs."""
    return _load_robot(n_legs, PEER_BODY)


def peer_params(robot, **overrides):
    """``rollout.default_params`` with the peer's (as-written) sensing."""
    return rl.default_params(robot, sensing=PEER_SENSING, **overrides)


# ------------------------------------------------------------------------------------------
# The closed loop on the C engine
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PeerResult:
    """A peer run: its record (numpy leaves, shapes of a vmapped ``rl.Record``) and timing."""

    record: rl.Record
    wall_s: float  # wall time of the tick loop (setup excluded) [s]
    cpu_s: float  # CPU time of the whole process (all threads) over the same span [s]
    physics_steps: int  # C-engine steps per trial
    n_trials: int
    n_threads: int

    @property
    def steps_per_s(self) -> float:
        """Robot-steps per wall second: physics steps x trials / wall s."""
        return self.physics_steps * self.n_trials / self.wall_s

    @property
    def cores_used(self) -> float:
        """CPU s / wall s: about n_threads when the threads really ran in parallel."""
        return self.cpu_s / self.wall_s


def _scalar(x) -> float:
    v = np.asarray(x, np.float64)
    if v.ndim:
        raise ValueError("the peer shares one TrialParams between all its trials (scalar leaves)")
    return float(v)


def run_peer(
    robot: Robot,
    settings: rl.Settings,
    params: rl.TrialParams,
    seeds: np.ndarray | list[int] | range,
    n_threads: int = 1,
    start: Callable[[], object] | None = None,
) -> PeerResult:
    """Run ``len(seeds)`` trials of the closed loop on the C engine with ``n_threads`` threads.

    The trials are split into ``n_threads`` contiguous chunks; each thread runs its chunk
    through the whole horizon (physics per trial, then the numpy controller for the chunk's
    trials x legs at once), so threads never wait for each other within a run. Trials are
    independent: the records do not depend on ``n_threads``.

    Args:
      robot, settings: as for ``mjx_legs.core.rollout.make_rollout``.
      params: one trial's parameters, shared by every trial (``disabled`` (L,), scalars else).
      seeds: (N,) one integer per trial: its noise and jitter stream.
      n_threads: worker threads; 1 runs everything on the calling thread.
      start: called once every trial is set up, just before the timed loop (a barrier, so that
        the workers of :func:`run_peer_processes` start their loops together).
    """
    seeds = [int(s) for s in seeds]
    n, n_legs = len(seeds), robot.n_legs
    p = NpControllerParams.of(params.controller)
    noise_std, load_unit = _scalar(params.noise_std), _scalar(params.sensing.load_unit)
    amputation_time, lift = _scalar(params.amputation_time), _scalar(params.amputation_mode) < 0.5
    disabled = np.broadcast_to(np.asarray(params.disabled) > 0.5, (n_legs,))
    joint_jitter, yaw_jitter = _scalar(params.joint_jitter), _scalar(params.yaw_jitter)

    m = rl.physics_model(robot, dataclasses.replace(settings, jacobian=PEER_JACOBIAN))
    m.geom_friction[:, 0] *= _scalar(params.friction)
    act_flat = robot.leg_actuators.ravel()  # (3 L,) actuator ids, leg-major as targets
    touch_adr, root = robot.touch_adr, robot.root_body
    weight = robot.weight_per_leg
    ranges = robot.joint_ranges
    lift_target = np_command_to_angle(np.asarray(rl.LIFT_COMMAND), ranges)  # (3,)
    dt = settings.control_dt

    T = settings.n_records
    nq_rec = m.nq if settings.record_qpos else 0
    rec = dict(
        pos=np.zeros((n, T, 3)),
        yaw=np.zeros((n, T)),
        up_z=np.zeros((n, T)),
        o=np.zeros((n, T, n_legs, 2)),
        alpha=np.zeros((n, T, n_legs)),
        feedback=np.zeros((n, T, n_legs)),
        load=np.zeros((n, T, n_legs)),
        f_pred=np.zeros((n, T, n_legs)),
        error=np.zeros((n, T, n_legs)),
        expected=np.zeros((n, T, n_legs)),
        contact=np.zeros((n, T, n_legs), bool),
        active=np.zeros((n, T, n_legs), bool),
        qpos=np.zeros((n, T, nq_rec)),
    )

    def init(lo: int, hi: int):
        """MjData of trials lo:hi in the neutral stance (+ jitter), and their noise streams."""
        rngs = [np.random.default_rng(s) for s in seeds[lo:hi]]
        datas = []
        for rng in rngs:
            d = mujoco.MjData(m)
            qpos = robot.stand_qpos.copy()
            qpos[robot.leg_qpos_adr] += joint_jitter * rng.standard_normal(robot.leg_qpos_adr.shape)
            yaw = yaw_jitter * rng.standard_normal()
            qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
            d.qpos[:] = qpos
            mujoco.mj_forward(m, d)
            datas.append(d)
        return datas, rngs

    def run_chunk(lo: int, hi: int, datas: list[mujoco.MjData], rngs) -> None:
        """The closed loop of trials lo:hi, written into ``rec[...][lo:hi]``."""
        k_trials = hi - lo
        legs = np_init_state(k_trials, n_legs)  # controllers in phase, alpha = 0
        targets = np_command_to_angle(np_motor_commands(legs.o, legs.psi, p.lift_sign)[1], ranges)
        force = np.zeros((k_trials, n_legs))
        pos = np.zeros((k_trials, 3))
        xmat = np.zeros((k_trials, 9))
        qpos = np.zeros((k_trials, nq_rec))
        for k in range(settings.n_ticks):
            # 1. physics with last tick's targets (mj_step releases the GIL)
            for i, d in enumerate(datas):
                d.ctrl[act_flat] = targets[i].ravel()
                mujoco.mj_step(m, d, nstep=settings.substeps)
                force[i] = d.sensordata[touch_adr]
                pos[i] = d.xpos[root]
                xmat[i] = d.xmat[root]
                if nq_rec:
                    qpos[i] = d.qpos
            t = (k + 1) * dt
            # 2. sensing
            clean = np.clip(force / (weight * load_unit), 0.0, 1.0)
            noise = np.stack([r.standard_normal(n_legs) for r in rngs]) if noise_std else 0.0
            load = clean + noise_std * noise
            # 3. control, one independent controller per leg
            new_legs, cmd, sig = np_leg_step(legs, load, load, p)
            active = ~(disabled & (t >= amputation_time))  # (L,)
            legs = NpLegState(
                **{
                    f.name: np.where(
                        active.reshape((n_legs,) + (1,) * (getattr(legs, f.name).ndim - 2)),
                        getattr(new_legs, f.name),
                        getattr(legs, f.name),
                    )
                    for f in dataclasses.fields(NpLegState)
                }
            )
            held = np.where(lift, lift_target, targets)
            targets = np.where(active[:, None], np_command_to_angle(cmd, ranges), held)
            if (k + 1) % settings.record_every == 0:
                j, sl = k // settings.record_every, slice(lo, hi)
                rec["pos"][sl, j] = pos
                rec["yaw"][sl, j] = np.arctan2(xmat[:, 3], xmat[:, 0])
                rec["up_z"][sl, j] = xmat[:, 8]
                rec["o"][sl, j] = legs.o
                rec["alpha"][sl, j] = sig["alpha"]
                rec["feedback"][sl, j] = load  # as-written sensing: one signal for both
                rec["load"][sl, j] = load
                rec["f_pred"][sl, j] = legs.f_pred
                rec["error"][sl, j] = sig["error"]
                rec["expected"][sl, j] = sig["expected"]
                rec["contact"][sl, j] = force > rl.CONTACT_THRESHOLD * weight
                rec["active"][sl, j] = active
                rec["qpos"][sl, j] = qpos

    chunks = chunk_bounds(n, n_threads)
    states = [init(lo, hi) for lo, hi in chunks]
    if start is not None:
        start()
    t0, c0 = time.perf_counter(), time.process_time()
    if len(chunks) == 1:
        run_chunk(*chunks[0], *states[0])
    else:
        with concurrent.futures.ThreadPoolExecutor(len(chunks)) as pool:
            jobs = zip(chunks, states, strict=True)
            futures = [pool.submit(run_chunk, *c, *st) for c, st in jobs]
            for f in futures:
                f.result()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return PeerResult(
        record=rl.Record(**rec),
        wall_s=wall,
        cpu_s=cpu,
        physics_steps=settings.n_ticks * settings.substeps,
        n_trials=n,
        n_threads=len(chunks),
    )


def run_peer_processes(
    n_legs: int,
    settings: rl.Settings,
    params: rl.TrialParams,
    seeds: np.ndarray | list[int] | range,
    n_workers: int,
    repeats: int = 1,
) -> list[PeerResult]:
    """:func:`run_peer` over ``n_workers`` processes, one thread each: the GIL-free peer.

    The thread pool of :func:`run_peer` shares one interpreter, and its per-tick Python and numpy
    work (setting controls, reading sensors, the controller) holds the GIL, so on many cores its
    threads queue for it instead of stepping physics. Here each worker process runs a contiguous
    chunk of the trials, as one thread of :func:`run_peer` does. The workers build their
    ``MjData`` first and wait at a barrier, so their timed loops run together; the run's wall
    time is the slowest worker's loop, its CPU time the sum of theirs. Process start-up and
    imports are not timed, and happen once for ``repeats`` runs (one result each, in order).
    Trials are independent: the records equal :func:`run_peer`'s.
    """
    seeds = [int(s) for s in seeds]
    params = jax.tree.map(np.asarray, params)  # plain arrays: workers never touch a JAX device
    chunks = [seeds[lo:hi] for lo, hi in chunk_bounds(len(seeds), n_workers)]
    ctx = multiprocessing.get_context("spawn")  # fork is unsafe once JAX has started threads
    with ctx.Manager() as manager:
        barrier = manager.Barrier(len(chunks))
        with concurrent.futures.ProcessPoolExecutor(
            len(chunks), mp_context=ctx, initializer=_worker_init
        ) as pool:
            futures = [
                pool.submit(_worker, n_legs, settings, params, c, barrier.wait, repeats)
                for c in chunks
            ]
            parts = [f.result() for f in futures]  # (worker, repeat)
    return [
        PeerResult(
            record=jax.tree.map(lambda *xs: np.concatenate(xs), *[r.record for r in runs]),
            wall_s=max(r.wall_s for r in runs),
            cpu_s=sum(r.cpu_s for r in runs),
            physics_steps=runs[0].physics_steps,
            n_trials=len(seeds),
            n_threads=len(chunks),
        )
        for runs in zip(*parts, strict=True)
    ]


def _worker_init() -> None:
    # A worker only steps the C engine; keep JAX (imported with mjx_legs) off the GPU, where
    # every process would otherwise reserve most of the device's memory.
    jax.config.update("jax_platforms", "cpu")


def _worker(n_legs, settings, params, seeds, start, repeats) -> list[PeerResult]:
    robot = load_robot(n_legs)
    return [run_peer(robot, settings, params, seeds, 1, start=start) for _ in range(repeats)]
