# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # mjx_legs: analysis of stored study results
#
# This notebook reads the results files of the intact, amputation, baselines and sensitivity
# studies (`<study>-legs<n>.nc`, see `mjx_legs/study/store.py`) from the directory in the
# environment variable `MJX_LEGS_RESULTS` (default `results/quick`, what `bash run.sh`
# writes), draws the figures of the reproduction report and computes the claims table of
# the study's claims. Every figure and number comes from `mjx_legs.presentation.figures`,
# `mjx_legs.presentation.sensitivity_figures` and `mjx_legs.analysis.claims`, the same code as
# `mjx-legs report RESULTS_DIR`; a figure whose study is missing is skipped with the reason.
#
# The notebook is kept as a plain-text twin, `notebooks/analysis.py` (jupytext "percent"
# format); edit that file and regenerate the `.ipynb` with
# `jupytext --to ipynb notebooks/analysis.py` (a test checks that the two match).

# %%
import os
import pathlib

from IPython.display import Markdown, display

from mjx_legs.analysis import claims
from mjx_legs.presentation import figures, report, sensitivity_figures

# %matplotlib inline

root = pathlib.Path.cwd()
if not (root / "mjx_legs").is_dir() and (root.parent / "mjx_legs").is_dir():
    root = root.parent  # the notebook runs in notebooks/; results paths are from the repository
RESULTS = pathlib.Path(os.environ.get("MJX_LEGS_RESULTS", "results/quick"))
if not RESULTS.is_absolute():
    RESULTS = root / RESULTS
results, found = report.load(RESULTS)
print(f"results from {RESULTS}")
for note in found.notes:
    print(" ", note)

# %% [markdown]
# ## Runs
#
# Which study each file holds, on which device and code version, and how many trials.

# %%
meta = report.run_metadata(found)
keys = ["kind", "study", "robot", "trials", "groups", "seconds", "device", "wall", "git_commit"]
display(Markdown("\n".join(report.markdown_table(meta, keys)) if meta else "no results files"))

# %% [markdown]
# ## Single trials
#
# The feedback strength alpha of every leg over one trial, starting from alpha = 0 with all
# legs in phase; on the right a trial in which legs are lost at the dashed line (their
# learners freeze, so their alpha stays flat). Each leg's alpha rises until its foot-load
# prediction error settles.

# %%
fig = figures.draw("alpha", results)

# %% [markdown]
# Stance (black) and swing (white) of every leg: intact at the end of a trial, and an
# amputated trial around the amputation and at its end (disabled legs grey).

# %%
fig = figures.draw("gait-diagram", results)

# %% [markdown]
# The phase of every leg relative to the first active one. From the in-phase start the lags
# spread out until they lock into a pattern; after an amputation the remaining legs re-lock.

# %%
fig = figures.draw("relative-phase", results)

# %% [markdown]
# ## Distributions over trials
#
# Converged alpha per leg (mean over the last 3 s) across trials: intact, and for the legs that
# remain after an amputation. Claim 3 asks for a narrow range per leg when intact.

# %%
fig = figures.draw("alpha-distribution", results)

# %% [markdown]
# Walking speed over 3 s windows, the body's velocity along its own current heading (green),
# and beside it the net speed along the trial's initial heading (grey), which a robot that
# turns while it walks makes smaller: intact (last 3 s), the amputated trials just before the
# amputation, and after it (last 3 s) by the number of legs lost (dotted: the 2 cm/s walking
# threshold, which the walking speed is read against).

# %%
fig = figures.draw("speed", results)

# %% [markdown]
# How quickly a gait forms: the fraction of trials whose legs have locked into a non-trivial
# phase pattern (held for 3 s) by time t, for the adaptive learner and the baselines (fixed
# alpha, slow learner only, fast learner only, no feedback). The dotted line is 5 CPG cycles.

# %%
fig = figures.draw("gait-time", results)

# %% [markdown]
# Around the amputation, for the amputated trials with saved series (median and interquartile
# band): the remaining legs' weakest pairwise locking index and the fraction the locking rule
# counts as locked, how far their relative phases moved from the 3 s before, their alpha
# relative to before, and each trial's re-adaptation time by number of legs lost.

# %%
fig = figures.draw("readapt", results)

# %% [markdown]
# Which gait each condition ends in (nearest phase template over the last 3 s). Claim 2
# expects trot on 4 legs, bipod on 6 and metachronal waves on 8 and 20.

# %%
fig = figures.draw("gait-class", results)

# %% [markdown]
# ## Sensitivity
#
# If a sensitivity study (`sweeps/sensitivity.py`) is present: per robot and plane of the
# learner's parameters, the fraction of trials forming a gait, the gait-formed time, the
# walking speed and the net speed, converged alpha and re-adaptation after an amputation at
# each grid point.

# %%
try:
    planes = sensitivity_figures.sensitivity_figures(results)  # shown at the end of the cell
except figures.Skip as e:
    print(f"skipped sensitivity: {e}")

# %% [markdown]
# ## The study's claims
#
# Each claim is split into measurable parts; each part has a threshold, a 95 % confidence
# interval and a verdict computed by the rules printed under the table
# (`mjx_legs/analysis/claims.py`).

# %%
rows = claims.evaluate(results)
display(Markdown(claims.to_markdown(rows)))
