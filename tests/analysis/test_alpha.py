"""mjx_legs.analysis.alpha: alpha and its error term per window, and when alpha settles."""

import numpy as np
import pytest

from mjx_legs.analysis import alpha
from mjx_legs.core import controller as ctl
from tests.helpers import fake_dataset, intact_study


def test_settle_times_on_known_curves():
    t_end = np.arange(1, 41) * 3.0  # 3-s windows of a 120-s trial
    tau = 20.0
    rising = 0.03 * (1 - np.exp(-t_end / tau))  # settles
    flat_then_step = np.where(t_end < 60, 0.02, 0.03)  # a late step of 50 %
    never = 0.001 * t_end  # still rising 2.5 % a window at the end: drifts little, never settles
    s = alpha.settle_times(np.stack([rising, flat_then_step, never]), t_end, drift_max=0.1)
    # the drift reading: consecutive windows within 10 % from the first window of rel < 0.1 on
    rel = np.abs(np.diff(rising)) / rising[1:]
    first = t_end[1:][np.argmax(rel < 0.1)]
    assert s["drift"][0] == first
    assert s["drift"][1] == 63.0  # the step at 60 s (the window ending at 60 s) breaks it
    # within 5 % of the last value: 0.03 (1 - e^(-t/20)) >= 0.95 * last from t ~ 60 s
    assert 57.0 <= s["band"][0] <= 63.0 and s["band"][1] == 60.0
    assert s["band"][2] == 114.0  # only the last windows are within 5 % of the end (0.114)
    assert s["drift"][2] < 120  # the claim's reading calls the linear rise converged


def test_windows_of_a_results_file():
    ds = fake_dataset(intact_study(trials=8, seconds=9.0))
    w = alpha.windows(ds)
    assert w["t_end"].tolist() == pytest.approx([3.0, 6.0, 9.0])
    assert w["alpha"].shape == (4, 3)  # the saved trials (4 of 8) x windows
    np.testing.assert_allclose(w["alpha"], 0.03, rtol=0.01)  # 0.03 with a small ripple
    np.testing.assert_allclose(w["steady"], 0.0)  # no error, no steady alpha
    np.testing.assert_allclose(w["duty"], 0.5, atol=0.03)
    gain = ctl.ControllerParams.b_slow / (1 - ctl.ControllerParams.a_slow)
    gain += ctl.ControllerParams.b_fast / (1 - ctl.ControllerParams.a_fast)
    np.testing.assert_allclose(alpha.steady_gain(ds), gain, rtol=1e-5)  # float32 rates
    rows = alpha.at_times(w, (6.0,), ("alpha",))
    assert rows[0]["t_end"] == pytest.approx(6.0) and rows[0]["alpha_q1"] <= rows[0]["alpha"]
