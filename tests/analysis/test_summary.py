"""mjx_legs.analysis.summary on synthetic results written and read back in the store format."""

import numpy as np
import pytest
import xarray as xr

from mjx_legs.analysis import summary
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st
from mjx_legs.study import store
from mjx_legs.study import table as tb
from tests.helpers import fake_results, small_study


def test_dataset_round_trip_and_summary(tmp_path):
    s = small_study()
    t = tb.expand(s, 4)
    ds = store.build_dataset(
        t,
        fake_results(t),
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
