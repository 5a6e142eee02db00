"""mjx_legs.study.options: the sweeps' command-line options and the Study they make."""

import pytest

from mjx_legs.study import options, schema
from mjx_legs.study import table as tb
from tests.helpers import option_args


def test_from_args_overrides():
    s = options.from_args(
        "intact", option_args("intact", "--robots", "4,8", "--trials", "7", "--seconds", "5")
    )
    assert s.robots == (4, 8) and s.groups[0].trials == 7 and s.seconds == 5
    a = options.from_args("amputation", option_args("amputation", "--seconds", "10"))
    assert a.groups[0].amputation_time == 5.0  # moved to mid-trial
    a = options.from_args(
        "amputation", option_args("amputation", "--amputation", "all", "--max-amputated", "2")
    )
    assert len(tb.expand(a, 6)) == 21 and a.groups[0].trials is None  # one per pattern
    a = options.from_args(
        "amputation", option_args("amputation", "--amputation", "L1,R3;L2", "--trials", "4")
    )
    assert list(tb.expand(a, 6).pattern) == ["L1,R3", "L2", "L1,R3", "L2"]
    with pytest.raises(schema.StudyError, match="robots = 5"):
        options.from_args("intact", option_args("intact", "--robots", "4,5"))
    s = options.from_args(
        "intact", option_args("intact", "--b-slow", "0.001", "--mode", "slow_only")
    )
    assert {(g.b_slow, g.mode) for g in s.groups} == {(0.001, "slow_only")}
    a = options.from_args("amputation", option_args("amputation", "--seconds", "40"))
    assert a.groups[0].amputation_time == 15.0  # still before the end: kept


def test_option_text_that_is_no_value_fails_while_parsing(capsys):
    for argv, words in [
        (["--robots", "x"], ["argument --robots", "'x'", "even leg counts"]),
        (["--b-slow", "fast"], ["argument --b-slow", "'fast'", "a finite number in [0, 1]"]),
        (["--max-legs", "2"], ["--max-legs is now --max-amputated"]),
        (["--noise", "0.2"], ["--noise is now --noise-std"]),
    ]:
        with pytest.raises(SystemExit):
            option_args("amputation", *argv)
        err = capsys.readouterr().err
        for w in words:
            assert w in err, (argv, err)


def test_sweep_options_set_every_groups_model_and_substeps():
    s = options.from_args(
        "baselines", option_args("baselines", "--model", "as_written", "--substeps", "4")
    )
    assert {g.model for g in s.groups} == {"as_written"} and s.substeps == 4
