"""mjx_legs.study.plan: tiles, chunks and calls of the engine, computed on the host."""

import numpy as np
import pytest

from mjx_legs.core import loop as lp
from mjx_legs.study import plan as pl
from tests.helpers import FakeDevice


def test_plan_tiles_are_aligned_to_global_trial_indices():
    plan = pl.Plan(n_trials=11, tile=2, n_devices=2, chunk_size=6)
    assert plan.n_chunks == 2 and plan.chunk(1).tolist() == [6, 7, 8, 9, 10]
    calls = plan.calls(plan.chunk(1))
    assert [[t.tolist() for t, _ in call] for call in calls] == [[[6, 7], [8, 9]], [[10, 10]]]
    assert calls[1][0][1].tolist() == [True, False]  # the padding is marked
    covered = np.concatenate([plan.chunk(c) for c in range(plan.n_chunks)])
    assert covered.tolist() == list(range(11))
    with pytest.raises(ValueError, match="multiple of tile"):
        pl.Plan(n_trials=11, tile=2, n_devices=1, chunk_size=3)


def test_make_plan_rounds_chunks_to_whole_tiles():
    from mjx_legs.core import robots

    r, s = robots.load_robot(4), lp.Settings(seconds=1.0)
    assert pl.make_plan(r, s, 9, [FakeDevice()], chunk_size=3, tile=2).chunk_size == 4
    assert pl.make_plan(r, s, 9, [FakeDevice()] * 3, tile=2).chunk_size == 6  # one call
    assert pl.make_plan(r, s, 9, [FakeDevice()], tile=4).tile == 4


def test_tile_choice_is_a_power_of_two_within_bounds():
    from mjx_legs.core import robots

    r, s = robots.load_robot(4), lp.Settings(seconds=30.0)
    assert pl.choose_tile(r, s, 1000, FakeDevice()) == pl.MAX_TILE["cpu"]
    assert pl.choose_tile(r, s, 5, FakeDevice()) == 8  # next power of two of a small study
    assert pl.choose_tile(r, s, 1, FakeDevice()) == pl.MIN_TILE
    per = pl.bytes_per_trial(r, s)
    assert pl.choose_tile(r, s, 1000, FakeDevice(), memory_budget=5 * per) == 4
    assert pl.choose_tile(r, s, 1000, FakeDevice(), memory_budget=1) == pl.MIN_TILE
