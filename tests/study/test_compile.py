"""mjx_legs.study.compile: the study program, its record size, isolation of trials in a tile,
and (host side) the random keys the program derives from the trial table. (The XLA CPU
batch-size property the engine's fixed tile guards against is measured, not tested: BENCHMARKS.md,
"Bit identity of the engine".)"""

import dataclasses

import jax
import numpy as np
import pytest

from mjx_legs.core import robots
from mjx_legs.study import compile as cp
from mjx_legs.study import plan as pl
from mjx_legs.study import provenance
from mjx_legs.study import table as tb
from tests.helpers import small_study
from tests.programs import ENGINE_STUDY as STUDY
from tests.programs import ENGINE_TILE as TILE
from tests.programs import ENGINE_TRIALS as N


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
