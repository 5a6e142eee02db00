"""The programs the benchmark can time besides the base one: named variants and the stages.

A :class:`Variant` (``--variant NAME:key=value,...``, :func:`parse_variant`) changes Settings
fields, the matmul precision while tracing, XLA compile options, or the stage timed:
"closed-loop" (the full trial), "physics" (:func:`physics_rollout`: the same MJX steps under an
open-loop command, no sensing, controller or record) or "study" (the program studies compile,
:func:`mjx_legs.study.compile.program`: the closed loop plus every metric).
:func:`base_options` are the XLA options every row compiles with.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from mujoco import mjx

from mjx_legs.core import loop as lp


@dataclasses.dataclass(frozen=True)
class Variant:
    """A named change of the benchmarked program, for the optimization study (``--variant``).

    settings: (field, value) overrides of :class:`mjx_legs.core.loop.Settings`;
    precision: ``jax.default_matmul_precision`` while tracing (None: JAX's default);
    options: (name, value) XLA compile options over the run's base options (``base_options``);
    stage: "closed-loop" (the full trial), "physics" (``physics_rollout``: the same MJX steps
    under an open-loop command, no sensing, controller or record) or "study" (the program
    studies compile, :func:`mjx_legs.study.compile.program`: the closed loop plus every metric), for
    the profile by stage.
    """

    name: str = "base"
    settings: tuple[tuple[str, object], ...] = ()
    precision: str | None = None
    options: tuple[tuple[str, object], ...] = ()
    stage: str = "closed-loop"

    def apply(self, settings: lp.Settings) -> lp.Settings:
        return dataclasses.replace(settings, **dict(self.settings))


BASE = Variant()
STAGES = ("closed-loop", "physics", "study")
# Open-loop command of the "physics" stage: every joint swings +-OPEN_LOOP_AMPLITUDE [rad] about
# the stance posture at the CPG's 1.4 Hz, legs in phase, so the feet make and break contact
# as in walking (MJX's Newton solver stops early once converged: a robot standing still
# would cost less per step than a walking one).
OPEN_LOOP_AMPLITUDE = 0.3
OPEN_LOOP_HZ = 1.4
# [rad] std of the random initial joint offsets of the "physics" stage (the study's joint
# jitter). The trials must differ: a vmapped computation that does not depend on the batched
# input is not batched at all, and identical trials would time batch 1 instead of batch B.
OPEN_LOOP_JITTER = 0.02
SETTINGS_FIELDS = tuple(f.name for f in dataclasses.fields(lp.Settings))


def parse_value(text: str):
    """A command-line value: a bool (true/on/yes, false/off/no), an int, a float, else the text."""
    low = text.lower()
    if low in ("true", "on", "yes"):
        return True
    if low in ("false", "off", "no"):
        return False
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_variant(text: str) -> Variant:
    """``"name:key=value,key=value"``: Settings fields, ``matmul_precision``, ``xla_*`` options.

    ``deterministic=off`` is short for ``xla_gpu_deterministic_ops=false``.
    """
    name, sep, body = text.partition(":")
    if not sep or not name or not body:
        raise ValueError(f"--variant {text!r}: expected NAME:key=value[,key=value...]")
    settings, options, precision, stage = [], [], None, "closed-loop"
    for item in body.split(","):
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq:
            raise ValueError(f"--variant {text!r}: {item!r} is not key=value")
        value = parse_value(raw.strip())
        if key in SETTINGS_FIELDS:
            settings.append((key, value))
        elif key == "matmul_precision":
            precision = str(value)
        elif key == "stage":
            if value not in STAGES:
                raise ValueError(f"--variant {text!r}: stage {value!r}, one of {STAGES}")
            stage = str(value)
        elif key == "deterministic":
            options.append(("xla_gpu_deterministic_ops", bool(value)))
        elif key.startswith("xla_"):
            options.append((key, value))
        else:
            allowed = ", ".join(
                SETTINGS_FIELDS + ("matmul_precision", "stage", "deterministic", "xla_*")
            )
            raise ValueError(f"--variant {text!r}: unknown key {key!r}; allowed: {allowed}")
    return Variant(name, tuple(settings), precision, tuple(options), stage)


def base_options(platform: str, deterministic: bool = True) -> tuple[tuple[str, object], ...]:
    """XLA compile options of every row: on GPU, deterministic kernels, as studies run
    (mjx_legs.study.compile sets the same flag through XLA_FLAGS); none on CPU."""
    return (("xla_gpu_deterministic_ops", True),) if platform == "gpu" and deterministic else ()


def physics_rollout(robot, settings: lp.Settings):
    """``run(params, key) -> root positions (n_ticks, 3)``: MJX physics alone, for profiling.

    The same model, substeps and tick loop as :func:`mjx_legs.core.rollout.make_rollout`, driven by
    an open-loop command (OPEN_LOOP_AMPLITUDE at OPEN_LOOP_HZ) instead of the controllers;
    ``key`` draws the initial joint offsets (OPEN_LOOP_JITTER); ``params`` is not read.
    MJX's JAX physics only (``settings.physics`` "jax").
    """
    if settings.physics != "jax":
        raise ValueError(f"stage=physics times MJX's JAX physics, not physics={settings.physics}")
    mx = mjx.put_model(lp.physics_model(robot, settings), device=jax.local_devices()[0])
    act = jnp.asarray(robot.leg_actuators).reshape(-1)
    stand = jnp.asarray(robot.stand_qpos, jnp.float32)[jnp.asarray(robot.leg_qpos_adr)]
    stand = stand.reshape(-1)

    qadr = jnp.asarray(robot.leg_qpos_adr)

    def run(params, key):
        del params
        qpos = jnp.asarray(robot.stand_qpos, jnp.float32)
        qpos = qpos.at[qadr].add(OPEN_LOOP_JITTER * jax.random.normal(key, qadr.shape))
        data = mjx.make_data(mx).replace(qpos=qpos)  # the first step computes forward itself

        def tick(data, k):
            phase = 2 * jnp.pi * OPEN_LOOP_HZ * k * settings.control_dt
            ctrl = data.ctrl.at[act].set(stand + OPEN_LOOP_AMPLITUDE * jnp.sin(phase))
            data, _ = jax.lax.scan(
                lambda d, _: (mjx.step(mx, d), None),
                data.replace(ctrl=ctrl),
                None,
                settings.substeps,
                unroll=settings.unroll,
            )
            return data, data.xpos[robot.root_body]

        return jax.lax.scan(tick, data, jnp.arange(settings.n_ticks))[1]

    return run
