"""mjx_legs.study.run, host side: run_study refuses bad studies and engine options before it
compiles anything (any compile fails these tests), and the baselines' fixed alpha is read from
intact results."""

import dataclasses

import numpy as np
import pytest

from mjx_legs.study import presets, store
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb
from tests.helpers import fake_results, small_study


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


def test_fixed_alpha_from_intact_results(no_compile, tmp_path):
    s = small_study()
    t = tb.expand(s, 4)
    res = fake_results(t)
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
