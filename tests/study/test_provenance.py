"""mjx_legs.study.provenance: per-trial random keys and the run key that names a run's chunks."""

import dataclasses

import numpy as np

from mjx_legs.study import plan as pl
from mjx_legs.study import provenance
from tests.helpers import FakeDevice, small_study


def test_trial_keys_depend_on_seed_and_index_only():
    import jax

    a = jax.random.key_data(provenance.trial_keys(0, np.array([0, 1, 5])))
    b = jax.random.key_data(provenance.trial_keys(0, np.array([5])))
    np.testing.assert_array_equal(a[2], b[0])
    assert not np.array_equal(a[0], a[1])


def test_run_key_changes_with_whatever_changes_results():
    from mjx_legs.core import robots

    r, s = robots.load_robot(4), small_study()
    plan = pl.Plan(9, 2, 1, 2)
    key = provenance.run_key(s, r, plan, [FakeDevice()], "device")
    assert (
        provenance.run_key(s, r, plan, [FakeDevice()], "device", deterministic=False) == key
    )  # CPU
    assert key == provenance.run_key(s, r, plan, [FakeDevice()], "device")
    noisier = dataclasses.replace(
        s, groups=(dataclasses.replace(s.groups[0], noise_std=0.2),) + s.groups[1:]
    )
    other_robot = dataclasses.replace(s, robots=(4, 6))  # adding a robot keeps legs4's chunks
    assert provenance.run_key(other_robot, r, plan, [FakeDevice()], "device") == key
    changed = [
        provenance.run_key(noisier, r, plan, [FakeDevice()], "device"),
        provenance.run_key(s, r, pl.Plan(9, 2, 1, 4), [FakeDevice()], "device"),
        provenance.run_key(s, r, pl.Plan(9, 4, 1, 4), [FakeDevice()], "device"),
        provenance.run_key(s, r, plan, [FakeDevice()], "spmd"),
        provenance.run_key(s, robots.load_robot(6), plan, [FakeDevice()], "device"),
    ]
    assert key not in changed and len(set(changed)) == len(changed)


def test_the_segment_layout_is_in_the_run_key():
    from mjx_legs.core import robots

    s, plan = small_study(), pl.Plan(9, 2, 1, 2)
    one, two = robots.load_robot(8), robots.load_robot(8, "lab", 2)
    assert provenance.model_entries([s], two)["layouts"] == [["lab", 2]]
    keys = {provenance.run_key(s, r, plan, [FakeDevice()], "device") for r in (one, two)}
    assert len(keys) == 2
