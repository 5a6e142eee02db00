"""The study's claims as data: every claim part, the side of a threshold it needs, and the
verdicts computed from stored study results with 95 % CIs.

Input: ``results = {n_legs: {"intact": ds, "amputation": ds, "baselines": ds}}`` — Datasets in
the format of :mod:`mjx_legs.study.store` (one per study and robot; any of them may be
missing). :data:`PARTS` is the table of claim parts: per part the claim's number and letter,
the study's phrase it reads, what is measured, the claimed side of a threshold, the unit, and
the function of :mod:`mjx_legs.analysis.measures` that measures it (which trials, which
statistic, which interval: see that module). :func:`evaluate` measures every part on every
robot and returns the claims table, a list of dicts (one per measured part and robot, and the
aggregates); :func:`to_markdown` renders it. No verdict is ever typed in: each comes from the
rule below applied to the data.

Verdict rules
-------------
Every part states a claimed side of a threshold ("<= 3.57 s", "> 0", ...):
  - "reproduced": the whole 95 % CI lies on the claimed side;
  - "partly": the point estimate is on the claimed side, the CI is not;
  - "not reproduced": the point estimate is not on the claimed side;
  - "not measured": no data for it (no results file, no trial, no saved time series).
A median time that is not reached ("never", see :mod:`mjx_legs.analysis.measures`) passes no
upper bound, and a CI reaching "never" is at most "partly", even when fewer seconds were left
to observe than the bound (short trials).
Parts of a claim (1a, 1b, ...) combine per robot: "reproduced" if every part is measured and
reproduced, "not measured" if none is measured, "not reproduced" if no measured part is at
least partly reproduced, else "partly". Parts with the same letter and a digit (5c1, 5c2) are
alternative readings of one phrase ("unstable"): the best of them counts as that letter. A
claim's overall verdict combines its robots by the same rule (robots without data are left
out, and listed in the row).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import xarray as xr

from mjx_legs.analysis import measures, stats, summary
from mjx_legs.analysis.measures import Measurement

# --- Thresholds (each is a reading of a phrase of one of the study's claims) ------------------

CPG_HZ = 1.4  # docs/model.md §1: the study walks at 1.4 Hz
# Claim 1 "within a few walking steps": 5 CPG cycles at 1.4 Hz = 3.57 s from the in-phase
# start to the onset of the locked stretch (metrics.gait_formed_time's time).
FEW_STEPS_CYCLES = 5
FEW_STEPS_S = FEW_STEPS_CYCLES / CPG_HZ
# Claims 1, 4, 6 "forms"/"most": a majority of the trials, more than half.
MAJORITY = 0.5
# Claim 2: a robot's gait "resembles" the animal gait if more than half of its intact trials end
# (last 3 s) classified as that gait (gaits.classify_gait, nearest phase template).
EXPECTED_GAIT_FRACTION = 0.5
# Claim 3 "narrow range": the coefficient of variation (std / mean) across intact trials of a
# leg's converged alpha is below 0.25, for every leg (a quarter of the mean: alpha stays within
# about +-50 % of its mean in 95 % of the trials).
ALPHA_CV_MAX = 0.25
# Claim 3 "converges": alpha's mean over the last 3 s differs from its mean over the 3 s before
# by less than 10 % (median over legs and saved trials). The slow learner's time constant is
# 4.6 s, so a still-rising alpha moves far more than this between two such windows.
ALPHA_DRIFT_MAX = 0.1
# Claim 4 "within seconds": median re-adaptation time (onset of the new locked stretch after the
# amputation) below 5 s, i.e. 7 CPG cycles, a third of the 15 s left after the amputation.
READAPT_MAX_S = 5.0
# Claims 4, 5: "walks forward" as in the summary table: not fell, not diverged, walking speed
# (along the body's heading) over the last 3 s above 2 cm/s (summary.WALKING_MIN_SPEED).
WALKING_MIN_SPEED = summary.WALKING_MIN_SPEED
# Claim 5 "fast-only is unstable", two readings (the better one counts, see the module docstring):
#  c1: alpha fluctuates more: the within-trial coefficient of variation of alpha over the last
#      3 s (median over legs) is higher for fast-only than for adaptive (ratio of medians > 1);
#  c2: the gait holds less often: a smaller fraction of trials is locked over the last 3 s
#      (every pair's locking strength >= metrics.LOCK_THRESHOLD and some pair further than
#      metrics.MIN_SPREAD from in phase: gait_formed_time's rule on the final window).
# Claim 6 "the legs stay in phase": at least 90 % of the no-feedback trials end classified
# "in_phase" (a stricter bar than a majority: the claim is about every trial without feedback).
IN_PHASE_FRACTION = 0.9

VERDICTS = ("reproduced", "partly", "not reproduced", "not measured")
REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_MEASURED = VERDICTS

STATEMENTS = {
    1: "From the in-phase start, each robot forms a stable gait within a few walking steps.",
    2: "The gaits resemble animal gaits: trot (4), bipod (6), metachronal waves (8, 20).",
    3: "alpha converges per leg to a narrow range when intact.",
    4: "After amputation, alpha of the remaining legs rises, stance phases lengthen, and a new "
    "gait emerges within seconds; most amputation patterns still walk forward, more slowly.",
    5: "Adaptive alpha forms gaits faster than the fixed-alpha baseline; slow-only converges "
    "slowly, fast-only is unstable.",
    6: "With no feedback (alpha = 0), the legs stay in phase: there is no coordination without "
    "feedback.",
}

# --- The claim parts --------------------------------------------------------------------------

Results = Mapping[int, Mapping[str, xr.Dataset]]


@dataclasses.dataclass(frozen=True)
class Part:
    """One part of a claim: what is measured, and on which side of a threshold the claim needs
    it.

    claim, letter: 4, "c" is part 4c (letter "" for a claim of one part; a digit after the letter,
    5c1 and 5c2, marks alternative readings of one phrase). phrase: the study's words the part
    reads. measure: what is measured, the table's description ("{gaits}": the robot's expected
    gaits, :func:`mjx_legs.analysis.measures.expected_gaits`). side, threshold: the claim holds
    if the value is ``side threshold``. unit: how values print ("%", "s", "m/s", "%+": a
    relative change, "+": a signed number, "x": a ratio, "": a plain number). measured_by: the
    measuring function, ``(n_legs, results of one robot) -> Measurement``. note: said of every
    measured value (with the measurement's own note).
    """

    claim: int
    letter: str
    phrase: str
    measure: str
    side: str
    threshold: float
    unit: str
    measured_by: Callable[[int, Mapping[str, xr.Dataset]], Measurement]
    note: str = ""


# fmt: off
PARTS = (
    Part(1, "a", "forms a stable gait",
         "fraction of intact trials forming a gait",
         ">", MAJORITY, "%", measures.gait_formed),
    Part(1, "b", "within a few walking steps",
         "median gait-formed time (never = censored at the horizon)",
         "<=", FEW_STEPS_S, "s", measures.gait_formed_time,
         note=f"{FEW_STEPS_CYCLES} CPG cycles at {CPG_HZ} Hz"),
    Part(2, "", "the gaits resemble animal gaits",
         "fraction of intact trials ending in {gaits}",
         ">", EXPECTED_GAIT_FRACTION, "%", measures.expected_gait),
    Part(3, "a", "to a narrow range",
         "largest per-leg CV of converged alpha across trials",
         "<", ALPHA_CV_MAX, "", measures.alpha_spread),
    Part(3, "b", "alpha converges",
         "median relative drift of alpha between the last two 3 s windows",
         "<", ALPHA_DRIFT_MAX, "", measures.alpha_settled),
    Part(4, "a", "alpha of the remaining legs rises",
         "median relative change of remaining legs' alpha (end / before - 1) minus intact "
         "legs' over the same windows",
         ">", 0.0, "%+", measures.remaining_alpha_change),
    Part(4, "b", "stance phases lengthen",
         "median change of remaining legs' duty factor (end - before)",
         ">", 0.0, "+", measures.remaining_duty_change),
    Part(4, "c", "a new gait emerges within seconds",
         "median re-adaptation time (never = censored at the time left)",
         "<=", READAPT_MAX_S, "s", measures.readapt_time),
    Part(4, "d", "most amputation patterns still walk forward",
         f"fraction of amputated trials walking forward (walking speed > {WALKING_MIN_SPEED} m/s)",
         ">", MAJORITY, "%", measures.walking_after_amputation),
    Part(4, "e", "more slowly",
         "median walking speed, amputated (last 3 s) minus intact",
         "<", 0.0, "m/s", measures.speed_change),
    Part(5, "a", "adaptive alpha forms gaits faster than the fixed-alpha baseline",
         "median gait-formed time, adaptive minus fixed",
         "<", 0.0, "s", measures.adaptive_minus_fixed,
         note="never = censored at the horizon"),
    Part(5, "b", "slow-only converges slowly",
         "median gait-formed time, slow-only minus adaptive",
         ">", 0.0, "s", measures.slow_minus_adaptive,
         note="never = censored at the horizon"),
    Part(5, "c1", "fast-only is unstable (alpha fluctuates more)",
         "alpha fluctuation (CV over the last 3 s), fast-only / adaptive",
         ">", 1.0, "x", measures.fluctuation_ratio),
    Part(5, "c2", "fast-only is unstable (the gait holds less often)",
         "fraction locked over the last 3 s, fast-only minus adaptive",
         "<", 0.0, "+", measures.locked_difference),
    Part(6, "", "the legs stay in phase",
         "fraction of no-feedback trials ending in_phase",
         ">=", IN_PHASE_FRACTION, "%", measures.in_phase),
)
# fmt: on


# --- The verdict rule -------------------------------------------------------------------------


def verdict(value: float, lo: float, hi: float, side: str, threshold: float) -> str:
    """The part rule of the module docstring: is the value (and its CI) on the claimed side?"""
    if not np.isfinite(value):
        return NOT_MEASURED
    ok = {
        "<": lambda x: x < threshold,
        "<=": lambda x: x <= threshold,
        ">": lambda x: x > threshold,
        ">=": lambda x: x >= threshold,
    }[side]
    if not ok(value):
        return NOT_REPRODUCED
    # the far end of the CI from the threshold's side is the one that must pass
    worst = hi if side in ("<", "<=") else lo
    return REPRODUCED if np.isfinite(worst) and ok(worst) else PARTLY


def combine(verdicts: Sequence[str]) -> str:
    """Parts (or robots) -> one verdict, by the rule of the module docstring."""
    measured = [v for v in verdicts if v != NOT_MEASURED]
    if not measured:
        return NOT_MEASURED
    if len(measured) == len(verdicts) and all(v == REPRODUCED for v in measured):
        return REPRODUCED
    if all(v == NOT_REPRODUCED for v in measured):
        return NOT_REPRODUCED
    return PARTLY


def best(verdicts: Sequence[str]) -> str:
    """Alternative readings of one phrase: the most favourable verdict counts."""
    order = (REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_MEASURED)
    return min(verdicts, key=order.index) if verdicts else NOT_MEASURED


# --- Rows -------------------------------------------------------------------------------------


def _fmt(value: float, unit: str) -> str:
    if not np.isfinite(value):
        return "–"
    if unit == "%":
        return f"{100 * value:.0f} %"
    if unit == "s":
        return f"{value:.2f} s"
    if unit == "m/s":
        return f"{value:+.3f} m/s"
    if unit == "%+":
        return f"{100 * value:+.1f} %"
    if unit == "x":
        return f"{value:.2f}x"
    return f"{value:+.3f}" if unit == "+" else f"{value:.3f}"


def _row(part: Part, robot, m: Measurement) -> dict:
    """The row of one measured part on one robot: the value, its CI, the rule and the verdict."""
    side = part.side if m.measured else ""  # nothing measured: no rule to apply
    value, (lo, hi), n, unit, never_at = m.value, m.ci, m.n, part.unit, m.never_at
    v = verdict(value, lo, hi, side, part.threshold) if side else NOT_MEASURED
    if never_at is not None and side in ("<", "<=") and v != NOT_MEASURED:
        # A censored time ("never") passes no upper bound, even one above the time left.
        if value >= never_at - 1e-6:
            v = NOT_REPRODUCED
        elif hi >= never_at - 1e-6 and v == REPRODUCED:
            v = PARTLY
    if n == 0:
        v = NOT_MEASURED

    def show(x):
        if never_at is not None and np.isfinite(x) and x >= never_at - 1e-6:
            return "never"
        return _fmt(x, unit)

    text = show(value)
    if np.isfinite(lo) and np.isfinite(hi):
        text += f" [{show(lo)}, {show(hi)}]"
    measure = m.measure or part.measure.format(gaits=" or ".join(measures.expected_gaits(robot)))
    notes = (part.note, m.note) if m.measured else (m.note,)
    return {
        "claim": part.claim,
        "part": part.letter,
        "robot": robot,
        "measure": measure,
        "value": float(value),
        "ci_low": float(lo),
        "ci_high": float(hi),
        "n": int(n),
        "rule": f"{side} {_fmt(part.threshold, unit)}" if side else "",
        "verdict": v,
        "text": text if n else "–",
        "source": m.source,
        "note": "; ".join(x for x in notes if x),
    }


# --- Evaluation -------------------------------------------------------------------------------


def _letter(part: str) -> str:
    return part.rstrip("0123456789")


def parts_of(claim: int) -> tuple[Part, ...]:
    """The parts of claim number ``claim``, in table order."""
    return tuple(p for p in PARTS if p.claim == claim)


def evaluate(results: Results) -> list[dict]:
    """Every claim on every robot of ``results``: part rows, then the per-robot and overall
    aggregate rows (``part`` = "" for a claim without parts; ``kind`` says which row is what:
    "part", "robot", "claim")."""
    parts = []
    for number in STATEMENTS:
        for n in sorted(results):
            for p in parts_of(number):
                row = _row(p, n, p.measured_by(n, results[n]))
                row["kind"] = "part"
                parts.append(row)
    return aggregate(parts)


def aggregate(part_rows: list[dict]) -> list[dict]:
    """The claims table of its part rows: per claim, each robot's part rows, that robot's
    aggregate row (claims of several parts), then the claim's overall row (the verdict rules
    of the module docstring)."""
    robots = sorted({r["robot"] for r in part_rows})
    rows = []
    for number in STATEMENTS:
        per_robot = {}
        for n in robots:
            parts = [r for r in part_rows if r["claim"] == number and r["robot"] == n]
            if not parts:
                continue
            rows += parts
            by_letter = {}
            for p in parts:
                by_letter.setdefault(_letter(p["part"]), []).append(p["verdict"])
            per_robot[n] = combine([best(v) for v in by_letter.values()])
            if len(parts) > 1:
                rows.append(_aggregate(number, n, per_robot[n], "robot"))
        measured = [n for n in per_robot if per_robot[n] != NOT_MEASURED]
        overall = combine(list(per_robot.values())) if per_robot else NOT_MEASURED
        if measured:
            overall = combine([per_robot[n] for n in measured])
        row = _aggregate(number, "all", overall, "claim")
        row["note"] = "robots measured: " + (", ".join(map(str, measured)) or "none")
        rows.append(row)
    return rows


def update(previous: list[dict], new: list[dict], parts: Sequence[tuple[int, str]]) -> list[dict]:
    """``previous`` claims table with the part rows ``parts`` ((claim, letter) pairs) taken
    from ``new`` on every robot ``new`` measured them on, and the aggregates recomputed: a
    table where only the measures that changed are measured again. Each row keeps its
    ``source`` (which results it read)."""
    take = {
        (r["claim"], r["part"], r["robot"]): r
        for r in new
        if r["kind"] == "part" and (r["claim"], r["part"]) in set(parts)
        and r["verdict"] != NOT_MEASURED
    }  # fmt: skip
    old = [r for r in previous if r["kind"] == "part"]
    keys = {(r["claim"], r["part"], r["robot"]) for r in old}
    merged = [take.get((r["claim"], r["part"], r["robot"]), r) for r in old]
    merged += [r for k, r in take.items() if k not in keys]
    order = {(p.claim, p.letter): i for i, p in enumerate(PARTS)}
    merged.sort(key=lambda r: (r["claim"], r["robot"], order.get((r["claim"], r["part"]), 99)))
    return aggregate(merged)


def _aggregate(claim: int, robot, v: str, kind: str) -> dict:
    return {
        "claim": claim,
        "part": "",
        "robot": robot,
        "measure": STATEMENTS[claim] if kind == "claim" else "all parts",
        "value": math.nan,
        "ci_low": math.nan,
        "ci_high": math.nan,
        "n": 0,
        "rule": "",
        "verdict": v,
        "text": "",
        "source": "",
        "note": "",
        "kind": kind,
    }


def verdicts(rows: list[dict]) -> dict[int, str]:
    """{claim number: overall verdict} of an evaluated table."""
    return {r["claim"]: r["verdict"] for r in rows if r["kind"] == "claim"}


def _cell(text) -> str:
    return str(text).replace("|", "\\|")


def to_markdown(rows: list[dict]) -> str:
    """The claims table as Markdown: overall verdicts, then every measured part."""
    out = [
        "# The study's claims",
        "",
        "| claim | statement | verdict | robots measured |",
        "| --- | --- | --- | --- |",
    ]
    for r in rows:
        if r["kind"] == "claim":
            measured = r["note"].removeprefix("robots measured: ")
            out.append(
                f"| {r['claim']} | {_cell(r['measure'])} | **{r['verdict']}** | {measured} |"
            )
    out += [
        "",
        "## Measurements",
        "",
        "| claim | robot | measurement | value [95 % CI] | reproduced if | n | verdict | notes |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        if r["kind"] == "part":
            notes = "; ".join(x for x in (r["source"], r["note"]) if x)
            out.append(
                f"| {r['claim']}{r['part']} | {r['robot']} | {_cell(r['measure'])} | "
                f"{_cell(r['text'])} | {_cell(r['rule'])} | {r['n']} | {r['verdict']} | "
                f"{_cell(notes)} |"
            )
        elif r["kind"] == "robot":
            out.append(f"| {r['claim']} | {r['robot']} | *all parts* | | | | *{r['verdict']}* | |")
    out += ["", RULES_MARKDOWN]
    return "\n".join(out) + "\n"


RULES_MARKDOWN = f"""## How the verdicts are computed

- Each part states a claimed side of a threshold (column "reproduced if"). **reproduced**: the
  whole 95 % CI is on that side; **partly**: the estimate is, the CI is not; **not reproduced**:
  the estimate is not; **not measured**: no data.
- A claim's parts combine per robot (reproduced only if every part is measured and reproduced;
  not reproduced if no part is at least partly; else partly); parts 5c1/5c2 are alternative
  readings of "unstable", the better one counts. Robots combine by the same rule.
- CIs: Wilson score for fractions; BCa bootstrap ({stats.N_RESAMPLES} resamples, seed
  {stats.SEED}; percentile where BCa is undefined) for medians, their differences and ratios,
  and coefficients of variation. Median gait-formed and re-adaptation times: Kaplan-Meier,
  a trial without a gait right-censored at the time left to observe it; "never" = the median
  is not reached.
- Thresholds: a few walking steps = {FEW_STEPS_CYCLES} cycles at {CPG_HZ} Hz = {FEW_STEPS_S:.2f} s;
  a gait forms / most walk = more than {MAJORITY:.0%} of the trials; animal gait = more than
  {EXPECTED_GAIT_FRACTION:.0%} of intact trials in the expected class; narrow range = per-leg
  CV of converged alpha < {ALPHA_CV_MAX}; converged = drift between the last two
  {measures.DRIFT_WINDOW_S:g} s windows < {ALPHA_DRIFT_MAX:.0%}; within seconds = re-adaptation
  < {READAPT_MAX_S:g} s; walking = walking speed over the last 3 s > {WALKING_MIN_SPEED} m/s, not
  fallen;
  unstable = alpha fluctuation ratio > 1 or fewer trials locked at the end; in phase = at least
  {IN_PHASE_FRACTION:.0%} of no-feedback trials classified in_phase.
- Walking speed: the body's velocity along its own current heading (the root segment's +x
  axis), averaged over the window: the study's "average walking speed once the robots had
  moved forward". A robot that turns while it walks still walks (its net speed along the
  initial heading, the summary tables' "net speed", is smaller).
- Trials that fell or diverged count as no gait, not walking, not locked, and are left out of
  alpha, duty-factor and speed statistics. Definitions: mjx_legs/analysis/claims.py,
  mjx_legs/analysis/measures.py, mjx_legs/core/metrics.py, mjx_legs/core/gaits.py.
"""
