"""mjx_legs.presentation.figures: layout of the report's figures on synthetic results of a
20-legged robot (legends, colour bars, missing series)."""

import dataclasses

import matplotlib.pyplot as plt
import numpy as np

from mjx_legs.presentation import figures, plots
from tests.helpers import amputation_study, baselines_study, fake_dataset, intact_study


def twenty_legged_results(save_series: int = 4):
    def study(make, **kw):
        return dataclasses.replace(make(**kw), robots=(20,), save_series=save_series)

    return {
        20: {
            "intact": fake_dataset(study(intact_study, trials=8), 20),
            "amputation": fake_dataset(study(amputation_study, trials=8), 20),
            "baselines": fake_dataset(study(baselines_study, trials=2), 20),
        }
    }


def test_no_legend_covers_the_data_of_a_20_legged_robot():
    results = twenty_legged_results()
    for name, (fn, _) in figures.FIGURES.items():
        fig = fn(results)
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            legend = ax.get_legend()
            if legend is not None and ax.get_visible():
                assert len(legend.get_texts()) <= plots.LEGEND_MAX_LEGS, name
                box, data = legend.get_window_extent(renderer), ax.get_window_extent(renderer)
                assert not box.overlaps(data), f"{name}: a legend covers the data"
        if name in ("alpha", "relative-phase"):  # per-leg lines: a colour bar says which leg
            bars = [c for ax in fig.axes for c in ax.child_axes]
            assert bars and all(b.get_ylabel().startswith("leg") for b in bars), name
        plt.close(fig)


def test_readapt_figure_draws_the_series_or_says_they_are_missing():
    fig = figures.readapt_figure(twenty_legged_results())
    lock, pattern, alpha, strip = fig.axes[:4]
    (median,) = [ln for ln in lock.lines if ln.get_label() == "weakest pair, median"]
    y = median.get_ydata()
    assert np.nanmax(y) - np.nanmin(y) > 0.5  # the fake legs lock at 2 s: not a flat line
    assert "time since the amputation" in lock.get_xlabel()
    assert pattern.lines and alpha.lines and strip.lines
    assert "0 of 8 at 0 s" in strip.get_title()
    plt.close(fig)
    fig = figures.readapt_figure(twenty_legged_results(save_series=0))
    for ax in fig.axes[:3]:
        assert not ax.lines and "no saved time series" in ax.texts[0].get_text()
    assert fig.axes[3].lines  # the re-adaptation times need no series
    plt.close(fig)
