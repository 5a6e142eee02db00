"""mjx_legs.analysis.explain: the explanation of each verdict gives its numbers and the edge
cases it rests on, on synthetic results."""

import numpy as np

from mjx_legs.analysis import claims, explain
from tests.helpers import (
    CLASS,
    DT,
    amputation_study,
    baselines_study,
    by_mode,
    fake_dataset,
    intact_study,
    part,
)


def edge_case_results(zero: int, trials: int = 40):
    """4 legs: ``zero`` of ``trials`` amputated trials locked through the amputation (0 s), the
    rest re-adapting at 2 s; fixed-alpha baselines locked from the first record."""
    amp = fake_dataset(
        amputation_study(trials=trials),
        readapt_time=np.where(np.arange(trials) < zero, 0.0, 2.0),
    )
    base = fake_dataset(
        baselines_study(trials=6),
        gait_time=lambda t: by_mode(t, {"fixed": DT, "none": np.inf}, 3.0),
    )
    return {4: {"intact": fake_dataset(intact_study()), "amputation": amp, "baselines": base}}


def test_explanations_give_the_numbers_and_the_edge_cases():
    results = edge_case_results(zero=30)
    rows = claims.evaluate(results)
    why = explain.explain(rows, results)
    assert set(why) == set(range(1, 7)) and all(why.values())
    text = {c: " ".join(s) for c, s in why.items()}
    # claim 1: the counts and the median from the claims table
    assert "40/40 = 100 %" in text[1] and part(rows, 1, "b")["text"].split(" [")[0] in text[1]
    # claim 4c rests on trials locked through the amputation: counted, and the pattern checked
    c = part(rows, 4, "c")
    assert c["text"].split(" [")[0] in text[4]
    assert "30 of 40 trials on 4 legs were locked from the amputation on" in text[4]
    # locked before: some remaining pair in antiphase (the fake legs alternate 0, pi)
    remaining = ~results[4]["amputation"].disabled.values
    mixed = remaining[:, ::2].any(axis=1) & remaining[:, 1::2].any(axis=1)
    before = int((mixed & (np.arange(40) < 30)).sum())
    assert 0 < before < 30
    assert f"{before} of them were locked by the same test in the 3 s before" in text[4]
    assert "re-adaptation time is 0 s" in text[4]
    assert "differ by a median of 0 deg" in text[4] and "no new gait formed" in text[4]
    # claim 5a rests on fixed alpha "forming" a gait at once
    assert "6 of 6 fixed-alpha trials on 4 legs formed their gait within the first 2" in text[5]
    assert "alpha fixed at 0.03 > 0 from t = 0" in text[5]
    assert "never start in phase" in text[5]
    # claim 6: none of the no-feedback trials ends in phase here (the fake trials trot)
    assert "0/6 = 0 %" in text[6] and "not reproduced" in text[6]


def test_explanations_follow_the_data():
    text = " ".join(explain.explain(*_rows_and(edge_case_results(zero=10)))[4])
    assert "10 of 40 trials on 4 legs were locked from the amputation on" in text
    none = " ".join(explain.explain(*_rows_and(edge_case_results(zero=0)))[4])
    assert "locked from the amputation on" not in none and "2.00 s" in none
    # too few trials: the estimate passes, the interval does not
    ds = fake_dataset(
        baselines_study(trials=4), gait_class_end=lambda t: np.full(len(t), CLASS["in_phase"])
    )
    rows, res = _rows_and({4: {"baselines": ds}})
    six = " ".join(explain.explain(rows, res)[6])
    assert part(rows, 6, "")["verdict"] == "partly"
    assert "4/4 = 100 %" in six and "95 % interval reaches past the bar" in six


def _rows_and(results):
    return claims.evaluate(results), results
