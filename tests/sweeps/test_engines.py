"""sweeps/engines.py: its options are checked before anything runs."""

import contextlib
import io

import pytest

from sweeps import engines


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--robots", "5"], "--robots '5'"),
        (["--trials", "1"], "at least 2"),
        (["--from", "gpu=results/x"], "ENGINE one of mjx, c"),
        (["--from", "results/x"], "ENGINE=DIR"),
    ],
)
def test_bad_options_are_refused(argv, says):
    with pytest.raises(SystemExit), contextlib.redirect_stderr(io.StringIO()) as err:
        engines.parse_args(argv)
    assert says in err.getvalue()


def test_a_missing_results_file_is_named(tmp_path):
    args = engines.parse_args(["--robots", "4", "--from", f"mjx={tmp_path}"])
    with pytest.raises(FileNotFoundError, match="intact-legs4.nc"):
        engines.results("mjx", args)
    assert engines.study("c", args).engine == "c"
    assert engines.study("c", args).groups[0].trials == 64
