"""Study specification, validation, amputation patterns, expansion, presets, store, summary.

Nothing here compiles a rollout: every test runs in milliseconds (validation tests prove it by
making any compile raise).
"""

import argparse
import dataclasses
import math
import pathlib

import numpy as np
import pytest
import xarray as xr

from mjx_legs import cli
from mjx_legs.analysis import summary
from mjx_legs.core import bodies
from mjx_legs.core import rollout as ro
from mjx_legs.study import compile as cp
from mjx_legs.study import options, patterns, presets, provenance, store
from mjx_legs.study import plan as pl
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb

SWEEPS = pathlib.Path(__file__).resolve().parent.parent / "sweeps"

GOOD = """
name = "t"
robots = [4]
seconds = 2.0

[[group]]
name = "intact"
trials = 3

[[group]]
name = "amp"
trials = 2
amputation = "random"
amputation_time = 1.0
"""


def small_study(**overrides) -> st.Study:
    groups = (
        st.Group(name="intact", trials=3),
        st.Group(name="amp", trials=4, amputation="random", amputation_time=1.0),
        st.Group(
            name="fixed",
            mode="fixed",
            alpha_fixed=0.05,
            trials=2,
            amputation=("L1,R2",),
            amputation_time=1.0,
            amputation_mode="fix",
        ),
    )
    return st.Study(name="small", robots=(4,), seconds=2.0, groups=groups, **overrides)


@pytest.fixture
def no_compile(monkeypatch):
    """Any attempt to build or compile a rollout fails the test."""

    def boom(*a, **k):
        raise AssertionError("compiled before validating")

    monkeypatch.setattr(ro, "make_rollout", boom)
    monkeypatch.setattr(cp, "program", boom)
    monkeypatch.setattr(cp, "compile_program", boom)


# --- Files ------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", sorted(SWEEPS.glob("*.toml")), ids=lambda p: p.name)
def test_example_study_files_are_valid(path):
    study = st.load(path)
    assert study.groups and study.robots


def test_round_trip_through_dict_and_json():
    s = small_study()
    assert st.from_dict(st.to_dict(s)) == s
    assert st.loads(st.to_json(s), fmt="json") == s
    t = st.loads(GOOD)
    assert [g.name for g in t.groups] == ["intact", "amp"]
    assert t.settings() == ro.Settings(seconds=2.0)


def test_per_robot_alpha_table_and_for_robot():
    s = st.loads(
        GOOD.replace(
            'name = "intact"\n', 'name = "f"\nmode = "fixed"\nalpha_fixed = { "4" = 0.07 }\n'
        )
    )
    assert s.groups[0].alpha_fixed == {4: 0.07}
    assert s.for_robot(4).groups[0].alpha_fixed == 0.07
    assert tb.expand(s, 4).alpha_fixed[0] == np.float32(0.07)


# --- Validation: every error names the field and value, before anything compiles ---------------

BAD = [
    # (description, change to GOOD's top-level or group[1] keys, words the message must hold)
    ("unknown robot (odd)", {"robots": [5]}, ["robots", "5", "even"]),
    ("unknown robot (< 4)", {"robots": [2]}, ["robots", "2", ">= 4"]),
    ("robot not a number", {"robots": ["six"]}, ["robots", "six"]),
    ("leg out of range", {"g.amputation": ["L4"]}, ["amputation", "L4", "L1..L2"]),
    ("too many legs", {"g.amputation": ["L1,L2,R1"]}, ["amputation", "at most 2"]),
    ("max legs > half", {"g.max_amputated": 3}, ["max_amputated", "3", "half"]),
    ("negative trials", {"g.trials": -1}, ["trials", "-1", ">= 1"]),
    ("zero trials", {"g.trials": 0}, ["trials", "0"]),
    ("trials missing", {"g.trials": None}, ["trials", "required"]),
    ("rate > 1", {"g.a_slow": 1.5}, ["a_slow = 1.5", "in [0, 1]"]),
    ("rate < 0", {"g.b_fast": -0.1}, ["b_fast = -0.1", "in [0, 1]"]),
    ("negative noise", {"g.noise_std": -0.1}, ["noise_std = -0.1", ">= 0"]),
    ("renamed key", {"g.noise": 0.1}, ["unknown key 'noise'", "now 'noise_std'"]),
    ("unknown mode", {"g.mode": "turbo"}, ["mode", "turbo", "adaptive", "slow_only"]),
    ("unknown top key", {"secnds": 3}, ["unknown key", "secnds", "did you mean 'seconds'"]),
    ("unknown group key", {"g.nosie": 0.1}, ["unknown key", "nosie", "noise_std"]),
    ("amputation after end", {"g.amputation_time": 2.0}, ["amputation_time", "2.0", "before"]),
    ("bad amputation mode", {"g.amputation_mode": "cut"}, ["amputation_mode", "cut", "lift"]),
    ("fixed without alpha", {"g.mode": "fixed"}, ["alpha_fixed", "required"]),
    ("alpha missing robot", {"g.mode": "fixed", "g.alpha_fixed": {"6": 0.1}}, ["missing 4"]),
    ("negative alpha", {"g.mode": "fixed", "g.alpha_fixed": -1.0}, ["alpha_fixed", "-1.0"]),
    ("negative seed", {"seed": -3}, ["seed", "-3"]),
    ("bad friction", {"friction": [1.2, 0.8]}, ["friction", "lo <= hi"]),
    ("bad name", {"name": "a/b"}, ["name = 'a/b'", "file-name"]),
    ("empty pattern", {"g.amputation": ["L1", ""]}, ["amputation = ''", "at least one leg"]),
    ("bad alpha table key", {"g.alpha_fixed": {"x": 0.1}}, ["alpha_fixed", "'x'", "leg count"]),
    ("zero seconds", {"seconds": 0.0}, ["seconds", "0.0", "> 0"]),
    ("no groups", {"group": []}, ["group", "at least one"]),
    ("duplicate group", {"g.name": "intact"}, ["name", "intact", "unique"]),
]


def _bad_dict(change: dict) -> dict:
    import tomllib

    data = tomllib.loads(GOOD)
    for key, value in change.items():
        target, key = (data["group"][1], key[2:]) if key.startswith("g.") else (data, key)
        if value is None:
            target.pop(key)
        else:
            target[key] = value
    return data


@pytest.mark.parametrize("what, change, words", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_fails_with_named_field_before_compiling(
    what, change, words, no_compile, tmp_path
):
    with pytest.raises(st.StudyError) as info:
        study = st.from_dict(_bad_dict(change), "bad.toml")
        runner.run_study(study, tmp_path)  # not reached: from_dict validates
    msg = str(info.value)
    for w in words:
        assert w in msg, f"{what}: {w!r} not in {msg!r}"
    assert not list(tmp_path.iterdir())


def test_bad_dataclass_study_fails_in_run_study_before_compiling(no_compile, tmp_path):
    bad = dataclasses.replace(small_study(), robots=(4, 7))
    with pytest.raises(st.StudyError, match="robots = 7"):
        runner.run_study(bad, tmp_path)
    unresolved = presets.preset("quick", "baselines")
    with pytest.raises(st.StudyError, match="alpha_fixed = 'intact'"):
        runner.run_study(unresolved, tmp_path)


@pytest.mark.parametrize(
    "option, value", [("chunk_size", 0), ("tile", -2), ("memory_budget", 0), ("tile", 2.5)]
)
def test_bad_engine_options_fail_before_compiling(option, value, no_compile, tmp_path):
    with pytest.raises(st.StudyError, match=f"{option} = {value}"):
        runner.run_study(small_study(), tmp_path, **{option: value})
    with pytest.raises(st.StudyError, match="placement = 'mesh'"):
        runner.run_study(small_study(), tmp_path, placement="mesh")


def test_bad_per_robot_tile_fails_before_compiling(no_compile, tmp_path):
    with pytest.raises(st.StudyError, match=r"tile\[4\] = 0"):
        runner.run_study(small_study(), tmp_path, tile={4: 0})


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(st.StudyError, match="cannot read"):
        st.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nrobots = [4\n')
    with pytest.raises(st.StudyError, match=r"bad.toml: malformed TOML"):
        st.load(bad)
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{")
    with pytest.raises(st.StudyError, match="malformed JSON"):
        st.load(bad_json)
    with pytest.raises(st.StudyError, match="name is missing"):
        st.loads("[[group]]\ntrials = 1\n")


# --- Amputation patterns ----------------------------------------------------------------------


@pytest.mark.parametrize("n, k, count", [(4, 1, 4), (4, 2, 10), (6, 2, 21), (6, 3, 41)])
def test_exhaustive_pattern_counts(n, k, count):
    pats = patterns.all_patterns(n, k)
    assert len(pats) == count == sum(math.comb(n, i) for i in range(1, k + 1))
    assert len(set(pats)) == count


def test_one_pattern_parser_for_files_lists_and_the_command_line():
    """Patterns "L1,R3;L2" read the same in a study file (string or list) and on the CLI."""
    assert patterns.parse("L1,R3;L2") == patterns.parse(["L1,R3", "L2"]) == ("L1,R3", "L2")
    assert patterns.parse("L1;;L2;") == ("L1", "L2")  # empty patterns between separators
    assert patterns.parse("random") == "random" and patterns.parse("none") == "none"
    assert patterns.legs("L1,R3;L2", 6) == [(0, 5), (1,)]

    def one_group(amputation):
        return dataclasses.replace(
            small_study(), groups=(st.Group("g", amputation=amputation, amputation_time=1.0),)
        )

    as_text = tb.expand(one_group("L1,R2;L2"), 4)
    as_list = tb.expand(one_group(("L1,R2", "L2")), 4)
    cli_args = _args("amputation", "--amputation", "L1,R2;L2", "--robots", "4")
    from_cli = tb.expand(options.from_args("amputation", cli_args), 4)
    for t in (as_text, as_list, from_cli):
        assert list(t.pattern) == ["L1,R2", "L2"]
    with pytest.raises(st.StudyError, match="'L9' on 4 legs"):
        st.validate(one_group("L1;L9"))


def test_random_patterns_follow_the_study_and_are_reproducible():
    draw = lambda: patterns.random_patterns(np.random.default_rng(3), 8, 2000, 4)  # noqa: E731
    a = draw()
    assert a == draw()
    sizes = np.array([len(p) for p in a])
    assert set(sizes) == {1, 2, 3, 4}
    np.testing.assert_allclose(np.bincount(sizes)[1:] / len(a), 0.25, atol=0.04)
    assert all(len(set(p)) == len(p) and max(p) < 8 for p in a)
    legs = np.bincount(np.concatenate(a), minlength=8) / sizes.sum()
    np.testing.assert_allclose(legs, 1 / 8, atol=0.02)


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


# --- Expansion --------------------------------------------------------------------------------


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
    # the program gets "no amputation" as it always had: +inf and mode 0 (derived here only)
    assert p.amputation_time.tolist() == [np.inf, 1.0]
    fix_intact = dataclasses.replace(s.groups[0], amputation_mode="fix", amputation_time=0.5)
    q = tb.expand(dataclasses.replace(s, groups=(fix_intact,)), 4).params()
    assert np.all(np.isinf(q.amputation_time)) and np.all(q.amputation_mode == 0)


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


def test_trial_keys_depend_on_seed_and_index_only():
    import jax

    a = jax.random.key_data(provenance.trial_keys(0, np.array([0, 1, 5])))
    b = jax.random.key_data(provenance.trial_keys(0, np.array([5])))
    np.testing.assert_array_equal(a[2], b[0])
    assert not np.array_equal(a[0], a[1])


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


# --- Presets and command line -----------------------------------------------------------------


@pytest.mark.parametrize("kind", presets.KINDS)
def test_presets(kind):
    quick, paper = presets.preset("quick", kind), presets.preset("paper", kind)
    st.validate(quick), st.validate(paper)
    assert quick.robots == (6,) and paper.robots == (4, 6, 8, 20)
    assert paper.seconds == 30.0
    n = {"intact": 200, "amputation": 500, "baselines": 200}[kind]
    assert all(g.trials == n for g in paper.groups)
    if kind == "amputation":
        assert paper.groups[0].amputation == "random" and paper.groups[0].amputation_time == 15
    if kind == "baselines":
        assert [g.mode for g in paper.groups] == list(presets.BASELINE_MODES)
        assert st.unresolved(paper) == ["fixed"]
    with pytest.raises(st.StudyError, match="name = 'fast'"):
        presets.preset("fast", kind)


def _args(kind, *argv):
    return options.add_arguments(argparse.ArgumentParser(), kind).parse_args(list(argv))


def test_from_args_overrides():
    s = options.from_args(
        "intact", _args("intact", "--robots", "4,8", "--trials", "7", "--seconds", "5")
    )
    assert s.robots == (4, 8) and s.groups[0].trials == 7 and s.seconds == 5
    a = options.from_args("amputation", _args("amputation", "--seconds", "10"))
    assert a.groups[0].amputation_time == 5.0  # moved to mid-trial
    a = options.from_args(
        "amputation", _args("amputation", "--amputation", "all", "--max-amputated", "2")
    )
    assert len(tb.expand(a, 6)) == 21 and a.groups[0].trials is None  # one per pattern
    a = options.from_args(
        "amputation", _args("amputation", "--amputation", "L1,R3;L2", "--trials", "4")
    )
    assert list(tb.expand(a, 6).pattern) == ["L1,R3", "L2", "L1,R3", "L2"]
    with pytest.raises(st.StudyError, match="robots = 5"):
        options.from_args("intact", _args("intact", "--robots", "4,5"))
    s = options.from_args("intact", _args("intact", "--b-slow", "0.001", "--mode", "slow_only"))
    assert {(g.b_slow, g.mode) for g in s.groups} == {(0.001, "slow_only")}
    a = options.from_args("amputation", _args("amputation", "--seconds", "40"))
    assert a.groups[0].amputation_time == 15.0  # still before the end: kept


def test_option_text_that_is_no_value_fails_while_parsing(capsys):
    for argv, words in [
        (["--robots", "x"], ["argument --robots", "'x'", "even leg counts"]),
        (["--b-slow", "fast"], ["argument --b-slow", "'fast'", "a finite number in [0, 1]"]),
        (["--max-legs", "2"], ["--max-legs is now --max-amputated"]),
        (["--noise", "0.2"], ["--noise is now --noise-std"]),
    ]:
        with pytest.raises(SystemExit):
            _args("amputation", *argv)
        err = capsys.readouterr().err
        for w in words:
            assert w in err, (argv, err)


def test_with_fixed_alpha_fills_placeholders_only():
    s = presets.preset("quick", "baselines")
    r = presets.with_fixed_alpha(s, {6: 0.08})
    assert st.unresolved(r) == [] and r.for_robot(6).groups[1].alpha_fixed == 0.08
    assert tb.expand(r, 6).alpha_fixed[np.flatnonzero(tb.expand(r, 6).mode == "fixed")[0]] == (
        np.float32(0.08)
    )


# --- Engine plan (host-side) ------------------------------------------------------------------


class _Dev:
    platform, device_kind, id = "cpu", "cpu", 0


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

    r, s = robots.load_robot(4), ro.Settings(seconds=1.0)
    assert pl.make_plan(r, s, 9, [_Dev()], chunk_size=3, tile=2).chunk_size == 4
    assert pl.make_plan(r, s, 9, [_Dev()] * 3, tile=2).chunk_size == 6  # one call
    assert pl.make_plan(r, s, 9, [_Dev()], tile=4).tile == 4


def test_tile_choice_is_a_power_of_two_within_bounds():
    from mjx_legs.core import robots

    r, s = robots.load_robot(4), ro.Settings(seconds=30.0)
    assert pl.choose_tile(r, s, 1000, _Dev()) == pl.MAX_TILE["cpu"]
    assert pl.choose_tile(r, s, 5, _Dev()) == 8  # next power of two of a small study
    assert pl.choose_tile(r, s, 1, _Dev()) == pl.MIN_TILE
    per = pl.bytes_per_trial(r, s)
    assert pl.choose_tile(r, s, 1000, _Dev(), memory_budget=5 * per) == 4
    assert pl.choose_tile(r, s, 1000, _Dev(), memory_budget=1) == pl.MIN_TILE


def test_run_key_changes_with_whatever_changes_results():
    from mjx_legs.core import robots

    r, s = robots.load_robot(4), small_study()
    plan = pl.Plan(9, 2, 1, 2)
    key = provenance.run_key(s, r, plan, [_Dev()], "device")
    assert provenance.run_key(s, r, plan, [_Dev()], "device", deterministic=False) == key  # CPU
    assert key == provenance.run_key(s, r, plan, [_Dev()], "device")
    noisier = dataclasses.replace(
        s, groups=(dataclasses.replace(s.groups[0], noise_std=0.2),) + s.groups[1:]
    )
    other_robot = dataclasses.replace(s, robots=(4, 6))  # adding a robot keeps legs4's chunks
    assert provenance.run_key(other_robot, r, plan, [_Dev()], "device") == key
    changed = [
        provenance.run_key(noisier, r, plan, [_Dev()], "device"),
        provenance.run_key(s, r, pl.Plan(9, 2, 1, 4), [_Dev()], "device"),
        provenance.run_key(s, r, pl.Plan(9, 4, 1, 4), [_Dev()], "device"),
        provenance.run_key(s, r, plan, [_Dev()], "spmd"),
        provenance.run_key(s, robots.load_robot(6), plan, [_Dev()], "device"),
    ]
    assert key not in changed and len(set(changed)) == len(changed)


# --- Store and summary on synthetic results ---------------------------------------------------


def _fake_results(table, n_series=2, n_time=5):
    n, L = len(table), table.n_legs
    rng = np.random.default_rng(0)
    res = {"trial": table.trial, "series_trial": table.trial[:n_series]}
    res["m.speed_end"] = rng.normal(0.1, 0.05, n).astype(np.float32)
    res["m.gait_time"] = np.where(np.arange(n) % 2, np.inf, 3.0).astype(np.float32)
    res["m.readapt_time"] = np.where(table.n_amputated == 0, np.nan, 2.0)
    res["m.alpha_end"] = rng.uniform(0, 0.1, (n, L)).astype(np.float32)
    res["m.rel_phase_end"] = rng.uniform(-3, 3, (n, L, L)).astype(np.float32)
    res["m.gait_class_end"] = (np.arange(n) % 3).astype(np.int32)
    res["m.fell"] = np.arange(n) == 1
    res["m.diverged"] = np.zeros(n, bool)
    for k, dims in store.SERIES_DIMS.items():
        shape = (n_series, n_time) + tuple({"xyz": 3, "leg": L, "neuron": 2}[d] for d in dims)
        res[f"s.{k}"] = rng.normal(size=shape).astype(np.float32)
    res["s.contact"] = res["s.contact"] > 0
    return res


def test_dataset_round_trip_and_summary(tmp_path):
    s = small_study()
    t = tb.expand(s, 4)
    ds = store.build_dataset(
        t,
        _fake_results(t),
        ("L1", "L2", "R1", "R2"),
        np.arange(5) * 0.1,
        {"study": st.to_json(s), "n_legs": 4},
    )
    path = store.write_dataset(ds, tmp_path / "x.nc")
    back = store.load(path, lazy=False)
    xr.testing.assert_identical(back, ds)
    assert back.alpha.dims == ("series", "time", "leg") and back.o.dims[-1] == "neuron"
    assert back.rel_phase_end.dims == ("trial", "leg", "leg2")
    assert back.disabled.dtype == bool and back.fell.dtype == bool
    assert back.group.values.tolist()[:4] == ["intact"] * 3 + ["amp"]
    assert back.gait_class_end.attrs["flag_meanings"].split()[2] == "trot"
    assert st.loads(back.attrs["study"], fmt="json") == s
    assert store.read_attr(path, "n_legs") == 4 and store.read_attr(tmp_path / "no.nc", "x") is None

    rows = summary.summarize(back)
    assert [r["group"] for r in rows] == ["intact", "amp", "fixed"]
    walk = summary.walking(back).values
    assert not walk[1]  # fell
    assert rows[0]["walking"] == pytest.approx(walk[:3].mean())
    assert "readapt_median" in rows[1] and "readapt_median" not in rows[0]
    table = summary.format_table(rows)
    assert "legs" in table.splitlines()[0] and len(table.splitlines()) == 5


def test_converged_alpha():
    ds = xr.Dataset(
        {
            "alpha_end": (("trial", "leg"), [[0.1, 0.3], [9.0, 9.0]]),
            "fell": ("trial", [False, True]),
            "diverged": ("trial", [False, False]),
        }
    )
    assert summary.mean_converged_alpha(ds) == pytest.approx(0.2)
    # The baselines' reference (study layer) is the same statistic as the summary's.
    assert runner.mean_converged_alpha(ds) == summary.mean_converged_alpha(ds)


def test_atomic_chunk_write(tmp_path):
    path = store.chunk_path(tmp_path / "c", 12, "abc")
    assert path.name == "chunk-00012-abc.npz"
    store.write_chunk(path, {"trial": np.arange(3), "m.x": np.ones(3)}, "abc")
    assert store.read_chunk(path)["m.x"].tolist() == [1, 1, 1]
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary left

    def fail(tmp):
        pathlib.Path(tmp).write_text("partial")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        store.atomic_write(tmp_path / "c" / "other.npz", fail)
    assert [p.name for p in path.parent.iterdir()] == [path.name]


# --- Sweep entry points (no compile: they fail or read files) ----------------------------------


def test_sweep_and_cli_reject_bad_options_before_compiling(no_compile, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        cli.sweep_main("intact", ["--robots", "4,5", "--out", str(tmp_path)])
    assert info.value.code == 2 and "robots = 5" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.sweep_main("amputation", ["--amputation", "L9", "--robots", "4"])
    assert "'L9'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        cli.main(["study", "--kind", "amputation", "--trials", "-1", "--out", str(tmp_path)])
    assert info.value.code == 2 and "trials = -1" in capsys.readouterr().err


def test_fixed_alpha_from_intact_results(no_compile, tmp_path):
    s = small_study()
    t = tb.expand(s, 4)
    res = _fake_results(t)
    ds = store.build_dataset(t, res, ("L1", "L2", "R1", "R2"), np.arange(5) * 0.1, {"n_legs": 4})
    store.write_dataset(ds, tmp_path / "intact-legs4.nc")
    ok = ~res["m.fell"] & ~res["m.diverged"]
    expected = float(res["m.alpha_end"][ok].mean())
    baselines = dataclasses.replace(presets.preset("quick", "baselines"), robots=(4,))
    for source in (tmp_path, tmp_path / "intact-legs4.nc"):
        alpha = runner.fixed_alpha_reference(baselines, tmp_path, intact=source)
        assert alpha == {4: pytest.approx(expected)}
    with pytest.raises(FileNotFoundError, match="legs6"):
        runner.fixed_alpha_reference(
            presets.preset("quick", "baselines"), tmp_path, intact=tmp_path
        )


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
    t = tb.expand(st.validate(s), 4)
    assert list(t.body) == [bodies.DEFAULT_BODY] * 2 + ["as_written"] * 2
    assert list(t.sensing) == ["lab", "lab", "as_written", "lab"]
    assert t.bodies == (bodies.DEFAULT_BODY, "as_written")
    p = t.params(np.array([1, 3]))
    np.testing.assert_array_equal(p.body, [0.0, 1.0])
    np.testing.assert_array_equal(p.sensing.per_weight, [0.0, 0.0])  # both rows: lab sensing
    np.testing.assert_array_equal(t.params().sensing.per_weight, [0, 0, 1, 0])
    with pytest.raises(st.StudyError, match="group\\[0\\].model = 'lab-wheels'"):
        st.validate(
            dataclasses.replace(s, groups=(st.Group(name="x", trials=1, model="lab-wheels"),))
        )


def test_sweep_options_set_every_groups_model_and_substeps():
    s = options.from_args(
        "baselines", _args("baselines", "--model", "as_written", "--substeps", "4")
    )
    assert {g.model for g in s.groups} == {"as_written"} and s.substeps == 4
