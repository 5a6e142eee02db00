"""mjx_legs.analysis.fidelity (and its figures): the ablation table reads the walking speed,
shows the net speed and the turn rate beside it, and notes a file of an older version."""

import re

import numpy as np
import pytest

from mjx_legs.analysis import fidelity
from mjx_legs.presentation import fidelity as fidelity_figures
from mjx_legs.study import spec as st
from mjx_legs.study import store
from tests.helpers import fake_dataset, older_file


def ablation_file(tmp_path, older=False):
    """Two cells on 4 legs: "lab" walks straight at 0.1 m/s; "as_written" circles at 20 deg/s,
    two trials to the left and two to the right (80 deg over the 4 s), walking 0.08 m/s along
    its heading (one of its trials backward) and going nowhere along the initial one."""
    study = st.Study(
        name="fidelity", robots=(4,), seconds=4.0, save_series=1,
        groups=(st.Group(name="as_written", trials=4), st.Group(name="lab", trials=4)),
    )  # fmt: skip
    circling = lambda t: t.group == "as_written"  # noqa: E731
    ds = fake_dataset(
        study,
        walk_speed_end=lambda t: np.where(circling(t), [0.08, 0.08, 0.08, -0.08, 0, 0, 0, 0], 0.1),
        speed_end=lambda t: np.where(circling(t), 0.0, 0.1),
        turn_rate_end=lambda t: np.where(circling(t), [20.0, -20.0, 20.0, -20.0, 0, 0, 0, 0], 0),
        heading_change=lambda t: np.where(circling(t), np.radians([80, -80, 80, -80] * 2), 0),
    )
    path = tmp_path / "fidelity-legs4.nc"
    return store.write_dataset(older_file(ds) if older else ds, path)


def test_table_reads_the_walking_speed(tmp_path):
    path = ablation_file(tmp_path)
    rows = {r["cell"]: r for r in fidelity.table([path])}
    circle, lab = rows["as_written"], rows["lab"]
    assert circle["walk_speed_mean"] == pytest.approx(0.04) and circle["forward"] == 0.75
    # left and right turners do not cancel: |turn rate| and the heading change's magnitude
    assert circle["net_speed_mean"] == 0.0 and circle["turn_abs_mean"] == 20.0
    assert circle["heading_abs_median"] == pytest.approx(80.0) and circle["keeps_heading"] == 0
    assert lab["keeps_heading"] == 1.0 and lab["heading_abs_median"] == 0.0
    assert lab["walk_speed_mean"] == pytest.approx(0.1) and lab["forward"] == 1.0
    assert lab["turn_abs_sd"] == 0.0 and not lab["note"]
    md = fidelity.markdown(list(rows.values()))
    header = md.splitlines()[0]
    assert "walking speed m/s | forward | net speed m/s | \\|turn\\| °/s" in header
    cells = [len(re.split(r"(?<!\\)\|", line)) for line in md.splitlines()]
    assert len(set(cells)) == 1, cells  # header, rule and rows: the same columns
    assert "| +0.040 ± 0.069 | 75% | +0.000 ± 0.000 | 20.0 ± 0.0 | 80° | 0% |" in md
    assert "older" not in md
    out = fidelity_figures.figure(list(rows.values()), tmp_path / "fidelity.png")
    assert out.stat().st_size > 1000
    diagrams = fidelity_figures.diagram_figure([path], tmp_path / "diagrams.png")
    assert diagrams.stat().st_size > 1000


def test_table_of_an_older_file_reads_the_net_speed_with_a_note(tmp_path):
    path = ablation_file(tmp_path, older=True)
    with pytest.warns(store.OlderFileWarning, match="older version"):
        rows = {r["cell"]: r for r in fidelity.table([path])}
    circle = rows["as_written"]
    assert circle["walk_speed_mean"] == 0.0 and circle["forward"] == 0.0  # the net speed
    assert np.isnan(circle["turn_abs_mean"]) and "reads speed_*" in circle["note"]
    md = fidelity.markdown(list(rows.values()))
    assert "| +0.000 ± 0.000\\* | 0% | +0.000 ± 0.000 | – |" in md
    assert md.rstrip().splitlines()[-1].startswith("\\* fidelity: a results file of an older")
