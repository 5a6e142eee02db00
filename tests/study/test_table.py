"""mjx_legs.study.table: a Study expanded into its trial table (patterns, modes, models, random
draws per group, saved series) and the program's inputs derived from it."""

import dataclasses

import numpy as np
import pytest

from mjx_legs.core import bodies
from mjx_legs.study import schema, validation
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb
from tests.helpers import small_study


def test_explicit_patterns_cycle_and_name_legs():
    g = st.Group(amputation=("L1,R3", "L2"), trials=5, amputation_time=1.0)
    s = st.Study(name="e", robots=(6,), seconds=2.0, groups=(g,))
    t = tb.expand(s, 6)
    assert list(t.pattern) == ["L1,R3", "L2", "L1,R3", "L2", "L1,R3"]
    assert t.disabled[0].tolist() == [True, False, False, False, False, True]
    assert list(t.n_amputated) == [2, 1, 2, 1, 2]
    g = st.Group(amputation="L1,R3;L2", amputation_time=1.0)  # string form, one per pattern
    assert len(tb.expand(dataclasses.replace(s, groups=(g,)), 6)) == 2


def test_all_patterns_default_one_trial_each():
    g = st.Group(amputation="all", max_amputated=2, amputation_time=1.0)
    s = st.Study(name="a", robots=(4, 6), seconds=2.0, groups=(g,))
    assert len(tb.expand(s, 4)) == 10 and len(tb.expand(s, 6)) == 21
    assert len(set(tb.expand(s, 6).pattern)) == 21


def test_expand_columns_modes_and_randomization():
    s = small_study()
    t = tb.expand(s, 4)
    assert len(t) == 9 and list(t.trial) == list(range(9))
    assert list(t.group) == ["intact"] * 3 + ["amp"] * 4 + ["fixed"] * 2
    # no amputation = no disabled leg; the group's amputation settings are kept as they are
    assert not t.disabled[:3].any() and list(t.pattern[:3]) == [""] * 3
    assert list(t.n_amputated[:3]) == [0] * 3 and np.all(t.n_amputated[3:] >= 1)
    assert np.all(t.amputation_time[:3] == st.DEFAULT_AMPUTATION_TIME)
    assert np.all(t.amputation_time[3:] == 1.0)
    assert list(t.amputation_mode) == ["lift"] * 7 + ["fix"] * 2
    assert np.all((t.n_amputated[3:7] >= 1) & (t.n_amputated[3:7] <= 2))
    assert list(t.pattern[7:]) == ["L1,R2"] * 2
    assert np.all(t.learn[7:] == 0) and np.all(t.alpha_fixed[7:] == np.float32(0.05))
    assert np.all((t.friction >= 0.9) & (t.friction <= 1.1)) and len(set(t.friction)) == 9
    assert np.all(t.joint_jitter == np.float32(st.DEFAULT_JOINT_JITTER))
    p = t.params(np.array([0, 8]))
    assert p.disabled.shape == (2, 4) and p.controller.learn.tolist() == [1.0, 0.0]
    assert p.amputation_mode.tolist() == [0.0, 1.0]
    # "no amputation" is no disabled leg; the trial keeps its group's amputation time (the
    # window of its alpha_cut) and mode 0
    assert p.amputation_time.tolist() == [st.DEFAULT_AMPUTATION_TIME, 1.0]
    assert not p.disabled[0].any()
    fix_intact = dataclasses.replace(s.groups[0], amputation_mode="fix", amputation_time=0.5)
    q = tb.expand(dataclasses.replace(s, groups=(fix_intact,)), 4).params()
    assert np.all(q.amputation_time == 0.5) and np.all(q.amputation_mode == 0)


@pytest.mark.parametrize(
    "mode, changed",
    [
        ("slow_only", {"b_fast": 0.0}),
        ("fast_only", {"b_slow": 0.0}),
        ("none", {"learn": 0.0, "alpha_fixed": 0.0}),
    ],
)
def test_modes_map_to_controller_numbers(mode, changed):
    s = st.Study(name="m", robots=(4,), groups=(st.Group(mode=mode, trials=1),))
    t = tb.expand(s, 4)
    for k, v in changed.items():
        assert getattr(t, k)[0] == v, k


def test_group_draws_do_not_depend_on_other_groups():
    s = small_study()
    bigger = dataclasses.replace(
        s, groups=(dataclasses.replace(s.groups[0], trials=30),) + s.groups[1:]
    )
    a, b = tb.expand(s, 4), tb.expand(bigger, 4)
    np.testing.assert_array_equal(a.pattern[a.group == "amp"], b.pattern[b.group == "amp"])
    np.testing.assert_array_equal(a.friction[a.group == "amp"], b.friction[b.group == "amp"])
    other_seed = tb.expand(dataclasses.replace(s, seed=1), 4)
    assert not np.array_equal(a.friction, other_seed.friction)


def test_series_trials_first_n_per_group():
    s = small_study(save_series=2)
    t = tb.expand(s, 4)
    assert tb.series_trials(s, t).tolist() == [0, 1, 3, 4, 7, 8]
    assert tb.series_trials(dataclasses.replace(s, save_series=0), t).tolist() == []
    assert len(tb.series_trials(dataclasses.replace(s, save_series=-1), t)) == 9


def test_model_names_expand_to_body_and_sensing():
    """Each group's model names a body variant and a sensing map; one table holds several."""
    s = st.Study(
        name="m",
        robots=(4,),
        groups=(
            st.Group(name="a", trials=2),
            st.Group(name="b", trials=1, model="as_written"),
            st.Group(name="c", trials=1, model="as_written+sensing"),
        ),
    )
    t = tb.expand(validation.validate(s), 4)
    assert list(t.body) == [bodies.DEFAULT_BODY] * 2 + ["as_written"] * 2
    assert list(t.sensing) == ["lab", "lab", "as_written", "lab"]
    assert t.bodies == (bodies.DEFAULT_BODY, "as_written")
    p = t.params(np.array([1, 3]))
    np.testing.assert_array_equal(p.body, [0.0, 1.0])
    np.testing.assert_array_equal(p.sensing.per_weight, [0.0, 0.0])  # both rows: lab sensing
    np.testing.assert_array_equal(t.params().sensing.per_weight, [0, 0, 1, 0])
    with pytest.raises(schema.StudyError, match="group\\[0\\].model = 'lab-wheels'"):
        validation.validate(
            dataclasses.replace(s, groups=(st.Group(name="x", trials=1, model="lab-wheels"),))
        )


def test_a_models_layout_is_a_column_and_a_variant():
    """lab_pairs2 and lab_pairs1 on 8 and 20 legs: the rows carry their layout on that robot,
    the variants (body, layout) index the RobotSet; the C engine runs them in one study."""
    s = st.Study(
        name="m",
        robots=(8, 20),
        engine="c",
        groups=(
            st.Group(name="a", trials=1, model="lab_pairs2"),
            st.Group(name="b", trials=1, model="lab_pairs1"),
            st.Group(name="c", trials=1),
        ),
    )
    t8, t20 = (tb.expand(validation.validate(s), n) for n in (8, 20))
    assert t8.pairs_per_segment.tolist() == [2, 1, 1] and t20.pairs_per_segment.tolist() == [
        2,
        1,
        2,
    ]
    assert t8.variants == t20.variants == (("lab", 2), ("lab", 1))
    np.testing.assert_array_equal(t8.params().body, [0, 1, 1])
    np.testing.assert_array_equal(t20.params().body, [0, 1, 0])
    # One MJX program holds one layout: refused before anything compiles, naming both models.
    with pytest.raises(
        schema.StudyError, match=r"group\[1\].model = 'lab_pairs1'.*'lab_pairs2' on 8"
    ):
        validation.validate(dataclasses.replace(s, engine="mjx"))
    # ... unless the layouts agree on every robot of the study (lab is 4 x 1 on 8 legs).
    same = dataclasses.replace(s, engine="mjx", robots=(8,), groups=s.groups[1:])
    assert tb.expand(validation.validate(same), 8).variants == (("lab", 1),)
    with pytest.raises(schema.StudyError, match="'lab_pairs2' on 6 legs.*3 leg pairs"):
        validation.validate(dataclasses.replace(s, robots=(6,)))
