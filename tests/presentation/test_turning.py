"""mjx_legs.presentation.turning: the turning figures from synthetic results."""

import numpy as np

from mjx_legs.analysis import fidelity
from mjx_legs.analysis import turning as analysis
from mjx_legs.presentation import turning
from tests.helpers import fake_dataset, intact_study


def test_turning_figures(tmp_path):
    study = intact_study(trials=8, seconds=10.0)

    def circle(t):  # (trial, 11): a full circle over the track, left and right in turn
        return np.linspace(0, 2 * np.pi, 11)[None, :] * np.where(t.trial % 2, 1, -1)[:, None]

    ds = fake_dataset(study, heading_track=circle, heading_change=lambda t: circle(t)[:, -1])
    for name, out in (
        ("heading", turning.heading_figure({4: ds}, tmp_path / "heading.png")),
        ("paths", turning.paths_figure({4: ds}, tmp_path / "paths.png")),
    ):
        assert out.stat().st_size > 1000, name
    rng = np.random.default_rng(0)
    windows = [
        {"t_end": np.arange(1, 5) * 3.0, "turn": rng.normal(size=4)}
        | {m: rng.normal(size=4) for m in analysis.MEASURES}
        for _ in range(3)
    ]
    out = turning.mechanism_figure({4: windows}, tmp_path / "m.png", analysis.MEASURES)
    assert out.stat().st_size > 1000
    rows = [fidelity.cell_row(ds, "intact")]
    assert rows[0]["keeps_heading"] == 0.0  # every trial turns a full circle, either way
    assert rows[0]["heading_abs_median"] == 360.0
    assert turning.ablation_figure(rows, tmp_path / "a.png").stat().st_size > 1000
