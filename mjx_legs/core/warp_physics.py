"""MuJoCo Warp as the MJX engine's physics step (``Settings.physics = "warp"``).

MJX runs MuJoCo Warp's GPU kernels through JAX's FFI (the warp-lang package, the "warp" extra:
:func:`warp_installed`, :func:`require_warp`). The closed loop is the MJX engine's
(:func:`mjx_legs.core.rollout.make_rollout`): the same model, substeps and servo law, the rest of
the loop the same JAX code in the same compiled program; only the tick's physics differs:

- :func:`put_models`: the trials' MJX-Warp models, built on the host one at a time (MJX sets
  Warp's process-wide default device while it builds them), with Warp's overflow warnings
  limited to lost contacts and constraint rows;
- :func:`make_warp_tick`: one tick's substeps on a batch of trials (Warp's "worlds"), whose
  contact buffer is sized for the batch under ``vmap`` (:func:`warp_capacity`), the trials'
  state between ticks kept in a :class:`WarpState`;
- :func:`check_warp_overflow`: after the rollout, a host check that raises naming every trial
  that ran out of contact or constraint capacity (dropped contacts are an error, never a
  result).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import threading
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_legs.core.loop import Record

# MuJoCo Warp's per-trial overflow flags (mujoco_warp OverflowType) that mean lost contacts or
# constraint rows: every flag but ITERATIONS (512) and LS_ITERATIONS (1024), which say that the
# solver stopped at its iteration limit, as MJX's JAX physics does at the same limit unreported.
WARP_SOLVER_LIMIT_FLAGS = 512 | 1024
# MJX builds Warp's Model and Data on the host under warp.ScopedDevice("cpu"), which sets Warp's
# process-wide default device: one at a time when programs are traced on several threads.
_HOST = threading.Lock()


def warp_installed() -> bool:
    """Whether the warp-lang package (MuJoCo Warp's kernels) can be imported."""
    return importlib.util.find_spec("warp") is not None


def require_warp() -> None:
    """Raise a RuntimeError saying how to install warp-lang, unless it is installed."""
    if not warp_installed():
        raise RuntimeError(
            "physics='warp' needs the warp-lang package (MuJoCo Warp's kernels), which is not "
            "installed: pip install 'mjx_legs[warp]' (warp-lang==1.18.0), or use physics='jax'"
        )


def put_models(mj_models: list[mujoco.MjModel], device: jax.Device) -> list:
    """The MJX-Warp models of ``mj_models`` on ``device`` (one per body variant).

    Warp's kernels print each overflow of each trial and step: only the capacity ones are
    kept, not the solver's iteration limit, which the study's 3 iterations reach at most steps.
    """
    with _HOST:
        models = [mjx.put_model(m, device=device, impl="warp") for m in mj_models]
    from mujoco.mjx.third_party.mujoco_warp import OverflowType

    warn = int(OverflowType.ALL) & ~WARP_SOLVER_LIMIT_FLAGS
    return [
        m.replace(opt=m.opt.replace(_impl=m.opt._impl.replace(warn_overflow=warn))) for m in models
    ]


def warp_capacity(m: mujoco.MjModel) -> tuple[int, int]:
    """(contacts, constraint rows) one trial of ``m`` can need at most: the sizes MJX's JAX
    physics allocates (every contact of every collision pair, every constraint row), which
    MuJoCo Warp's collision functions and constraints do not exceed."""
    d = jax.eval_shape(lambda: mjx.make_data(m, impl="jax"))
    return d._impl.contact.dist.shape[0], d._impl.efc_J.shape[0]


# WarpState's fields copied to and from MuJoCo Warp's Data: MuJoCo's state for these models,
# then what the loop reads after a tick.
_MUJOCO_STATE = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "time")
_LOOP_READS = ("sensordata", "xpos", "xmat")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WarpState:
    """One trial's physics between ticks under ``physics="warp"`` (see :func:`make_warp_tick`).

    MuJoCo's state (qpos, qvel, act, ctrl, qacc_warmstart, time), what the loop reads after a
    tick (sensordata, xpos, xmat: as in MJX's Data), and overflow: MuJoCo Warp's overflow flags
    of every step so far, solver-limit flags left out (int32; 0: nothing lost).
    """

    qpos: jax.Array
    qvel: jax.Array
    act: jax.Array
    ctrl: jax.Array
    qacc_warmstart: jax.Array
    time: jax.Array
    sensordata: jax.Array
    xpos: jax.Array
    xmat: jax.Array
    overflow: jax.Array

    @classmethod
    def initial(cls, m: mujoco.MjModel, qpos: jax.Array) -> WarpState:
        z = lambda *shape: jnp.zeros(shape, jnp.float32)  # noqa: E731
        return cls(
            qpos=qpos,
            qvel=z(m.nv),
            act=z(m.na),
            ctrl=z(m.nu),
            qacc_warmstart=z(m.nv),
            time=z(),
            sensordata=z(m.nsensordata),
            xpos=z(m.nbody, 3),
            xmat=z(m.nbody, 3, 3),
            overflow=jnp.zeros((), jnp.int32),
        )


def _staged(x: np.ndarray) -> jax.Array:
    """A host array as a value of the program being traced: a uniform one as a fill, so that
    the program holds no constant of its size."""
    flat = x.reshape(-1)
    if flat.size and (flat == flat[0]).all():
        return jnp.full(x.shape, flat[0], x.dtype)
    return jnp.asarray(x)


def make_warp_tick(m: mujoco.MjModel, physics: Callable) -> Callable:
    """``tick(model, state, targets, servo) -> state``: one tick's ``physics`` on MuJoCo Warp.

    m: the trials' MjModel (body variants share its sizes); physics(model, data, targets,
    servo) -> data: the tick's substeps over ``mjx.step``; model: the trial's MJX-Warp model;
    state: its :class:`WarpState`.

    MJX-Warp's Data holds the contacts of all trials of a batch (Warp's "worlds") in one buffer
    whose size ``naconmax`` is static, so a Data made before the batch size is known cannot hold
    a batch's contacts. The tick is therefore a ``custom_vmap``: under ``vmap`` it learns the
    batch size B and makes a Data of B trials with room for B times the most contacts one trial
    can have and for its most constraint rows (:func:`warp_capacity`: no trial can run out),
    writes the trials' state into it, runs the substeps (``mjx.step`` vmapped over the trials)
    and returns the new states. Unbatched, it runs one trial. ``vmap`` of ``vmap`` is not
    supported.
    """
    ncon, nefc = warp_capacity(m)
    hosts: dict[int, object] = {}  # batch -> a Data of numpy arrays

    def data_for(batch: int):
        if batch not in hosts:
            with _HOST, jax.ensure_compile_time_eval():
                d = mjx.make_data(m, impl="warp", naconmax=batch * ncon, njmax=nefc)
            hosts[batch] = jax.tree.map(np.asarray, d)
        return jax.tree.map(_staged, hosts[batch])

    def one(d0, model, state: WarpState, targets, servo) -> WarpState:
        d = d0.replace(**{f: getattr(state, f) for f in _MUJOCO_STATE})
        d = physics(model, d, targets, servo)
        lost = d._impl.overflow.astype(jnp.int32) & ~WARP_SOLVER_LIMIT_FLAGS
        return WarpState(
            **{f: getattr(d, f) for f in _MUJOCO_STATE + _LOOP_READS},
            overflow=state.overflow | lost,
        )

    @jax.custom_batching.custom_vmap
    def tick(model, state, targets, servo):
        return one(data_for(1), model, state, targets, servo)

    @tick.def_vmap
    def _tick_batched(axis_size, in_batched, model, state, targets, servo):
        axes = jax.tree.map(lambda b: 0 if b else None, tuple(in_batched))
        d0 = data_for(axis_size)
        out = jax.vmap(lambda *a: one(d0, *a), in_axes=axes)(model, state, targets, servo)
        return out, jax.tree.map(lambda _: True, out)

    return tick


def _raise_on_warp_overflow(overflow: np.ndarray) -> np.ndarray:
    """Host side of :func:`check_warp_overflow`: raise naming the trials that lost contacts."""
    flags = np.atleast_1d(np.asarray(overflow))
    bad = np.flatnonzero(flags)
    if bad.size:
        from mujoco.mjx.third_party.mujoco_warp import OverflowType

        names = sorted({f.name for i in bad for f in OverflowType if f and flags[i] & f})
        raise RuntimeError(
            f"MuJoCo Warp ran out of contact or constraint capacity ({', '.join(names)}) in "
            f"trial(s) {bad[:20].tolist()} of this batch of {flags.size} (index in the batch): "
            "their contacts or constraint rows were dropped, so their results are void"
        )
    return np.ones(np.shape(overflow), bool)


def check_warp_overflow(overflow: jax.Array, record: Record) -> Record:
    """``record``, after a host check that raises naming every trial of the batch whose Warp
    physics overflowed (``overflow`` != 0): dropped contacts are an error, never a result."""
    ok = jax.pure_callback(
        _raise_on_warp_overflow,
        jax.ShapeDtypeStruct(overflow.shape, jnp.bool_),
        overflow,
        vmap_method="expand_dims",
    )
    return dataclasses.replace(record, pos=jnp.where(ok, record.pos, jnp.nan))
