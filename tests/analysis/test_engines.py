"""mjx_legs.analysis.engines: the side-by-side of two engines' results of the same trials."""

import numpy as np
import pytest

from mjx_legs.analysis import engines as en
from mjx_legs.core.gaits import GAIT_CLASSES
from tests.helpers import fake_dataset, intact_study


def results(n=40, legs=4, speed=0.3, seed=0):
    """An intact results file of n trials: half trotting and formed at 5-6 s, half neither."""
    rng = np.random.default_rng(seed)
    half = np.arange(n) % 2 == 1
    return fake_dataset(
        intact_study(trials=n),
        legs,
        walk_speed_end=speed + 0.01 * rng.standard_normal(n),
        gait_class_end=np.where(half, GAIT_CLASSES.index("trot"), 0),
        gait_time=np.where(half, 5.0 + rng.random(n), np.inf),
        duty_end=0.7 + 0.01 * rng.standard_normal((n, legs)),
        alpha_end=0.03 + 0.001 * rng.standard_normal((n, legs)),
    )


def test_one_engine_against_itself_agrees_everywhere():
    a = results()
    rows = en.compare(a, a)
    assert {r["quantity"] for r in rows} >= {"walking forward", "gait trot", "walking speed",
                                             "duty factor", "alpha"}  # fmt: skip
    assert not any(r["differs"] for r in rows)
    speed = next(r for r in rows if r["quantity"] == "walking speed")
    assert speed["mjx"] == speed["c"] and speed["difference"][0] == 0.0
    trot = next(r for r in rows if r["quantity"] == "gait trot")
    assert trot["mjx"][0] == 0.5
    assert "| 4 | walking speed [m/s] |" in en.format_table(rows)


def test_a_real_difference_is_flagged():
    rows = {r["quantity"]: r for r in en.compare(results(speed=0.30), results(speed=0.33))}
    assert rows["walking speed"]["differs"]
    assert rows["walking speed"]["difference"][2] < 0  # mjx - c < 0 with confidence
    assert not rows["gait trot"]["differs"]


def test_other_trials_are_refused():
    a = results()
    b = a.assign_coords(friction=("trial", a.friction.values[::-1]))
    with pytest.raises(en.TrialsDiffer, match="'friction' differs"):
        en.compare(a, b)
    with pytest.raises(en.TrialsDiffer, match="40 trials against 20"):
        en.compare(a, results(n=20))
