"""The sensitivity study's figures: per robot and plane, every output over the grid.

A plane of two varying parameters is drawn as heatmaps (rows: intact, amputation; columns:
the outputs of :data:`mjx_legs.analysis.sensitivity.SENSITIVITY_OUTPUTS`, fractions on a fixed
0..1 colour scale), a plane of one as medians with their IQR (fractions: Wilson 95 %) over the
parameter. The numbers are :func:`mjx_legs.analysis.sensitivity.sensitivity_table`'s.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from mjx_legs.analysis import sensitivity
from mjx_legs.analysis.claims import Results
from mjx_legs.presentation.figures import Skip, empty_panel, panel_grid


def _fmt_tick(v: float) -> str:
    return f"{v:.3g}"


def sensitivity_figures(results: Results) -> dict[str, plt.Figure]:
    """{name: Figure} per robot and plane: heatmaps for 2-D planes (rows: intact, amputation;
    columns: sensitivity.SENSITIVITY_OUTPUTS), median with IQR bars for 1-D planes."""
    robots = [n for n in sorted(results) if "sensitivity" in results[n]]
    if not robots:
        raise Skip("no sensitivity results (sweeps/sensitivity.py)")
    figures = {}
    for n in robots:
        rows = sensitivity.sensitivity_table(results[n]["sensitivity"])
        for plane in dict.fromkeys(r["plane"] for r in rows):
            members = [r for r in rows if r["plane"] == plane]
            axes = members[0]["axes"]
            if len(axes) >= 2:
                fig = _heatmaps(members, axes[0], axes[1], f"{n} legs, plane {plane}")
            elif len(axes) == 1:
                fig = _lines(members, axes[0], f"{n} legs, plane {plane}")
            else:
                continue
            figures[f"sensitivity-{plane}-legs{n}"] = fig
    if not figures:
        raise Skip("the sensitivity results vary no parameter of sensitivity.PARAMETERS")
    return figures


def _heatmaps(rows: list[dict], x: str, y: str, title: str) -> plt.Figure:
    conditions = [c for c in ("intact", "amputation") if any(r["condition"] == c for r in rows)]
    xs = sorted({r[x] for r in rows})
    ys = sorted({r[y] for r in rows})
    fig, axes = panel_grid(len(conditions), len(sensitivity.SENSITIVITY_OUTPUTS))
    fig.set_size_inches(3.6 * len(sensitivity.SENSITIVITY_OUTPUTS), 3.2 * len(conditions))
    for i, cond in enumerate(conditions):
        cells = {(r[x], r[y]): r for r in rows if r["condition"] == cond}
        for j, (key, label) in enumerate(sensitivity.SENSITIVITY_OUTPUTS):
            ax = axes[i, j]
            img = np.full((len(ys), len(xs)), np.nan)
            for (vx, vy), r in cells.items():
                img[ys.index(vy), xs.index(vx)] = r[key]
            if cond == "intact" and key in sensitivity.AMPUTATION_OUTPUTS:
                ax.set_visible(False)  # no amputation, nothing to measure: no empty panel
                continue
            if not np.isfinite(img).any():
                empty_panel(ax, f"{cond}: not measured")
                ax.set_title(label, fontsize="small")
                continue
            scale = {"vmin": 0.0, "vmax": 1.0} if key in sensitivity.FRACTION_OUTPUTS else {}
            im = ax.imshow(img, origin="lower", aspect="auto", cmap="viridis", **scale)
            lo, hi = im.get_clim()
            for (r_, c_), v in np.ndenumerate(img):
                if np.isfinite(v):
                    light = (v - lo) > 0.6 * (hi - lo)  # dark text on the bright end of viridis
                    ax.text(
                        c_,
                        r_,
                        f"{v:.2g}",
                        ha="center",
                        va="center",
                        fontsize=6,
                        color="k" if light else "w",
                    )
            ax.set_xticks(range(len(xs)), [_fmt_tick(v) for v in xs], fontsize="x-small")
            ax.set_yticks(range(len(ys)), [_fmt_tick(v) for v in ys], fontsize="x-small")
            ax.set_xlabel(sensitivity.PARAMETERS[x], fontsize="small")
            ax.set_ylabel(sensitivity.PARAMETERS[y], fontsize="small")
            ax.set_title(f"{cond}: {label}", fontsize="small")
            fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(title)
    return fig


def _lines(rows: list[dict], x: str, title: str) -> plt.Figure:
    fig, axes = panel_grid(1, len(sensitivity.SENSITIVITY_OUTPUTS))
    fig.set_size_inches(3.6 * len(sensitivity.SENSITIVITY_OUTPUTS), 3.2)
    for j, (key, label) in enumerate(sensitivity.SENSITIVITY_OUTPUTS):
        ax = axes[0, j]
        for cond, color in (("intact", "tab:blue"), ("amputation", "tab:orange")):
            pts = sorted(
                (r[x], r[key], r[f"{key}_lo"], r[f"{key}_hi"])
                for r in rows
                if r["condition"] == cond
            )
            pts = [p for p in pts if np.isfinite(p[1])]
            if not pts:
                continue
            v, m, lo, hi = (np.array(c) for c in zip(*pts, strict=True))
            ax.errorbar(
                v, m, yerr=[m - lo, hi - m], marker="o", ms=3, capsize=2, color=color, label=cond
            )
        values = sorted({r[x] for r in rows})
        if values[0] > 0:
            ax.set_xscale("log")
        else:  # a 0 (e.g. no noise) among log-spaced values
            ax.set_xscale("symlog", linthresh=min((v for v in values if v > 0), default=1.0))
        ax.set_xticks(values, [_fmt_tick(v) for v in values], fontsize="x-small")
        ax.minorticks_off()
        ax.set_xlabel(sensitivity.PARAMETERS[x], fontsize="small")
        ax.set_ylabel(label, fontsize="small")
        if not ax.lines:
            empty_panel(ax, "not measured")
    key = {}
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            key.setdefault(lab, h)
    if key:  # one legend for every panel, outside them
        fig.legend(list(key.values()), list(key), loc="outside upper right", fontsize="small")
    fig.suptitle(title + " (bars: IQR, fractions: 95 % Wilson)")
    return fig
