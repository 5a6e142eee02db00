"""mjx_legs.analysis.claims: the verdict rules, and each claim on synthetic results in the store
format with known answers: every trial locking at 2 s must reproduce claim 1, none locking must
not, and so on."""

import json
import math

import numpy as np
import pytest

from mjx_legs.analysis import claims
from tests.helpers import (
    CLASS,
    amputation_study,
    baselines_study,
    by_mode,
    fake_dataset,
    intact_study,
    older_file,
    part,
)

# --- Statistics and rules ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "value, lo, hi, side, thr, expected",
    [
        (2.0, 1.5, 2.5, "<=", 3.0, "reproduced"),
        (2.0, 1.5, 3.5, "<=", 3.0, "partly"),
        (4.0, 3.5, 4.5, "<=", 3.0, "not reproduced"),
        (0.6, 0.55, 0.7, ">", 0.5, "reproduced"),
        (0.6, 0.4, 0.7, ">", 0.5, "partly"),
        (0.5, 0.4, 0.6, ">", 0.5, "not reproduced"),
        (math.nan, math.nan, math.nan, ">", 0.5, "not measured"),
    ],
)
def test_verdict_rule(value, lo, hi, side, thr, expected):
    assert claims.verdict(value, lo, hi, side, thr) == expected


def test_combining_parts_and_readings():
    R, P, N, M = claims.VERDICTS
    assert claims.combine([R, R]) == R
    assert claims.combine([R, M]) == P  # an unmeasured part keeps a claim from full credit
    assert claims.combine([N, N, M]) == N
    assert claims.combine([R, N]) == P
    assert claims.combine([M, M]) == M and claims.combine([]) == M
    assert claims.best([N, P]) == P and claims.best([M, R]) == R


# --- Claims on synthetic results ----------------------------------------------------------------


def test_claim1_every_trial_locking_at_2s_is_reproduced():
    rows = claims.evaluate({4: {"intact": fake_dataset(intact_study())}})
    assert part(rows, 1, "a")["verdict"] == "reproduced"
    assert part(rows, 1, "b")["value"] == 2.0 and part(rows, 1, "b")["verdict"] == "reproduced"
    assert claims.verdicts(rows)[1] == "reproduced"


def test_claim1_nothing_locking_is_not_reproduced():
    ds = fake_dataset(intact_study(), gait_time=np.inf)
    rows = claims.evaluate({4: {"intact": ds}})
    assert part(rows, 1, "a")["value"] == 0.0
    assert part(rows, 1, "b")["value"] == 10.0 and part(rows, 1, "b")["text"].startswith("never")
    assert claims.verdicts(rows)[1] == "not reproduced"


def test_claim1_late_gaits_are_partly_and_failed_trials_never_form():
    late = fake_dataset(intact_study(), gait_time=6.0)
    assert claims.verdicts(claims.evaluate({4: {"intact": late}}))[1] == "partly"
    fell = fake_dataset(intact_study(), fell=np.arange(40) < 30)  # gait_time 2 s, but fell
    assert part(claims.evaluate({4: {"intact": fell}}), 1, "a")["value"] == 0.25


def test_missing_results_are_not_measured():
    for results in ({}, {4: {}}):
        rows = claims.evaluate(results)
        assert set(claims.verdicts(rows).values()) == {"not measured"}
        assert set(claims.verdicts(rows)) == {1, 2, 3, 4, 5, 6}
    rows = claims.evaluate({4: {"intact": fake_dataset(intact_study())}})
    v = claims.verdicts(rows)
    assert v[4] == v[5] == v[6] == "not measured" and v[1] != "not measured"


@pytest.mark.parametrize(
    "n_legs, cls, expected",
    [
        (4, "trot", "reproduced"),
        (4, "in_phase", "not reproduced"),
        (6, "bipod", "reproduced"),
        (6, "tripod", "not reproduced"),
        (8, "wave_forward", "reproduced"),
        (8, "wave_backward", "reproduced"),
        (8, "side_waves_forward", "reproduced"),
        (20, "side_waves_backward", "reproduced"),
        (20, "in_phase", "not reproduced"),
        (8, "none", "not reproduced"),
    ],
)
def test_claim2_expected_gait_per_robot(n_legs, cls, expected):
    ds = fake_dataset(intact_study(robots=(n_legs,)), n_legs, gait_class_end=CLASS[cls])
    rows = claims.evaluate({n_legs: {"intact": ds}})
    assert part(rows, 2, "", n_legs)["verdict"] == expected


def test_claim3_narrow_and_wide_alpha():
    ds = fake_dataset(intact_study())
    rows = claims.evaluate({4: {"intact": ds}})
    assert part(rows, 3, "a")["value"] < 0.05 and part(rows, 3, "a")["verdict"] == "reproduced"
    assert part(rows, 3, "b")["verdict"] == "reproduced"  # the series' alpha does not drift
    rng = np.random.default_rng(0)
    wide = fake_dataset(intact_study(), alpha_end=rng.uniform(0.005, 0.1, (40, 4)))
    assert part(claims.evaluate({4: {"intact": wide}}), 3, "a")["verdict"] == "not reproduced"


def test_claim3_drift_needs_two_windows_of_series():
    short = fake_dataset(intact_study(seconds=4.0))
    row = part(claims.evaluate({4: {"intact": short}}), 3, "b")
    assert row["verdict"] == "not measured" and "series" in row["note"]


def test_claim4_known_answers():
    up = fake_dataset(
        amputation_study(),
        alpha_end=lambda t: np.full((len(t), 4), 0.04),
        duty_end=lambda t: np.full((len(t), 4), 0.6),
        walk_speed_end=0.05,
        alpha_pre=lambda t: np.full((len(t), 4), 0.03),
    )
    intact = fake_dataset(intact_study())
    rows = claims.evaluate({4: {"intact": intact, "amputation": up}})
    for p in "abcde":
        assert part(rows, 4, p)["verdict"] == "reproduced", p
    # +1/3 on the remaining legs against about 0 on intact legs over the same windows
    assert part(rows, 4, "a")["value"] == pytest.approx(1 / 3, abs=0.02)
    assert claims.verdicts(rows)[4] == "reproduced"
    down = fake_dataset(
        amputation_study(),
        alpha_end=lambda t: np.full((len(t), 4), 0.02),
        alpha_pre=lambda t: np.full((len(t), 4), 0.03),
        duty_end=lambda t: np.full((len(t), 4), 0.4),
        readapt_time=lambda t: np.full(len(t), np.inf),
        walk_speed_end=-0.05,
    )
    rows = claims.evaluate({4: {"intact": intact, "amputation": down}})
    assert part(rows, 4, "c")["text"].startswith("never")
    for p in "abcd":  # never re-adapting passes no threshold, even one at the time left
        assert part(rows, 4, p)["verdict"] == "not reproduced", p
    assert part(rows, 4, "e")["verdict"] == "reproduced"  # slower indeed (backwards)
    assert claims.verdicts(rows)[4] == "partly"


def test_claim4_only_remaining_legs_count():
    # disabled legs' alpha collapses, the remaining legs' alpha rises: the claim sees a rise
    def alpha_end(t):
        return np.where(t.disabled, 0.0, 0.05)

    ds = fake_dataset(amputation_study(), alpha_end=alpha_end, alpha_pre=np.full((40, 4), 0.03))
    intact = fake_dataset(intact_study())
    rows = claims.evaluate({4: {"amputation": ds, "intact": intact}})
    assert part(rows, 4, "a")["verdict"] == "reproduced"
    # without an intact study, "more slowly" pairs each trial with its walking speed before
    row = part(claims.evaluate({4: {"amputation": ds}}), 4, "e")
    assert "paired" in row["measure"] and row["verdict"] == "not reproduced"  # equal speeds


def test_claim4a_compares_with_intact_legs_over_the_same_windows():
    # alpha still converging: intact legs rise by a third between the amputated trials' windows
    # too, so the remaining legs' third is no rise of their own
    rising = dict(alpha_cut=np.full((40, 4), 0.03), alpha_end=np.full((40, 4), 0.04))
    intact = fake_dataset(intact_study(), **rising)
    up = fake_dataset(
        amputation_study(), alpha_pre=np.full((40, 4), 0.03), alpha_end=np.full((40, 4), 0.04)
    )
    row = part(claims.evaluate({4: {"intact": intact, "amputation": up}}), 4, "a")
    assert row["value"] == pytest.approx(0.0, abs=1e-6) and row["verdict"] == "not reproduced"
    assert "intact legs +33.3%" in row["note"]
    # without intact results at the same windows there is nothing to compare with
    row = part(claims.evaluate({4: {"amputation": up}}), 4, "a")
    assert row["verdict"] == "not measured" and "same windows" in row["note"]
    older = intact.drop_vars("alpha_cut")
    row = part(claims.evaluate({4: {"intact": older, "amputation": up}}), 4, "a")
    assert row["verdict"] == "not measured" and "no alpha_cut" in row["note"]


def test_claim4_reads_the_walking_speed_along_the_heading():
    # circling robots: walking at 0.08 m/s along their heading, going nowhere along the initial
    # one; they walk forward, more slowly than the intact trials' 0.1 m/s
    circling = dict(walk_speed_end=0.08, speed_end=0.0, turn_rate_end=30.0)
    ds = fake_dataset(amputation_study(), **circling)
    rows = claims.evaluate({4: {"intact": fake_dataset(intact_study()), "amputation": ds}})
    assert part(rows, 4, "d")["value"] == 1.0 and part(rows, 4, "d")["verdict"] == "reproduced"
    assert part(rows, 4, "e")["value"] == pytest.approx(-0.02)
    assert "walking speed" in part(rows, 4, "d")["measure"]
    # walking backward along the heading is not walking forward, whatever the net speed
    backward = fake_dataset(amputation_study(), walk_speed_end=-0.05, speed_end=0.05)
    row = part(claims.evaluate({4: {"amputation": backward}}), 4, "d")
    assert row["value"] == 0.0 and row["verdict"] == "not reproduced"


def test_claims_of_an_older_file_read_the_net_speed_with_a_note():
    # a file without walk_speed: its net speed stands in, and the rows say so
    ds = older_file(fake_dataset(amputation_study(), walk_speed_end=-0.05, speed_end=0.05))
    intact = older_file(fake_dataset(intact_study()))
    rows = claims.evaluate({4: {"intact": intact, "amputation": ds}})
    d, e = part(rows, 4, "d"), part(rows, 4, "e")
    assert d["value"] == 1.0 and e["value"] == pytest.approx(-0.05)  # speed_end 0.05 vs 0.1
    for row in (d, e):
        assert "older version" in row["note"] and "reads speed_*" in row["note"], row["note"]
    paired = part(claims.evaluate({4: {"amputation": ds}}), 4, "e")
    assert "paired" in paired["measure"] and "older version" in paired["note"]
    current = claims.evaluate({4: {"amputation": fake_dataset(amputation_study())}})
    assert "older" not in part(current, 4, "d")["note"]


def test_claim5_and_6_known_answers():
    times = {"adaptive": 3.0, "fixed": 6.0, "slow_only": 8.0, "fast_only": np.inf, "none": np.inf}
    classes = {"none": CLASS["in_phase"], "fast_only": CLASS["none"]}
    ds = fake_dataset(
        baselines_study(),
        gait_time=lambda t: by_mode(t, times, 3.0),
        gait_class_end=lambda t: by_mode(t, classes, CLASS["trot"]).astype(int),
        rel_strength_end=lambda t: (
            by_mode(t, {"fast_only": 0.5}, 0.95)[:, None, None] * np.ones((1, 4, 4))
        ),
    )
    rows = claims.evaluate({4: {"baselines": ds}})
    assert part(rows, 5, "a")["value"] == -3.0 and part(rows, 5, "a")["verdict"] == "reproduced"
    assert part(rows, 5, "b")["verdict"] == "reproduced"
    assert part(rows, 5, "c2")["value"] == -1.0 and part(rows, 5, "c2")["verdict"] == "reproduced"
    # identical alpha series in every group: the fluctuation reading fails, the lock one counts
    assert part(rows, 5, "c1")["verdict"] == "not reproduced"
    assert claims.verdicts(rows)[5] == "reproduced"
    assert part(rows, 6, "")["value"] == 1.0 and claims.verdicts(rows)[6] == "reproduced"

    reversed_ = fake_dataset(baselines_study(), gait_time=lambda t: by_mode(t, {"fixed": 1.0}, 3.0))
    rows = claims.evaluate({4: {"baselines": reversed_}})
    assert part(rows, 5, "a")["verdict"] == "not reproduced"
    assert part(rows, 5, "b")["verdict"] == "not reproduced"  # slow-only as fast as adaptive
    assert claims.verdicts(rows)[6] == "not reproduced"  # no-feedback trials "trot"


def test_intact_claims_fall_back_on_the_baselines_adaptive_group():
    ds = fake_dataset(baselines_study())
    rows = claims.evaluate({4: {"baselines": ds}})
    assert "adaptive group" in part(rows, 1, "a")["source"]
    assert part(rows, 1, "a")["n"] == 60


def test_markdown_table_lists_every_claim_and_part():
    rows = claims.evaluate({4: {"intact": fake_dataset(intact_study())}})
    md = claims.to_markdown(rows)
    assert md.startswith("# The study's claims")
    for claim in range(1, 7):
        assert f"| {claim} | {claims.STATEMENTS[claim]}" in md
    assert "| 1a | 4 |" in md and "| 3b | 4 |" in md and "| 5c2 | 4 |" in md
    assert "**reproduced**" in md and "**not measured**" in md
    json.dumps(rows, default=str)  # the table serializes


def test_update_measures_only_the_parts_named_again():
    intact = fake_dataset(intact_study())
    flat = fake_dataset(
        amputation_study(), alpha_pre=np.full((40, 4), 0.03), alpha_end=np.full((40, 4), 0.03)
    )
    up = fake_dataset(
        amputation_study(), alpha_pre=np.full((40, 4), 0.03), alpha_end=np.full((40, 4), 0.04)
    )
    before = claims.evaluate({4: {"intact": intact, "amputation": flat}})
    after = claims.evaluate({4: {"intact": intact, "amputation": up}})
    assert claims.aggregate([r for r in before if r["kind"] == "part"]) == before
    rows = claims.update(before, after, [(4, "a")])
    assert part(rows, 4, "a") == part(after, 4, "a") != part(before, 4, "a")
    assert part(rows, 4, "b") == part(before, 4, "b")  # not named: kept as it was
    assert [r["kind"] for r in rows] == [r["kind"] for r in before]  # same table layout
    assert claims.verdicts(rows)[4] == claims.verdicts(after)[4]  # the aggregates follow
    unmeasured = claims.evaluate({4: {"amputation": up}})  # no intact results: 4a not measured
    assert part(claims.update(before, unmeasured, [(4, "a")]), 4, "a") == part(before, 4, "a")
