"""Synthetic CPG signals with known phases, shared by tests/core/test_metrics.py and
tests/core/test_gaits.py: legs locked at fixed offsets at the study's 1.4 Hz, their CPG outputs,
and the offsets of the gait templates (docs/model.md §6)."""

import jax
import jax.numpy as jnp
import numpy as np

DT = 1.0 / 27.0  # docs/model.md §1 controller / record rate
OMEGA = 2 * np.pi * 1.4  # docs/model.md §1 walking frequency [rad/s]
PI = np.pi


def times(duration: float) -> np.ndarray:
    return (np.arange(round(duration / DT)) * DT).astype(np.float32)


def outputs(theta, amp=1.0) -> jax.Array:
    """CPG outputs (T, L, 2) whose advancing phase is theta (T, L): the lab's clockwise rotation
    o = amp (cos(-theta), sin(-theta)). Pure JAX (usable under jit)."""
    theta = jnp.asarray(theta, jnp.float32)
    amp = jnp.broadcast_to(jnp.asarray(amp, jnp.float32), theta.shape)
    return amp[..., None] * jnp.stack([jnp.cos(-theta), jnp.sin(-theta)], -1)


def locked(t: np.ndarray, offsets) -> np.ndarray:
    """Advancing phases (T, L) of legs at 1.4 Hz with fixed offsets [rad]."""
    return OMEGA * t[:, None] + np.asarray(offsets, np.float64)[None]


def wave_offsets(n_legs: int, lag: float, contra: float) -> np.ndarray:
    """theta_behind - theta_front = lag on each side, right side offset by contra."""
    seg = np.arange(n_legs // 2)
    return np.concatenate([seg * lag, seg * lag + contra])


TROT = [0, PI, PI, 0]  # [L1, L2, R1, R2]
G3 = 2 * PI / 3
BIPOD_ABC = [0, G3, 2 * G3, 2 * G3, G3, 0]  # A={L1,R3}, B={L2,R2}, C={R1,L3}
BIPOD_ACB = [0, 2 * G3, G3, G3, 2 * G3, 0]
TRIPOD = [0, PI, 0, PI, 0, PI]
