"""`mjx-legs walk`: bad input fails fast, with a message naming the value, before compiling."""

import pytest

from mjx_legs import cli
from mjx_legs.core import rollout as ro


@pytest.fixture(autouse=True)
def no_compile(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("make_rollout was called: validation must come first")

    monkeypatch.setattr(ro, "make_rollout", refuse)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--legs", "5"], "got 5"),
        (["--legs", "2"], "got 2"),
        (["--legs", "six"], "six"),
        (["--legs", "6", "--amputate", "L4"], "unknown leg 'L4' for a 6-legged robot"),
        (["--legs", "6", "--amputate", "L1,R1,L2,R2"], "may lose at most 3"),
        (["--legs", "6", "--amputate", "L1,L1"], "named twice"),
        (["--Bs", "-0.1"], "--Bs must be a finite number >= 0, got '-0.1'"),
        (["--Bf", "1.5"], "b_fast must be in [0, 1], got 1.5"),
        (["--noise", "-1"], "--noise"),
        (["--amputate", "L1", "--at", "40", "--seconds", "30"], "--at 40.0 s is not before"),
        (["--seconds", "0"], "--seconds must be a finite number > 0, got '0'"),
        (["--model", "labx"], "unknown model 'labx'"),
        (["--model", "lab-wheels"], "unknown model ingredient 'wheels'"),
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
            cli.main(["walk", "--legs", bad])
        error = capsys.readouterr().err.strip().splitlines()[-1]  # after the usage lines
        assert error.count("--legs") == 1, error
        assert "even" in error and bad in error, error
