"""mjx_legs.study.compile, host side: the program's inputs from the trial table give the same
random keys as provenance.trial_keys (no rollout is compiled)."""

import dataclasses

import numpy as np
import pytest

from mjx_legs.study import compile as cp
from mjx_legs.study import provenance
from mjx_legs.study import table as tb
from tests.helpers import small_study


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
