"""The per-leg neural controller of docs/model.md §1, as pure JAX functions for ONE leg.

Each leg owns one copy: a 2-neuron CPG nudged by its own foot load, post-processing into
three joint targets, a forward model predicting the foot load from an efference copy of the
CTr command, and a dual-rate learner that sets the feedback strength ``alpha``. Copies are
never connected: batching over legs (and trials) is a ``jax.vmap`` at the call site.

One call of :func:`leg_step` is one controller tick (1/27 s). Time indices in comments follow
model.md §1: the tick reads ``F(t)`` with the state at ``t`` and returns the state at ``t + 1``.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import jax
import jax.numpy as jnp
import numpy as np

CONTROL_HZ = 27.0  # docs/model.md §1
# Modulatory input calibrated so that the free-running CPG (F = 0, bias 0.01) has a period of
# 27 / 1.4 = 19.29 controller steps, i.e. 1.4 Hz at 27 Hz (bisection on the numpy reference;
# tests/core/test_controller.py checks the frequency to 2 %).
MI = 0.34753
W_SELF = 1.4
W_CROSS_BASE = 0.18
CPG_BIAS = 0.01

# Post-processing (earlier lab code, docs/model.md §1), normalized command units in [-1, 1].
PSI_SMOOTHING = 0.1  # psi = 0.9 o1 + 0.1 psi_prev
TC_GAIN, TC_FREQ = 0.7, 1.5
CTR_GAIN, FTI_GAIN = 0.4, 0.2


class LearnerMode(enum.IntEnum):
    """How ``alpha`` is set. Host-side only: :func:`mode_params` turns it into traced numbers."""

    ADAPTIVE = 0  # alpha = Df + Ds (the study)
    FIXED = 1  # alpha = alpha_fixed
    SLOW_ONLY = 2  # alpha = Ds (Bf = 0)
    FAST_ONLY = 3  # alpha = Df (Bs = 0)
    NONE = 4  # alpha = 0


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """Traced controller parameters, shared by all legs of one trial (scalars, float32).

    The learner mode is encoded in the numbers (``learn``, ``b_*``, ``alpha_fixed``), so every
    mode runs through the same compiled program. The defaults are the model's (docs/model.md
    §1); a study's values are declared, with their allowed ranges, by its parameters
    (mjx_legs/study/spec.py), which check them on the host before any program is built.
    """

    a_slow: jax.Array | float = 0.992  # As, retention of the slow integrator
    a_fast: jax.Array | float = 0.57  # Af
    b_slow: jax.Array | float = 0.0004  # Bs, learning rate of the slow integrator
    b_fast: jax.Array | float = 0.005  # Bf
    gamma: jax.Array | float = 0.5  # forward-model smoothing
    learn: jax.Array | float = 1.0  # 1: alpha = Df + Ds; 0: alpha = alpha_fixed
    alpha_fixed: jax.Array | float = 0.0
    signed_error: jax.Array | float = 0.0  # 0: e = |F' - F| (study); 1: e = F - F' (earlier code)
    mi: jax.Array | float = MI
    lift_sign: jax.Array | float = 1.0


def default_params() -> ControllerParams:
    return ControllerParams()


def mode_params(
    mode: LearnerMode | str, alpha_fixed: float = 0.0, **rates: float
) -> ControllerParams:
    """Parameters for a learner mode; ``rates`` may override a_slow, a_fast, b_slow, b_fast."""
    mode = LearnerMode[mode.upper()] if isinstance(mode, str) else LearnerMode(mode)
    p = dataclasses.replace(ControllerParams(), **rates)
    if mode is LearnerMode.FIXED:
        return dataclasses.replace(p, learn=0.0, alpha_fixed=alpha_fixed)
    if mode is LearnerMode.NONE:
        return dataclasses.replace(p, learn=0.0, alpha_fixed=0.0)
    if mode is LearnerMode.SLOW_ONLY:
        return dataclasses.replace(p, b_fast=0.0)
    if mode is LearnerMode.FAST_ONLY:
        return dataclasses.replace(p, b_slow=0.0)
    return p


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LegState:
    """State of one leg's controller (float32).

    a: (2,) CPG pre-activations; o: (2,) CPG outputs tanh(a) in [-1, 1];
    psi: () smoothed o1; ctr_cmd: () last CTr command [normalized] (efference copy);
    f_pred: () forward-model prediction F' of the foot load [normalized];
    d_fast, d_slow: () the learner's two integrators (alpha = d_fast + d_slow when adaptive).
    """

    a: jax.Array
    o: jax.Array
    psi: jax.Array
    ctr_cmd: jax.Array
    f_pred: jax.Array
    d_fast: jax.Array
    d_slow: jax.Array


def init_leg_state() -> LegState:
    """The study's start: CPG at o = 0 (all legs identical, in phase), alpha = 0."""
    z = jnp.zeros((), jnp.float32)
    o = jnp.zeros(2, jnp.float32)
    psi, cmd = motor_commands(o, z)
    # The forward model starts expecting ground contact: the robot starts standing.
    return LegState(a=o, o=o, psi=psi, ctr_cmd=cmd[1], f_pred=z + 1.0, d_fast=z, d_slow=z)


# --- CPG ----------------------------------------------------------------------------------


def cpg_weights(mi: jax.Array | float) -> jax.Array:
    """(2, 2) recurrent weights: w11 = w22 = 1.4, w12 = 0.18 + MI, w21 = -(0.18 + MI)."""
    w = W_CROSS_BASE + mi
    return jnp.array([[W_SELF, w], [-w, W_SELF]])


def sensory_feedback(a: jax.Array, load: jax.Array) -> jax.Array:
    """(2,) S = (-F cos(a1), -F sin(a2)) for pre-activations ``a`` (2,) and foot load ``F`` ()."""
    return -load * jnp.stack([jnp.cos(a[0]), jnp.sin(a[1])])


def cpg_step(
    a: jax.Array, o: jax.Array, alpha: jax.Array, load: jax.Array, mi: jax.Array | float = MI
) -> tuple[jax.Array, jax.Array]:
    """One CPG tick: a(t+1) = W o(t) + bias + alpha(t) S(t); returns (a(t+1), o(t+1)), (2,) each."""
    a_next = cpg_weights(mi) @ o + CPG_BIAS + alpha * sensory_feedback(a, load)
    return a_next, jnp.tanh(a_next)


# --- Post-processing ----------------------------------------------------------------------


def motor_commands(
    o: jax.Array, psi_prev: jax.Array, lift_sign: jax.Array | float = 1.0
) -> tuple[jax.Array, jax.Array]:
    """CPG outputs ``o`` (2,) -> (psi (), commands (3,) = TC, CTr, FTi in [-1, 1]).

    TC follows the smoothed o1; CTr and FTi lift the leg only while o2 > 0 (swing).
    Positive TC moves the foot forward, positive CTr lifts it (see :mod:`mjx_legs.core.robots`).
    """
    psi = (1.0 - PSI_SMOOTHING) * o[0] + PSI_SMOOTHING * psi_prev
    tc = lift_sign * TC_GAIN * jnp.sin(TC_FREQ * psi)
    o2 = lift_sign * o[1]
    y = jnp.where(o2 > 0.0, jnp.sin(o2), -1.0)
    return psi, jnp.stack([tc, CTR_GAIN * y, FTI_GAIN * y])


def command_to_angle(cmd: jax.Array, ranges: jax.Array | np.ndarray) -> jax.Array:
    """Normalized commands (..., 3) -> joint targets [rad], linear onto ``ranges`` (3, 2)."""
    lo, hi = ranges[:, 0], ranges[:, 1]
    return lo + (jnp.clip(cmd, -1.0, 1.0) + 1.0) * 0.5 * (hi - lo)


# --- Forward model and error --------------------------------------------------------------


def expected_contact(ctr_cmd: jax.Array, ctr_prev: jax.Array) -> jax.Array:
    """G = 1 while the CTr command moves the leg down or holds it (stance), 0 while it lifts."""
    return jnp.where(ctr_cmd <= ctr_prev, 1.0, 0.0).astype(jnp.float32)


def forward_model_step(f_pred: jax.Array, g: jax.Array, gamma: jax.Array | float) -> jax.Array:
    """F'(t+1) = gamma G(t) + (1 - gamma) F'(t)."""
    return gamma * g + (1.0 - gamma) * f_pred


def prediction_error(
    f_pred: jax.Array, load: jax.Array, signed: jax.Array | float = 0.0
) -> jax.Array:
    """e(t) = |F'(t) - F(t)| (study), or F(t) - F'(t) when ``signed`` is 1 (earlier code)."""
    return jnp.where(signed > 0.5, load - f_pred, jnp.abs(f_pred - load))


# --- Dual-rate learner --------------------------------------------------------------------


def learner_step(
    d_fast: jax.Array, d_slow: jax.Array, e: jax.Array, p: ControllerParams
) -> tuple[jax.Array, jax.Array]:
    """D(t+1) = A D(t) + B e(t) for the fast and the slow integrator."""
    return p.a_fast * d_fast + p.b_fast * e, p.a_slow * d_slow + p.b_slow * e


def steady_state_alpha(mean_error: float, p: ControllerParams) -> float:
    """alpha* = mean(e) (Bs / (1 - As) + Bf / (1 - Af)), the learner's fixed point."""
    return mean_error * (p.b_slow / (1.0 - p.a_slow) + p.b_fast / (1.0 - p.a_fast))


def alpha_of(state: LegState, p: ControllerParams) -> jax.Array:
    """The feedback strength in effect for ``state``."""
    return jnp.where(p.learn > 0.5, state.d_fast + state.d_slow, p.alpha_fixed)


# --- One tick of one leg ------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LegSignals:
    """What one tick computed, for recording: alpha(t), e(t), G(t) (all ())."""

    alpha: jax.Array
    error: jax.Array
    expected: jax.Array


def leg_step(
    state: LegState, feedback: jax.Array, load: jax.Array, p: ControllerParams
) -> tuple[LegState, jax.Array, LegSignals]:
    """One controller tick of one leg.

    Args:
      state: the leg's state at t.
      feedback: () F(t) as the CPG receives it (S = -F (cos a1, sin a2)).
      load: () F(t) as the forward model's error receives it (e = |F' - F|).
      p: controller parameters.
    Returns:
      (state at t + 1, commands (3,) TC/CTr/FTi in [-1, 1] to apply until the next tick, signals).
    """
    alpha = alpha_of(state, p)
    e = prediction_error(state.f_pred, load, p.signed_error)
    a, o = cpg_step(state.a, state.o, alpha, feedback, p.mi)
    psi, cmd = motor_commands(o, state.psi, p.lift_sign)
    # G(t) is read off the efference copy of the command just issued: it predicts F(t + 1).
    g = expected_contact(cmd[1], state.ctr_cmd)
    f_pred = forward_model_step(state.f_pred, g, p.gamma)
    d_fast, d_slow = learner_step(state.d_fast, state.d_slow, e, p)
    new = LegState(a=a, o=o, psi=psi, ctr_cmd=cmd[1], f_pred=f_pred, d_fast=d_fast, d_slow=d_slow)
    return new, cmd, LegSignals(alpha=alpha, error=e, expected=g)


def free_running_period(mi: float = MI, steps: int = 4000) -> float:
    """Period [controller steps] of the CPG with no feedback, from the numpy reference."""
    w = W_CROSS_BASE + mi
    weights = np.array([[W_SELF, w], [-w, W_SELF]])
    o = np.zeros(2)
    phase = np.empty(steps)
    for t in range(steps):
        o = np.tanh(weights @ o + CPG_BIAS)
        phase[t] = math.atan2(o[1], o[0])
    phase = np.unwrap(phase)
    half = steps // 2
    return float(2 * np.pi * (steps - 1 - half) / abs(phase[-1] - phase[half]))
