"""mjx_legs.analysis.phases (neighbour lags, contralateral offsets, the lag along the body and
in time, reclassification) and sweeps/phases.py on synthetic results with known phases."""

import json

import numpy as np
import pytest

from mjx_legs.analysis import phases as P
from mjx_legs.core import gaits
from sweeps import phases as sweep
from tests.helpers import CLASS, fake_dataset, intact_study
from tests.signals import OMEGA, PI, outputs

DEG = PI / 180


def side_phases(lags_l, lags_r, contra) -> np.ndarray:
    """Leg phases [L1..Lk, R1..Rk] [rad]: each side's neighbour lags (theta_behind -
    theta_front), R1 ``contra`` after L1."""

    def one(lags, start):
        return start + np.concatenate([[0.0], np.cumsum(lags)])

    return np.concatenate([one(lags_l, 0.0), one(lags_r, contra)])


def relative(phi) -> np.ndarray:
    return np.angle(np.exp(1j * (phi[:, None] - phi[None, :])))


def dataset(phi, n_legs, trials=6, drift=None, strength=0.95):
    """An intact study's results whose every trial ends with leg phases ``phi`` (L,) [rad];
    the saved series run at 1.4 Hz with those offsets (plus ``drift`` (L,) [rad/s], if given).
    """
    rel = np.broadcast_to(relative(phi), (trials, n_legs, n_legs)).copy()
    ds = fake_dataset(
        intact_study(trials=trials, seconds=10.0, robots=(n_legs,)),
        n_legs,
        rel_phase_end=rel,
        rel_strength_end=np.full(rel.shape, strength),
        gait_class_end=np.full(trials, CLASS["none"]),
    )
    t = ds["time"].values
    theta = OMEGA * t[:, None] + phi[None]
    if drift is not None:
        theta = theta + np.asarray(drift)[None] * t[:, None]
    o = np.asarray(outputs(theta))
    ds["o"].values[:] = o[None]
    return ds


LAGS_L = np.array([30, 45, 60, 75, 90, 105, 120, 135, 150]) * DEG  # a ramp, 20 legs
LAGS_R = np.full(9, -60 * DEG)


def test_neighbour_lags_and_partners():
    phi = side_phases(LAGS_L, LAGS_R, 1.0)
    parts = P.neighbour_and_partner(relative(phi), np.ones((20, 20)))
    np.testing.assert_allclose(parts["lag"], np.stack([LAGS_L, LAGS_R]), atol=1e-9)
    contra = P.wrap(phi[10:] - phi[:10])
    np.testing.assert_allclose(parts["contra"], contra, atol=1e-9)
    assert parts["lag"].shape == (2, 9) and parts["contra"].shape == (10,)


def test_circular_quartiles_wrap_around_pi():
    x = np.array([PI - 0.1, -PI + 0.1, PI - 0.05, -PI + 0.2])
    q = P.circular_quartiles(x)
    assert np.all(np.abs(q) > PI - 0.2)  # around +-pi, not around 0
    np.testing.assert_allclose(P.circular_quartiles(np.full((4, 3), 0.5), axis=0), 0.5)
    assert np.isnan(P.circular_quartiles(np.full(3, np.nan))).all()


def test_phase_table_along_body_and_summary():
    ds = dataset(side_phases(LAGS_L, LAGS_R, 1.0), 20)
    table = P.phase_table(ds)
    np.testing.assert_allclose(
        table["lag"].sel(side="L").values, LAGS_L[None].repeat(6, 0), atol=1e-6
    )
    along = P.along_body(table)
    np.testing.assert_allclose(along["median"].sel(side="L"), LAGS_L, atol=1e-6)
    np.testing.assert_allclose(along["median"].sel(side="R"), LAGS_R, atol=1e-6)
    # left: a ramp of 15 deg per pair about its mean 90 deg; right: one lag
    np.testing.assert_allclose(along["trend"].sel(side="L"), 15 * DEG, atol=1e-6)
    np.testing.assert_allclose(along["spread"].sel(side="L"), 60 * DEG, atol=1e-6)
    np.testing.assert_allclose(along["side_lag"].sel(side="L"), 90 * DEG, atol=1e-6)
    np.testing.assert_allclose(along["trend"].sel(side="R"), 0, atol=1e-6)
    np.testing.assert_allclose(along["spread"].sel(side="R"), 0, atol=1e-6)

    s = P.summary(ds)
    assert s["ipsi_lag_by_side"]["R"] == [-60.0, -60.0, -60.0]
    assert s["along_body"]["L"]["1-2"] == [30.0, 30.0, 30.0]
    assert s["lag_bands"]["near_0"] == 0 and s["lag_bands"]["backward"] == 0.5
    assert s["side_patterns"] == {"forward": 0.5, "backward": 0.5}
    assert s["side_lag_difference"][1] == pytest.approx(150.0, abs=0.1)
    # sides running opposite ways: no class, before or now
    assert s["classes_stored"] == {"none": 1.0} and s["classes_reclassified"] == {"none": 1.0}
    assert s["in_time"]["lag_wander"][2] < 1.0 and s["in_time"]["lag_drift_abs"][2] < 1.0
    assert s["in_time"]["settled_time"] == s["in_time"]["gait_time"] == [2.0, 2.0, 2.0]


@pytest.mark.parametrize(
    "left, expected",
    [
        ([-60, -60, -60], "backward"),
        ([-100, -165, -100], "backward"),  # a pair near pi: its order is not read
        ([60, 60, 5], "pair_in_phase"),
        ([-80, 180, 80], "reversal"),
        ([175, 180, -175], "alternating"),
        ([30, 150, 30], "irregular"),
    ],
)
def test_side_patterns(left, expected):
    ds = dataset(side_phases(np.asarray(left) * DEG, np.full(3, 90 * DEG), PI), 8, trials=2)
    ds["disabled"].values[1, 5:7] = 1  # trial 1 lost R2, R3: its right side has no pair
    sides = P.side_patterns(ds)
    assert list(sides[:, 0]) == [expected] * 2
    assert list(sides[:, 1]) == ["forward", ""]


def test_lag_in_time_sees_a_drifting_lag():
    phi = side_phases(np.full(3, 60 * DEG), np.full(3, 60 * DEG), PI)
    drift = np.zeros(8)
    drift[1] = 4 * DEG  # L2 advances 4 deg/s: lag(L1-L2) = theta_L2 - theta_L1 grows
    ds = dataset(phi, 8, drift=drift)
    tm = P.lag_in_time(ds)
    assert tm.sizes["window"] == int(10.0 // P.TIME_WINDOW_S) - int(ds.gait_time[0] > 0)
    t = tm["t_start"].values[0]
    lag = tm["lag"].sel(side="L", pair="1-2").values[0]
    ok = np.isfinite(t)
    expect = 60 * DEG + 4 * DEG * (t[ok] + P.TIME_WINDOW_S / 2)  # a window's mean
    np.testing.assert_allclose(lag[ok], expect, atol=0.01)
    span = t[ok][-1] - t[ok][0]
    np.testing.assert_allclose(
        tm["lag_drift"].sel(side="L", pair="1-2")[0], 4 * DEG * span, atol=0.01
    )
    # settled: the first window within SETTLE_TOL (22.5 deg = 5.6 s of drift) of the last one
    first = t[ok][t[ok] >= t[ok][-1] - 22.5 / 4][0]
    assert float(tm["settled_time"][0]) == pytest.approx(first)
    # the other pairs hold their lag; L2-L3 drifts the other way
    np.testing.assert_allclose(tm["lag_drift"].sel(side="R").values, 0, atol=1e-3)
    assert float(tm["lag_drift"].sel(side="L", pair="2-3")[0]) < -0.1


def test_stored_classes_read_the_files_own_names():
    ds = dataset(side_phases(np.full(3, 1.0), np.full(3, 1.0), PI), 8)
    ds["gait_class_end"].values[:] = 1
    ds["gait_class_end"].attrs["flag_meanings"] = "none trot in_phase"  # another order
    assert list(P.stored_classes(ds)) == ["trot"] * 6
    del ds["gait_class_end"].attrs["flag_meanings"]
    ds.attrs["gait_classes"] = "none wave_backward"
    assert list(P.stored_classes(ds)) == ["wave_backward"] * 6
    del ds.attrs["gait_classes"]
    assert list(P.stored_classes(ds)) == [gaits.GAIT_CLASSES[1]] * 6


@pytest.mark.parametrize(
    "lags_l, lags_r, contra, expected",
    [
        (np.full(9, 1.0), np.full(9, 1.0), PI, "wave_forward"),
        (np.full(9, 1.0), np.full(9, 1.6), PI, "side_waves_forward"),
        (-LAGS_L, -LAGS_L, 0.3, "side_waves_backward"),
        (LAGS_L, LAGS_R, 1.0, "none"),
    ],
)
def test_reclassify(lags_l, lags_r, contra, expected):
    ds = dataset(side_phases(lags_l, lags_r, contra), 20)
    ds["disabled"].values[0, 3] = 1  # trial 0 lost L4: a side wave on the rest still
    new = P.reclassify(ds)
    assert list(new["class"][1:]) == [expected] * 5
    if expected.startswith("side"):
        np.testing.assert_allclose(
            new["side_lags"][1],
            [np.angle(np.mean(np.exp(1j * x))) for x in (lags_l, lags_r)],
            atol=1e-5,
        )


def test_with_current_classes_replaces_the_stored_ones():
    ds = dataset(side_phases(np.full(9, 1.0), np.full(9, 1.6), PI), 20)  # side waves
    ds["gait_class_end"].values[:] = CLASS["none"]  # as an older classifier stored them
    new = P.with_current_classes(ds)
    assert list(P.stored_classes(new)) == ["side_waves_forward"] * 6
    assert list(P.stored_classes(ds)) == ["none"] * 6  # the original is left as it was
    assert new.attrs["gait_classes"] == " ".join(gaits.GAIT_CLASSES) and "reclassified" in new.attrs


def test_the_sweep_writes_figures_and_tables(tmp_path):
    from mjx_legs.study import store

    res, out = tmp_path / "results", tmp_path / "phases"
    res.mkdir()
    store.write_dataset(dataset(side_phases(LAGS_L, LAGS_R, 1.0), 20), res / "intact-legs20.nc")
    phi8 = side_phases(np.full(3, -50 * DEG), np.full(3, -50 * DEG), PI)
    store.write_dataset(dataset(phi8, 8), res / "intact-legs8.nc")
    store.write_dataset(dataset(phi8, 8), res / "amputation-legs8.nc")  # not read
    assert sweep.main([str(res), str(out)]) == 0
    for name in (
        "phases-histograms.png",
        "phases-along-body.png",
        "phases-in-time.png",
        "phases.md",
    ):
        assert (out / name).stat().st_size > 0, name
    table = json.loads((out / "phases.json").read_text())
    assert sorted(table) == ["20", "8"]
    assert table["8"]["classes_reclassified"] == {"wave_backward": 1.0}
    assert table["8"]["transitions"] == {"none -> wave_backward": 6}
    assert "| 8 | 6 |" in (out / "phases.md").read_text()
    assert sweep.main([str(tmp_path / "nothing"), str(out)]) == 2
