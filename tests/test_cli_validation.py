"""mjx_legs.cli without compiling: sweeps and the study command refuse bad options before any
compile (any compile fails these tests), and the report command runs on results files."""

import pytest

from mjx_legs import cli
from tests.helpers import write_results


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
