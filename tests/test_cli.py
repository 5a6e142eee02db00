"""mjx_legs.cli: `walk`, the sweeps and `study` refuse bad input with a message naming the value
before compiling (any compile fails these tests); `report` runs on results files."""

import argparse
import json

import numpy as np
import pytest

from mjx_legs import cli
from mjx_legs.core import engines, robots
from mjx_legs.core import rollout as ro
from mjx_legs.study import compile as cp
from mjx_legs.study import options
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb
from tests.helpers import write_results


@pytest.fixture(autouse=True)
def no_compile(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("make_rollout was called: validation must come first")

    monkeypatch.setattr(ro, "make_rollout", refuse)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--robots", "5"], "robots = 5: an even integer leg count >= 4"),
        (["--robots", "2"], "robots = 2"),
        (["--robots", "six"], "six"),
        (["--robots", "6", "--amputation", "L4"], "unknown leg 'L4' for a 6-legged robot"),
        (["--robots", "6", "--amputation", "L1,R1,L2,R2"], "may lose at most 3"),
        (["--robots", "6", "--amputation", "L1,L1"], "named twice"),
        (["--b-slow", "-0.1"], "group[0].b_slow = -0.1: a finite number in [0, 1] [1/tick]"),
        (["--b-fast", "1.5"], "b_fast = 1.5: a finite number in [0, 1]"),
        (["--noise-std", "-1"], "noise_std = -1.0: a finite number >= 0"),
        (
            ["--amputation", "L1", "--amputation-time", "40", "--seconds", "30"],
            "amputation_time = 40.0: before the end of the trial (seconds = 30.0)",
        ),
        (["--seconds", "0"], "seconds = 0.0: a finite number > 0 [s]"),
        (["--mode", "fixed"], "alpha_fixed = None: required for mode 'fixed'"),
        (["--mode", "turbo"], "mode = 'turbo': one of adaptive, fixed"),
        (["--friction", "1.2,0.8"], "friction = [1.2, 0.8]: a range [lo, hi] with 0 < lo <= hi"),
        (["--seed", "-1"], "seed = -1: an integer in [0, 2**32)"),
        (["--model", "labx"], "unknown model 'labx'"),
        (["--model", "lab-wheels"], "unknown model ingredient 'wheels'"),
        # the options' earlier names answer with the new ones
        (["--legs", "6"], "--legs is now --robots"),
        (["--Bs", "0.1"], "--Bs is now --b-slow"),
        (["--amputate", "L1"], "--amputate is now --amputation"),
        (["--at", "3"], "--at is now --amputation-time"),
        (["--learner", "none"], "--learner is now --mode"),
    ],
)
def test_walk_rejects_bad_input_before_compiling(capsys, argv, message):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["walk", *argv])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def test_leg_count_messages_name_the_option_once(capsys):
    for bad in ("5", "abc"):
        with pytest.raises(SystemExit):
            cli.main(["walk", "--robots", bad])
        error = capsys.readouterr().err.strip().splitlines()[-1]  # after the usage lines
        assert error.count("robots") == 1, error
        assert "even" in error and bad in error, error


def test_walk_study_is_a_one_group_study_of_the_options():
    """walk's trials are the trials of the one-group study its options describe: the same
    schema, override rules and expansion as a sweep's (hence trial 0's parameters and key)."""
    parser = argparse.ArgumentParser()
    options.add_trial_arguments(parser, cli.WALK)
    args = parser.parse_args(
        ["--robots", "4", "--trials", "3", "--amputation", "L1", "--seconds", "10"]
        + ["--b-slow", "0.001", "--seed", "5"]
    )
    study = options.trial_study(args)
    assert study.robots == (4,) and study.seed == 5 and len(study.groups) == 1
    (g,) = study.groups
    assert g.trials == 3 and g.b_slow == 0.001 and g.amputation == ("L1",)
    assert g.amputation_time == 5.0  # --seconds moved the default 15 s to mid-trial
    table = tb.expand(study, 4)
    assert list(table.pattern) == ["L1"] * 3 and len(set(table.friction)) == 3
    same = st.override(cli.WALK, {"robots": (4,), "seconds": 10.0, "seed": 5},
                       {"trials": 3, "amputation": ("L1",), "b_slow": 0.001})  # fmt: skip
    for k, v in tb.expand(same, 4).columns().items():
        np.testing.assert_array_equal(v, table.columns()[k], err_msg=k)


def test_walk_on_the_c_engine_runs_the_c_engine(tmp_path, capsys):
    """``walk --engine c`` runs its trial on MuJoCo's C engine (no MJX program: this module's
    fixture refuses one), and that trial is trial 0 of the same study on the study runner's
    C-engine path (the same metrics)."""
    argv = ["--robots", "4", "--seconds", "1", "--engine", "c"]
    assert cli.main(["walk", *argv, "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "the C engine" in text and "MJX" not in text
    got = json.loads((tmp_path / "walk-4legs.json").read_text())[0]
    parser = argparse.ArgumentParser()
    options.add_trial_arguments(parser, cli.WALK)
    study = options.trial_study(parser.parse_args(argv))
    table = tb.expand(study, 4)
    rset = robots.load_set(4, table.variants)
    c = engines.get("c")
    ref = cp.run_trials_engine(c, rset, study.settings(), table, table.trial, workers=1)
    assert got["walk_speed_end"] == pytest.approx(float(ref["m.walk_speed_end"][0]), rel=1e-5)
    assert got["heading_change_deg"] == pytest.approx(
        float(np.degrees(ref["m.heading_change"][0])), abs=1e-3
    )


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


def test_report_command(tmp_path, capsys):
    res = write_results(tmp_path / "res", with_sensitivity=False)
    assert cli.main(["report", str(res)]) == 0
    assert (res / "report" / "claims.md").exists()
    assert "The study's claims" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        cli.main(["report", str(tmp_path / "missing")])
    assert e.value.code == 2
