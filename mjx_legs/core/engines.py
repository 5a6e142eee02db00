"""The engines of the closed loop, by name: the one place where an engine is chosen.

Every engine runs the same trials (:class:`mjx_legs.core.loop.TrialParams` and one JAX key per
trial) through the same controllers and sensing (:func:`mjx_legs.core.loop.make_loop`) and
steps its own physics; every engine's :meth:`Engine.run_trials` has one signature::

    get(name).run_trials(robot, settings, params, keys, **options) -> Record

params: TrialParams with a leading trial axis N on every leaf; keys: (N,) JAX keys. The
:class:`mjx_legs.core.loop.Record` holds numpy arrays with the same leading axis N. Engines
(:data:`ENGINES`):

- ``"mjx"``: MuJoCo MJX, the whole loop one XLA program on the default device (CPU or GPU;
  :mod:`mjx_legs.core.rollout`), ``settings.physics`` picking MJX's JAX physics or MuJoCo Warp
  (:mod:`mjx_legs.core.warp_physics`). Its program ``jit(vmap(make_rollout(robot, settings)))``
  is kept per (robot set, settings) in this process (:func:`mjx_program`), compiled once per
  batch shape. No options.
- ``"c"``: MuJoCo's C engine on the host's cores, the controllers jitted on the host
  (:func:`mjx_legs.core.cengine.run_trials`). Option ``workers``: processes (default one per
  core, at most N; 1 runs in this process).

What the layers above need to know of an engine without asking its name is an attribute of
:class:`Engine`: whether a study runs it through compiled study executables, whether one run
takes body variants of several segment layouts, which ``Settings.physics`` it takes, and the
hardware it runs on. :func:`record_metrics` computes every metric of a batch of records of any
engine on the host.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence

import jax

from mjx_legs.core import cengine, metrics
from mjx_legs.core import robots as rb
from mjx_legs.core import rollout as ro
from mjx_legs.core.loop import PHYSICS, Record, Settings, TrialParams


@dataclasses.dataclass(frozen=True)
class Engine:
    """One engine of the closed loop (see the module docstring).

    name: its name in :data:`ENGINES` (the study field ``engine``); label: how a sentence
    names it; description: one line. run: its own ``run(robot, settings, params, keys,
    **options) -> Record``, called by :meth:`run_trials`; options: the keyword options it
    takes. study_program: a study runs its chunks through compiled, device-placed study
    executables (:mod:`mjx_legs.study.compile`); otherwise chunk by chunk through
    :meth:`run_trials`. mixed_layouts: one run takes body variants of several segment layouts
    (kinematic trees); the MJX program holds one. physics: the ``Settings.physics`` values it
    takes (the C engine steps MuJoCo's own physics: only the default). devices_of:
    ``devices -> (platform, device kind)`` it runs on (:meth:`hardware`).
    """

    name: str
    label: str
    description: str
    run: Callable[..., Record]
    options: tuple[str, ...]
    study_program: bool
    mixed_layouts: bool
    physics: tuple[str, ...]
    devices_of: Callable[[Sequence[jax.Device]], tuple[str, str]]

    def run_trials(
        self,
        robot: rb.Robot | rb.RobotSet,
        settings: Settings,
        params: TrialParams,
        keys: jax.Array,
        **options,
    ) -> Record:
        """Run N trials: batched ``params`` and (N,) ``keys`` in, a Record of numpy arrays
        (N, T, ...) out. ``options`` are the engine's own (:attr:`options`); one given as None
        means the engine's default, so a caller may pass it whatever the engine."""
        given = {k: v for k, v in options.items() if v is not None}
        if unknown := sorted(set(given) - set(self.options)):
            takes = ", ".join(self.options) or "none"
            raise TypeError(
                f"engine {self.name!r} takes no option {', '.join(unknown)} (its options: {takes})"
            )
        return self.run(robot, settings, params, keys, **given)

    def hardware(self, devices: Sequence[jax.Device] | None = None) -> tuple[str, str]:
        """(platform, device kind) the engine runs on, given the JAX devices of the run
        (default: this process's first local device)."""
        return self.devices_of(list(devices or jax.local_devices()[:1]))


@functools.cache
def mjx_program(robot: rb.Robot | rb.RobotSet, settings: Settings):
    """The MJX engine's program for ``robot`` under ``settings``:
    ``jax.jit(jax.vmap(make_rollout(robot, settings)))``, one per (robot set, settings) in this
    process (XLA compiles it once per batch shape)."""
    return _program(rb.robot_set(robot), settings)


@functools.cache
def _program(rset: rb.RobotSet, settings: Settings):
    return jax.jit(jax.vmap(ro.make_rollout(rset, settings)))


def _run_mjx(robot, settings: Settings, params: TrialParams, keys: jax.Array) -> Record:
    return jax.device_get(mjx_program(robot, settings)(params, keys))


def _first_device(devices: Sequence[jax.Device]) -> tuple[str, str]:
    return devices[0].platform, devices[0].device_kind


def _host_cores(devices: Sequence[jax.Device]) -> tuple[str, str]:
    # The C engine runs on the host's CPU whatever devices JAX has.
    return "cpu", f"{cengine.host_cores()} host cores"


_REGISTRY = {
    "mjx": Engine(
        name="mjx",
        label="MJX",
        description="MuJoCo MJX: the whole closed loop one compiled XLA program (CPU or GPU)",
        run=_run_mjx,
        options=(),
        study_program=True,
        mixed_layouts=False,
        physics=PHYSICS,
        devices_of=_first_device,
    ),
    "c": Engine(
        name="c",
        label="the C engine",
        description="MuJoCo's C engine on the host's cores, the controllers jitted on the host",
        run=cengine.run_trials,
        options=("workers",),
        study_program=False,
        mixed_layouts=True,
        physics=("jax",),
        devices_of=_host_cores,
    ),
}
# The engines' names: the study field ``engine``'s choices, every engine option of the sweeps.
ENGINES = tuple(_REGISTRY)  # ("mjx", "c")


def get(name: str) -> Engine:
    """The engine called ``name``; ValueError naming the value and the allowed names."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown engine {name!r}: one of {', '.join(ENGINES)}") from None


@functools.cache
def record_metrics(settings: Settings):
    """``metrics(record, disabled, amputation_time)``: :func:`mjx_legs.core.metrics.rollout_metrics`
    of a batch of records of ``settings`` from any engine (leading axis N on every argument),
    jitted in this process and kept per settings."""
    times = settings.record_times()
    return jax.jit(jax.vmap(lambda r, d, t: metrics.rollout_metrics(r, times, d, t)))
