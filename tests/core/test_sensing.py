"""Foot-load sensing (mjx_legs.core.sensing) against plain numpy references of both maps."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_legs.core import sensing as sn

RNG = np.random.default_rng(0)


def lab_filter_reference(readings):
    """The lab's localLegController, literally: sFeedFilter keeps the last 5 values of
    4 (1.5 x - 0.5) (zeros at the start) and returns their mean; the CPG gets
    (filtered + 1) / 2, the learner the filtered value clipped to [0, 1]."""
    lowpass = [0.0] * 5
    feedback, load = [], []
    for x in readings:
        lowpass[0] = 4 * (1.5 * x - 0.5)
        lowpass = lowpass[1:] + lowpass[:1]  # std::rotate(begin, begin + 1, end)
        filtered = sum(lowpass) / 5
        feedback.append((filtered + 1) / 2)
        load.append(min(max(filtered, 0.0), 1.0))
    return np.array(feedback), np.array(load)


def run_sense(readings, p):
    def step(buf, x):
        buf, fb, ld = sn.sense(buf, x, p)
        return buf, (fb, ld)

    _, (fb, ld) = jax.lax.scan(step, sn.init_buffer(), jnp.asarray(readings, jnp.float32))
    return np.asarray(fb), np.asarray(ld)


def test_lab_map_matches_the_lab_code():
    readings = np.concatenate([np.zeros(10), RNG.uniform(0, 2.5, 60), np.zeros(10)])
    fb, ld = run_sense(readings, sn.LAB)
    ref_fb, ref_ld = lab_filter_reference(readings)
    np.testing.assert_allclose(fb, ref_fb, rtol=1e-5, atol=1e-5, err_msg="CPG feedback")
    np.testing.assert_allclose(ld, ref_ld, rtol=1e-5, atol=1e-5, err_msg="error load")


def test_lab_feedback_is_negative_in_the_air_and_unclipped_under_load():
    # In the air (x = 0) the CPG's feedback settles at -0.5: an unloaded foot still drives it.
    fb, ld = run_sense(np.zeros(20), sn.LAB)
    assert fb[-1] == pytest.approx(-0.5) and ld[-1] == 0.0
    # Under a load of 3 lab units (180 N): 3 x - 0.5 = 8.5, not clipped; the error's load is 1.
    fb, ld = run_sense(np.full(20, 3.0), sn.LAB)
    assert fb[-1] == pytest.approx(8.5, rel=1e-5) and ld[-1] == 1.0


def test_lab_reading_is_force_over_the_lab_depth_unit():
    """Depth x 50 / 1.5 on a 2000 N/m contact is force / 60 N; no weight normalization."""
    assert sn.LAB_CONTACT_UNIT == pytest.approx(60.0)
    x = sn.reading(jnp.float32(90.0), jnp.float32(25.0), sn.LAB)
    assert float(x) == pytest.approx(1.5)


def test_as_written_map_is_the_clipped_normalized_load():
    """F = clip(force / weight per leg, 0, 1) + noise, the same F for CPG and error."""
    weight = 24.5
    force = RNG.uniform(0, 60, 50)
    noise = RNG.normal(0, 0.1, 50)
    x = np.asarray(jax.vmap(sn.reading, in_axes=(0, None, None))(
        jnp.asarray(force, jnp.float32), jnp.float32(weight), sn.AS_WRITTEN
    )) + noise  # fmt: skip
    ref = np.clip(force / weight, 0, 1) + noise
    np.testing.assert_allclose(x, ref, rtol=1e-5, atol=1e-6)
    fb, ld = run_sense(x, sn.AS_WRITTEN)
    np.testing.assert_allclose(fb, x, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ld, x, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("window", [1, 2, 5, sn.MAX_WINDOW])
def test_moving_mean_window(window):
    p = dataclasses.replace(sn.AS_WRITTEN, window=float(window))
    x = RNG.uniform(0, 1, 30)
    fb, _ = run_sense(x, p)
    padded = np.concatenate([np.zeros(window - 1), x])
    ref = np.convolve(padded, np.ones(window) / window, mode="valid")
    np.testing.assert_allclose(fb, ref, rtol=1e-5, atol=1e-6)


def test_sensing_params_are_traced():
    """Both maps run through one compiled function: the map is data, not a Python branch."""
    traces = []

    @jax.jit
    def f(p, x):
        traces.append(1)
        return sn.sense(sn.init_buffer(), x, p)

    for p in (sn.LAB, sn.AS_WRITTEN):
        f(jax.tree.map(jnp.float32, p), jnp.float32(0.5))
    assert len(traces) == 1


@pytest.mark.parametrize(
    "field, value, match",
    [("window", 0.0, "window"), ("window", 2.5, "window"), ("window", 9.0, "window"),
     ("load_unit", -1.0, "load_unit"), ("sensor_max", 0.0, "sensor_max")],
)  # fmt: skip
def test_bad_sensing_values_are_refused(field, value, match):
    with pytest.raises(ValueError, match=match):
        sn.validate(dataclasses.replace(sn.LAB, **{field: value}))
    assert sn.validate(sn.LAB) is sn.LAB and math.isinf(sn.LAB.sensor_max)
