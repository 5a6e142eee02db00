"""The parameter schema: every parameter is declared once, and everything else follows from it.

A parameter is one field of ``spec.Study`` or ``spec.Group`` declared with ``schema.param``.
These tests check that no parameter is half-declared: each has its metadata, its command-line
option, a TOML/JSON round trip, its per-trial columns in the TrialTable and the store, and (when
traced) reaches the compiled program's inputs. Host-only: nothing is compiled.
"""

import argparse
import dataclasses
import json

import numpy as np
import pytest

from mjx_legs import cli
from mjx_legs.core import controller as ctl
from mjx_legs.core import loop as lp
from mjx_legs.study import compile as cp
from mjx_legs.study import options, schema, store, studyfile, validation
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb

FIELDS = [(cls, name, m) for cls in (st.Study, st.Group) for name, m in schema.fields(cls)]
IDS = [f"{cls.__name__}.{name}" for cls, name, _ in FIELDS]

# A study in which every parameter has an effect: an amputating group of mode "fixed".
BASE = st.Study(
    name="s",
    robots=(4,),
    seconds=4.0,
    save_series=0,
    groups=(
        st.Group(
            name="g", trials=2, mode="fixed", alpha_fixed=0.02, amputation=("L1",),
            amputation_time=1.0,
        ),
    ),
)  # fmt: skip

# One other value of every parameter, as command-line text and as the value it reads as. A new
# parameter needs a line here: the tests below then check everything derived from it.
SAMPLES = {
    "Study.name": ("other", "other"),
    "Study.kind": ("amputation", "amputation"),
    "Study.robots": ("6", (6,)),
    "Study.seed": ("3", 3),
    "Study.seconds": ("5", 5.0),
    "Study.substeps": ("4", 4),
    "Study.engine": ("c", "c"),
    "Study.physics": ("warp", "warp"),
    "Study.servo_scheme": ("implicit", "implicit"),
    "Study.record_every": ("2", 2),
    "Study.solver_iterations": ("2", 2),
    "Study.ls_iterations": ("3", 3),
    "Study.joint_jitter": ("0.03", 0.03),
    "Study.yaw_jitter": ("0.1", 0.1),
    "Study.friction": ("0.8,1.2", (0.8, 1.2)),
    "Study.save_series": ("1", 1),
    "Study.series_every": ("2", 2),
    "Group.name": ("h", "h"),
    "Group.trials": ("3", 3),
    "Group.mode": ("slow_only", "slow_only"),
    "Group.a_slow": ("0.9", 0.9),
    "Group.a_fast": ("0.5", 0.5),
    "Group.b_slow": ("0.001", 0.001),
    "Group.b_fast": ("0.01", 0.01),
    "Group.alpha_fixed": ("0.05", 0.05),
    "Group.noise_std": ("0.2", 0.2),
    "Group.amputation": ("L2", ("L2",)),
    "Group.max_amputated": ("1", 1),
    "Group.amputation_time": ("2", 2.0),
    "Group.amputation_mode": ("fix", "fix"),
    "Group.model": ("as_written", "as_written"),
}


def with_value(cls, name, value) -> st.Study:
    top, group = ({name: value}, {}) if cls is st.Study else ({}, {name: value})
    return validation.validate(st.override(BASE, top, group))


def test_every_parameter_is_declared_with_kind_unit_and_help():
    assert sorted(SAMPLES) == sorted(IDS), "give every parameter a line in SAMPLES"
    for (_, _, m), where in zip(FIELDS, IDS, strict=True):
        assert m.kind in schema.KINDS, where
        assert m.unit and m.help and len(m.help) > 15, where
        assert schema.describe(m), where
        if m.kind == "traced":
            assert m.columns, f"{where}: a traced parameter needs a per-trial column"
    declared = {f.name for cls in (st.Study, st.Group) for f in dataclasses.fields(cls)}
    assert declared - {n for _, n, _ in FIELDS} == {"groups"}  # the one non-parameter field


def _parser(trial=False):
    p = argparse.ArgumentParser()
    if trial:
        options.add_trial_arguments(p, cli.WALK)
    else:
        options.add_arguments(p, "all")
    return p


@pytest.mark.parametrize("cls, name, m", FIELDS, ids=IDS)
def test_every_parameter_is_an_option(cls, name, m):
    text, value = SAMPLES[f"{cls.__name__}.{name}"]
    flag = schema.flag(name, m)
    assert flag == "--" + (m.flag or name).replace("_", "-")
    parsers = [_parser()] + ([_parser(trial=True)] if m.trial_option else [])
    for p in parsers:
        assert flag in p.format_help()
        top, group = options.given(p.parse_args([flag, text]))
        assert (top if cls is st.Study else group) == {name: value}
    # walk/video leave out only what a study saves
    assert m.trial_option or name in ("name", "kind", "save_series", "series_every")


@pytest.mark.parametrize("cls, name, m", FIELDS, ids=IDS)
def test_every_parameter_round_trips_through_toml_and_json(cls, name, m):
    study = with_value(cls, name, SAMPLES[f"{cls.__name__}.{name}"][1])
    assert studyfile.loads(studyfile.to_json(study), fmt="json") == study
    assert studyfile.loads(_toml(studyfile.to_dict(study))) == study
    assert json.loads(studyfile.to_json(study)) != json.loads(studyfile.to_json(BASE))


@pytest.mark.parametrize("cls, name, m", FIELDS, ids=IDS)
def test_every_parameter_reaches_its_columns_and_the_program(cls, name, m):
    study = with_value(cls, name, SAMPLES[f"{cls.__name__}.{name}"][1])
    n = study.robots[0]
    before, after = tb.expand(BASE, 4), tb.expand(study, n)
    for c in m.columns:
        assert c in tb.COLUMNS and tb.COLUMN_FIELDS[c] == (cls, name)
    if m.columns:
        first = m.columns[0]
        changed = not np.array_equal(before.columns()[first], after.columns()[first])
        assert changed or len(before) != len(after), f"{name}: column {first} did not change"
        ds = _dataset(study)
        for c in m.columns:
            assert c in ds.coords, c
        if m.unit != schema.NO_UNIT:
            assert ds[first].attrs["units"] == m.unit
    if m.kind == "traced":  # a program input changes
        a, b = cp._args(before, np.arange(2)), cp._args(after, np.arange(2))
        leaves = zip(_leaves(a), _leaves(b), strict=True)
        assert any(not np.array_equal(x, y) for x, y in leaves), f"{name} is not traced"
    if m.kind == "static":
        static = lambda s: (s.settings(), s.robots, s.engine)  # noqa: E731  what compiles or runs
        assert static(study) != static(BASE)


def test_program_inputs_come_from_columns():
    """Each ControllerParams field is a column (rates, learn, alpha_fixed) or a constant of the
    model; every TrialParams field is a column or derived by TrialTable.params."""
    controller = {f.name for f in dataclasses.fields(ctl.ControllerParams)}
    assert set(tb._CONSTANT_CONTROLLER_FIELDS) == controller - set(tb.COLUMNS)
    assert set(tb._CONSTANT_CONTROLLER_FIELDS) == {"gamma", "signed_error", "mi", "lift_sign"}
    trial = {f.name for f in dataclasses.fields(lp.TrialParams)}
    derived = {"controller", "body", "sensing", "amputation_time", "amputation_mode"}
    assert trial - derived <= set(tb.COLUMNS)
    p = tb.expand(BASE, 4).params()
    assert p.controller.a_slow.dtype == np.float32 and p.disabled.shape == (2, 4)


def test_one_checker_for_values_with_messages_naming_what_is_allowed():
    rate = schema.meta(st.Group, "b_slow")
    assert schema.describe(rate) == "a finite number in [0, 1] [1/tick]"
    for bad in (-0.1, 1.5, float("nan"), "x", True, None):
        with pytest.raises(schema.Invalid) as e:
            schema.check(rate, bad)
        assert e.value.allowed == schema.describe(rate)
    schema.check(rate, 0.5)
    seconds = schema.meta(st.Study, "seconds")
    assert schema.describe(seconds) == "a finite number > 0 [s]"
    with pytest.raises(schema.Invalid):
        schema.check(seconds, 0.0)
    with pytest.raises(schema.Invalid, match="one of lift, fix"):
        schema.check(schema.meta(st.Group, "amputation_mode"), "cut")
    with pytest.raises(ValueError, match="kind"):
        schema.param(1.0, kind="dynamic", unit="s", help="x")


def test_override_sets_fields_of_the_study_and_every_group():
    s = st.override(BASE, {"seed": 4}, {"noise_std": 0.3})
    assert s.seed == 4 and {g.noise_std for g in s.groups} == {0.3}
    with pytest.raises(ValueError, match="not parameters of Group: noise"):
        st.override(BASE, {}, {"noise": 0.3})
    # enumerated patterns without trials: one trial per pattern
    assert st.override(BASE, {}, {"amputation": "all"}).groups[0].trials is None
    assert st.override(BASE, {}, {"amputation": "random"}).groups[0].trials == 2
    # a shorter horizon moves an amputation that would fall after the end to mid-trial
    assert st.override(BASE, {"seconds": 1.0}, {}).groups[0].amputation_time == 0.5
    assert st.override(BASE, {"seconds": 3.0}, {}).groups[0].amputation_time == 1.0


def test_no_amputation_is_no_disabled_leg():
    intact = dataclasses.replace(BASE, groups=(st.Group(name="i", trials=2),))
    assert not intact.groups[0].amputates
    t = tb.expand(intact, 4)
    assert not t.disabled.any() and set(t.pattern) == {""} and set(t.n_amputated) == {0}
    assert set(t.amputation_mode) == {"lift"}  # the group's setting, without effect
    ds = _dataset(intact)
    assert int(ds.n_amputated.max()) == 0 and ds.amputation_time.attrs["units"] == "s"


def _leaves(args):
    import jax

    return [np.asarray(x) for x in jax.tree.leaves(args)]


def _dataset(study):
    t = tb.expand(study, study.robots[0])
    results = {"trial": t.trial, "series_trial": np.zeros(0, np.int64)}
    names = tuple(f"L{i}" for i in range(t.n_legs))
    return store.build_dataset(t, results, names, np.zeros(0), {})


def _toml(data: dict) -> str:
    """Plain study data as TOML text (top-level keys, then one [[group]] table each)."""

    def value(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + " }"
        return json.dumps(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if k != "group" and v is not None]
    for g in data["group"]:
        lines += ["", "[[group]]"] + [f"{k} = {value(v)}" for k, v in g.items() if v is not None]
    return "\n".join(lines) + "\n"
