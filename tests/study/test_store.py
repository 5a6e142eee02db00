"""mjx_legs.study.store: chunk files are written atomically; the metrics' units, and what a
file of an older version reads in place of the metrics it lacks."""

import pathlib

import numpy as np
import pytest

from mjx_legs.study import store, studyfile
from mjx_legs.study import table as tb
from tests.helpers import fake_results, small_study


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


def test_metric_units_and_the_stand_ins_of_an_older_file(tmp_path):
    """The walking speed and turn rate are stored with their units; a file of an older version,
    without them, loads with a warning and reads the net speed (and NaN) in their place."""
    s = small_study()
    t = tb.expand(s, 4)
    res = fake_results(t)
    attrs = {"study": studyfile.to_json(s), "n_legs": 4, "study_name": "small"}
    ds = store.build_dataset(t, res, ("L1", "L2", "R1", "R2"), np.arange(5) * 0.1, attrs)
    for name in ("walk_speed_pre", "walk_speed_end", "speed_end"):
        assert ds[name].attrs["units"] == "m/s", name
    assert ds.turn_rate_pre.attrs["units"] == ds.turn_rate_end.attrs["units"] == "deg/s"
    assert store.lacking(ds) == () and store.older_version_note(ds) == ""
    np.testing.assert_array_equal(store.metric(ds, "walk_speed_end"), res["m.walk_speed_end"])

    old = ds.drop_vars(list(store.STAND_INS))
    path = store.write_dataset(old, tmp_path / "small-legs4.nc")
    with pytest.warns(store.OlderFileWarning, match="small-legs4.nc: small: .* older version"):
        back = store.load(path, lazy=False)
    assert store.lacking(back) == tuple(store.STAND_INS)
    note = store.older_version_note(back)
    assert note == (
        "small: a results file of an older version, without walk_speed_*, turn_rate_*, "
        "heading_track; the walking speed reads speed_* (net speed along the initial heading); "
        "turn_rate_*: not measured; heading_change is wrapped to ±180° (a full circle reads as "
        "no turn)"
    )
    assert ds.heading_track.dims == ("trial", "heading_time")
    assert ds.heading_time.values.tolist() == list(range(11))  # one sample a second
    walk = store.metric(back, "walk_speed_end")
    np.testing.assert_array_equal(walk.values, back.speed_end.values)
    assert walk.name == "walk_speed_end" and walk.attrs["units"] == "m/s"
    turn = store.metric(back.isel(trial=slice(2, 5)), "turn_rate_end")
    assert turn.dims == ("trial",) and turn.trial.values.tolist() == [2, 3, 4]
    assert np.isnan(turn.values).all() and turn.attrs["units"] == "deg/s"
    with pytest.raises(KeyError):
        store.metric(back, "no_such_metric")


def test_trials_csv_has_the_walking_speed_columns(tmp_path):
    """sweeps/export.py's CSV: one column per scalar metric, the walking speed and turn rate
    among them (empty for the rows of a file of an older version)."""
    import pandas as pd

    s = small_study()
    t = tb.expand(s, 4)
    res = fake_results(t)
    ds = store.build_dataset(t, res, ("L1", "L2", "R1", "R2"), np.arange(5) * 0.1, {})
    new = store.write_dataset(ds, tmp_path / "new-legs4.nc")
    old = store.write_dataset(ds.drop_vars(list(store.STAND_INS)), tmp_path / "old-legs4.nc")
    with pytest.warns(store.OlderFileWarning):
        out = store.trials_csv([new, old], tmp_path / "trials.csv")
    table = pd.read_csv(out)
    for name in ("walk_speed_pre", "walk_speed_end", "turn_rate_pre", "turn_rate_end"):
        rows = table[name]
        np.testing.assert_allclose(rows[table.study == "new"], res[f"m.{name}"], rtol=1e-5)
        assert rows[table.study == "old"].isna().all(), name
    assert "speed_end" in table and "alpha_end_mean" in table
