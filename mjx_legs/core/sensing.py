"""Foot-load sensing for ONE leg: from the foot's contact force to the two signals F.

The controller receives the foot load twice (docs/model.md, "Sensing"):

- ``feedback``, the signal the CPG is nudged by (S = -F (cos a1, sin a2)). The study calls it
  "the negative continuous load sensing feedback": it is negative with the foot in the air and
  grows with the load, unclipped.
- ``load``, the signal the forward model's error compares with its prediction,
  e = |F' - F|: the load normalized to [0, 1].

Both come from one noisy reading per controller tick, run through one moving mean:

    x        = force / unit                               # the sensor reading
    x_noisy  = clip(x, 0, sensor_max) + N(0, noise_std^2)  # noise on every reading (the study)
    s        = in_gain * x_noisy + in_offset
    filtered = mean of the last ``window`` values of s
    feedback = cpg_gain * filtered + cpg_offset
    load     = clip(filtered, 0, 1) if err_clip else filtered

``unit`` is the robot's weight per leg times ``load_unit`` when ``per_weight`` is 1, else
``load_unit`` newtons. All parameters are traced numbers (:class:`SensingParams`), so every
sensing variant runs in one compiled program; LAB and AS_WRITTEN are the two of the project
(named in :mod:`mjx_legs.core.models`).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

# The moving mean's buffer length: the largest ``window`` allowed (the lab's code uses 5).
MAX_WINDOW = 8


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SensingParams:
    """Traced sensing parameters of one trial (scalars, float32); see the module docstring.

    per_weight: 1: the unit is weight per leg x load_unit; 0: load_unit newtons.
    load_unit: see per_weight.
    sensor_max: the reading is clipped to [0, sensor_max] before the noise (inf: no clip).
    in_gain, in_offset: affine map applied to each noisy reading before the moving mean.
    window: readings in the moving mean, 1..MAX_WINDOW (a whole number).
    cpg_gain, cpg_offset: affine map from the filtered signal to the CPG's feedback.
    err_clip: 1: the error's load is the filtered signal clipped to [0, 1]; 0: unclipped.
    """

    per_weight: jax.Array | float = 0.0
    load_unit: jax.Array | float = 60.0
    sensor_max: jax.Array | float = math.inf
    in_gain: jax.Array | float = 6.0
    in_offset: jax.Array | float = -2.0
    window: jax.Array | float = 5.0
    cpg_gain: jax.Array | float = 0.5
    cpg_offset: jax.Array | float = 0.5
    err_clip: jax.Array | float = 1.0


# The lab's localLegController (gorobots_edu, controllers/millipede): the sensor reads
# penetration depth x 50 / 1.5 on 2000 N/m soft contacts, i.e. force / 60 N; the CPG gets
# (filtered + 1) / 2 with filtered = mean5(4 (1.5 x - 0.5)) (about 3 x - 0.5: -0.5 in the air);
# the learner gets the filtered signal clipped to [0, 1].
LAB_CONTACT_UNIT = 2000.0 * 1.5 / 50  # [N] force that reads 1 on the lab's depth sensor
LAB = SensingParams(load_unit=LAB_CONTACT_UNIT)
# As first written here: F = clip(force / weight per leg, 0, 1) + noise, the same F for both.
AS_WRITTEN = SensingParams(
    per_weight=1.0,
    load_unit=1.0,
    sensor_max=1.0,
    in_gain=1.0,
    in_offset=0.0,
    window=1.0,
    cpg_gain=1.0,
    cpg_offset=0.0,
    err_clip=0.0,
)


def validate(p: SensingParams, where: str = "sensing") -> SensingParams:
    """Check host-side values; raises ``ValueError`` naming the field, the value and the range."""
    w = float(p.window)
    if not (w == int(w) and 1 <= w <= MAX_WINDOW):
        raise ValueError(f"{where}.window must be a whole number in 1..{MAX_WINDOW}, got {w}")
    if not float(p.load_unit) > 0:
        raise ValueError(f"{where}.load_unit must be > 0, got {float(p.load_unit)}")
    if not float(p.sensor_max) > 0:
        raise ValueError(f"{where}.sensor_max must be > 0 (inf: no clip), got {p.sensor_max}")
    return p


def init_buffer() -> jax.Array:
    """(MAX_WINDOW,) the moving mean's buffer at the start: zeros (as in the lab's filter)."""
    return jnp.zeros(MAX_WINDOW, jnp.float32)


def reading(force: jax.Array, weight: jax.Array, p: SensingParams) -> jax.Array:
    """() the noise-free sensor reading of a foot ``force`` [N]; weight [N] per leg."""
    unit = jnp.where(p.per_weight > 0.5, weight * p.load_unit, p.load_unit)
    return jnp.clip(force / unit, 0.0, p.sensor_max)


def sense(buffer: jax.Array, x: jax.Array, p: SensingParams):
    """Push one reading ``x`` () into ``buffer`` (MAX_WINDOW,), newest first.

    Returns (buffer, feedback (), load ()): the CPG's and the error's F (module docstring).
    """
    buffer = jnp.roll(buffer, 1).at[0].set(p.in_gain * x + p.in_offset)
    used = jnp.arange(MAX_WINDOW) < p.window
    filtered = jnp.sum(jnp.where(used, buffer, 0.0)) / p.window
    feedback = p.cpg_gain * filtered + p.cpg_offset
    load = jnp.where(p.err_clip > 0.5, jnp.clip(filtered, 0.0, 1.0), filtered)
    return buffer, feedback, load
