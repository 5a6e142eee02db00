"""mjx_legs.study.compile: the study program, its record size, isolation of trials in a tile,
the XLA CPU batch-size property the engine's fixed tile guards against, and (host side) the
random keys the program derives from the trial table."""

import dataclasses

import jax
import numpy as np
import pytest

from mjx_legs.core import robots
from mjx_legs.study import compile as cp
from mjx_legs.study import plan as pl
from mjx_legs.study import provenance, store
from mjx_legs.study import table as tb
from tests.helpers import small_study
from tests.programs import ENGINE_STUDY as STUDY
from tests.programs import ENGINE_TILE as TILE
from tests.programs import ENGINE_TRIALS as N
from tests.programs import assert_same_results
from tests.programs import run_engine as run


def test_poisoned_trials_are_flagged_and_never_touch_their_neighbours():
    table = tb.expand(STUDY, 4)
    # the engine's own robot for this table (a RobotSet of its bodies): the session's program
    robot, settings = robots.load_set(4, table.bodies), STUDY.settings()
    friction, noise = table.friction.copy(), table.noise_std.copy()
    friction[1], noise[2] = np.nan, np.nan  # trial 1 shares a tile with 0, trial 2 with 3
    bad = table.replace(friction=friction, noise_std=noise)
    devices = jax.local_devices()[:1]
    exe = cp.compile_program(robot, settings, table, TILE, devices, "device")
    plan = pl.Plan(N, TILE, 1, N)
    index = np.arange(4)
    clean = cp.run_trials(exe, table, index, plan, devices, series=index)
    poisoned = cp.run_trials(exe, bad, index, plan, devices, series=index)
    assert poisoned["m.diverged"].tolist() == [False, True, True, False]
    assert not clean["m.diverged"].any()
    assert np.isnan(poisoned["s.pos"][1]).any() and np.isnan(poisoned["s.o"][2]).any()
    for name, value in clean.items():  # metrics and time series
        for row in (0, 3):
            assert value[row].tobytes() == poisoned[name][row].tobytes(), f"{name}[{row}]"


def test_record_size_formula_matches_the_record():
    table = tb.expand(STUDY, 4)
    # the engine's own robot for this table (a RobotSet of its bodies): the session's program
    robot, settings = robots.load_set(4, table.bodies), STUDY.settings()
    shapes = jax.eval_shape(
        cp.program(robot, settings),
        *cp._args(table, np.arange(1)),
    )
    record = shapes[1]
    size = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(record))
    assert size == pl.record_bytes(4, settings)


@pytest.mark.slow
def test_xla_cpu_batch_sizes_2_3_5_give_identical_bits(engine_reference, tmp_path):
    """Documents an XLA CPU property the engine does NOT rely on (it fixes the tile instead).

    Measured here (jax 0.11.2, 2-core CPU): batches 2..7 gave per-trial bits identical to each
    other; batches 1, 8, 9 and 10 each gave different ones (last-bit, ~1e-7 differences). If
    this test fails after an upgrade, only the tile-independence of results changed.
    """
    for tile in (3, 5):
        ds = store.load(run(tmp_path / str(tile), tile=tile))
        assert ds.attrs["tile"] == tile
        assert_same_results(ds, engine_reference)


# --- Host side: the program's keys, nothing compiled -------------------------------------


@pytest.mark.parametrize("seed", [0, 7, 2**31 + 5, 2**32 - 1])
def test_trial_keys_are_the_programs_keys(seed):
    """trial_keys (walk, video, tests, benchmarks) gives exactly the keys the study program
    derives inside jit from the table's uint32 seed and trial columns (compile._args)."""
    import jax

    s = dataclasses.replace(small_study(), seed=seed)
    t = tb.expand(s, 4)
    _, seeds, index = cp._args(t, np.arange(len(t)))
    inside = jax.jit(jax.vmap(provenance.trial_key))(seeds, index)
    outside = provenance.trial_keys(seed, t.trial)
    np.testing.assert_array_equal(jax.random.key_data(outside), jax.random.key_data(inside))
    with pytest.raises(ValueError, match="seed"):
        provenance.trial_keys(-1, [0])
