"""mjx_legs.analysis.sensitivity: the sensitivity table reads its planes and axes from the
data, on a synthetic sensitivity study."""

import math

import numpy as np
import pytest

from mjx_legs.analysis.sensitivity import SENSITIVITY_OUTPUTS, sensitivity_table
from tests.helpers import fake_dataset, small_sensitivity_study


def test_sensitivity_table_reads_planes_from_the_data():
    s = small_sensitivity_study()
    ds = fake_dataset(
        s,
        seconds=s.seconds,
        gait_time=lambda t: np.where(t.b_slow > 3e-4, 2.0, np.inf),
        walk_speed_end=0.08,  # along the heading; the net speed stays 0.1
    )
    rows = sensitivity_table(ds)
    assert len(rows) == 12
    slow = [r for r in rows if r["plane"] == "slow"]
    assert all(r["axes"] == ("b_slow", "a_slow") for r in slow)
    noise = [r for r in rows if r["plane"] == "noise"]
    assert all(r["axes"] == ("noise_std",) for r in noise)
    for r in rows:  # the walking speed, and the net speed beside it
        assert (r["walk_speed"], r["net_speed"]) == pytest.approx((0.08, 0.1))
    assert [k for k, _ in SENSITIVITY_OUTPUTS if "speed" in k] == ["walk_speed", "net_speed"]
    for r in slow:
        formed = r["b_slow"] > 3e-4
        assert r["formed"] == (1.0 if formed else 0.0)
        assert r["gait_time"] == (2.0 if formed else 6.0)  # never = censored at the horizon
        if r["condition"] == "amputation":
            assert r["readapt_time"] == 1.0 and r["reformed"] == 1.0
        else:
            assert math.isnan(r["readapt_time"])
