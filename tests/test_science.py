"""The default model's science on the 4-legged robot, CPU-sized, against the as-written model.

What the default gives (REPORT.md, fidelity ablation): its load signal, negative with the foot in
the air, splits left from right. The contralateral legs of a pair end far from in phase and a
locked pattern forms within seconds, where the as-written model keeps left and right nearly in
phase and locks much later. (The trot itself is rare at the default on 4 legs; it is not
asserted.) Both models run as body variants of one batch on MuJoCo's C engine: the science
needs no MJX program (MJX's own agreement with the C engine is tested in tests/core).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_legs.core import engines, models, robots
from mjx_legs.core import loop as lp

N_LEGS, TRIALS, SECONDS = 4, 4, 30.0
# Mean |phase difference| [deg] of L_j and R_j over the last 3 s of 30 s: at or above SPLIT_DEG
# the two sides have left the in-phase start. These 4 trials per model on the C engine: default
# 146-179, as_written 5-29 (on MJX, 8 trials: 88-126 and 3-38). After only 15 s the default's
# split is not complete yet (31-76 in 4 trials, MJX).
SPLIT_DEG = 45.0
MODELS = (models.DEFAULT_MODEL, "as_written")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs():
    """Metrics of TRIALS intact trials per model (keys 0..TRIALS-1) on the C engine, as numpy."""
    parsed = [models.resolve(m) for m in MODELS]
    bodies = tuple(m.body for m in parsed)
    rs = robots.load_set(N_LEGS, bodies)
    settings = lp.Settings(seconds=SECONDS)

    params = [
        lp.default_params(
            rs, body=float(i), sensing=models.sensing_params(m.sensing), joint_jitter=0.02
        )
        for i, m in enumerate(parsed)
        for _ in range(TRIALS)
    ]
    keys = jnp.concatenate([jax.random.split(jax.random.key(0), TRIALS)] * len(MODELS))
    batch = jax.tree.map(lambda *x: np.stack(x), *params)
    rec = engines.get("c").run_trials(rs, settings, batch, keys)
    m = engines.record_metrics(settings)(rec, batch.disabled, batch.amputation_time)
    m = {k: np.asarray(v) for k, v in m.items()}
    return {model: {k: v[i * TRIALS : (i + 1) * TRIALS] for k, v in m.items()}
            for i, model in enumerate(MODELS)}  # fmt: skip


def contralateral_deg(m) -> np.ndarray:
    """(trials,) mean |phase difference| [deg] between L_j and R_j over the end window."""
    k = N_LEGS // 2
    rel = m["rel_phase_end"][:, np.arange(k), np.arange(k) + k]
    return np.degrees(np.abs(rel)).mean(axis=1)


def test_default_splits_left_from_right(runs):
    default, written = (
        contralateral_deg(runs[models.DEFAULT_MODEL]),
        contralateral_deg(runs["as_written"]),
    )
    assert np.mean(default >= SPLIT_DEG) >= 0.75, default
    assert np.mean(written >= SPLIT_DEG) <= 0.25, written


def test_default_locks_a_pattern_within_seconds(runs):
    t = runs[models.DEFAULT_MODEL]["gait_time"]
    assert np.isfinite(t).all(), t
    assert np.median(t) < np.median(runs["as_written"]["gait_time"]), (
        t,
        runs["as_written"]["gait_time"],
    )
    assert (
        not runs[models.DEFAULT_MODEL]["fell"].any()
        and not runs[models.DEFAULT_MODEL]["diverged"].any()
    )
