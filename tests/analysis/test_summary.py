"""mjx_legs.analysis.summary on synthetic results written and read back in the store format."""

import numpy as np
import pytest
import xarray as xr

from mjx_legs.analysis import summary
from mjx_legs.study import presets, store, studyfile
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
        {"study": studyfile.to_json(s), "n_legs": 4},
    )
    path = store.write_dataset(ds, tmp_path / "x.nc")
    back = store.load(path, lazy=False)
    xr.testing.assert_identical(back, ds)
    assert back.alpha.dims == ("series", "time", "leg") and back.o.dims[-1] == "neuron"
    assert back.rel_phase_end.dims == ("trial", "leg", "leg2")
    assert back.disabled.dtype == bool and back.fell.dtype == bool
    assert back.group.values.tolist()[:4] == ["intact"] * 3 + ["amp"]
    assert back.gait_class_end.attrs["flag_meanings"].split()[2] == "trot"
    assert studyfile.loads(back.attrs["study"], fmt="json") == s
    assert store.read_attr(path, "n_legs") == 4 and store.read_attr(tmp_path / "no.nc", "x") is None

    for name, unit in (("walk_speed_end", "m/s"), ("speed_end", "m/s"), ("turn_rate_end", "deg/s")):
        assert back[name].attrs["units"] == unit, name

    rows = summary.summarize(back)
    assert [r["group"] for r in rows] == ["intact", "amp", "fixed"]
    walk = summary.walking(back).values
    assert not walk[1]  # fell
    np.testing.assert_array_equal(
        walk, ~back.fell.values & (back.walk_speed_end.values > summary.WALKING_MIN_SPEED)
    )
    assert rows[0]["walking"] == pytest.approx(walk[:3].mean())
    for key, name in summary.MOTION.items():  # means over the group's trials
        x = back[name][:3].values
        x = np.abs(x) if key in summary.MAGNITUDES else x  # |turn rate|: no cancelling
        assert rows[0][key] == pytest.approx(float(x.mean()), rel=1e-5), key
        assert rows[0][f"{key}_ci"] > 0, key
    # the unwrapped heading change: median magnitude [deg], fraction ending within 45 deg
    turn = np.degrees(back.heading_change[:3].values)
    assert rows[0]["heading_abs_median"] == pytest.approx(np.median(np.abs(turn)), rel=1e-5)
    assert rows[0]["keeps_heading"] == pytest.approx(np.mean(np.abs(turn) <= 45.0))
    assert "readapt_median" in rows[1] and "readapt_median" not in rows[0]
    assert not any("note" in r for r in rows)
    table = summary.format_table(rows)
    header = table.splitlines()[0]
    assert "legs" in header and len(table.splitlines()) == 5
    assert "walking speed [m/s]" in header and "net speed" in header and "|turn| [deg/s]" in header
    assert "within 45°" in header
    assert f"{rows[0]['turn_abs']:.1f} ± {rows[0]['turn_abs_ci']:.1f}" in table.splitlines()[2]


def test_summary_of_an_older_file_reads_the_net_speed(tmp_path):
    """A results file without walk_speed (an older version): its net speed stands in for the
    walking speed, the turn rate is not measured, and the table says so under it."""
    s = small_study()
    t = tb.expand(s, 4)
    res = {k: v for k, v in fake_results(t).items() if k[2:] not in store.STAND_INS}
    attrs = {"study": studyfile.to_json(s), "n_legs": 4, "study_name": "small"}
    ds = store.build_dataset(t, res, ("L1", "L2", "R1", "R2"), np.arange(5) * 0.1, attrs)
    path = store.write_dataset(ds, tmp_path / "small-legs4.nc")
    assert store.lacking(ds) == tuple(store.STAND_INS)
    with pytest.warns(store.OlderFileWarning, match="small: a results file of an older version"):
        rows = summary.summarize_files({4: path})
    walk = summary.walking(ds).values
    np.testing.assert_array_equal(walk, ~ds.fell.values & (ds.speed_end.values > 0.02))
    assert rows[0]["walk_speed"] == rows[0]["net_speed"]
    assert np.isnan(rows[0]["turn_abs"])
    assert all("reads speed_*" in r["note"] for r in rows)
    lines = summary.format_table(rows).splitlines()
    assert len(lines) == 6 and lines[-1].startswith("* small: a results file of an older")
    assert "*" in lines[2] and " - " in lines[2]  # the stand-in marked, no turn rate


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
    assert summary.mean_converged_alpha is presets.mean_converged_alpha  # one definition
