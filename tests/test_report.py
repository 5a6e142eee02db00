"""Claims, report and sensitivity study on synthetic results with known answers (no physics).

The Datasets are built in the store format (mjx_legs.store.build_dataset) from the trial
table of a real Study, with metrics chosen per test: every trial locking at 2 s must reproduce
claim 1, none locking must not, and so on.
"""

import dataclasses
import importlib.util
import json
import math
import pathlib

import matplotlib.pyplot as plt
import numpy as np
import pytest

from mjx_legs import cli
from mjx_legs.analysis import claims, explain
from mjx_legs.analysis.sensitivity import sensitivity_table
from mjx_legs.core import metrics, robots
from mjx_legs.presentation import figures, plots, report
from mjx_legs.study import presets, store
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb

DT = 1 / 27
CLASS = {name: i for i, name in enumerate(metrics.GAIT_CLASSES)}
SWEEP = pathlib.Path(__file__).resolve().parents[1] / "sweeps" / "sensitivity.py"


def _load_sweep():
    spec = importlib.util.spec_from_file_location("sensitivity_sweep", SWEEP)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


sensitivity = _load_sweep()


def fake_dataset(study: st.Study, n_legs: int = 4, seconds: float | None = None, **metrics_):
    """A results Dataset of ``study`` on ``n_legs`` legs with chosen metrics.

    Keyword arguments set metrics: an array, or a function of the TrialTable returning one.
    Defaults: every trial walks at 0.1 m/s, locks at 2 s into a trot-like pattern (strength
    0.95), alpha 0.03 (+-2 %) on every leg, duty 0.5; amputated trials re-adapt in 1 s. Saved
    series (first ``save_series`` trials per group) hold alpha = 0.03 with a small ripple.
    """
    table = tb.expand(study, n_legs)
    n, L = len(table), n_legs
    rng = np.random.default_rng(1)
    amputated = table.n_amputated > 0
    phase = np.where(np.arange(L) % 2, np.pi, 0.0)  # alternating legs in antiphase
    rel = np.angle(np.exp(1j * (phase[:, None] - phase[None, :])))
    m = {
        "speed_pre": np.full(n, 0.1),
        "speed_end": np.full(n, 0.1),
        "heading_change": np.zeros(n),
        "gait_time": np.full(n, 2.0),
        "readapt_time": np.where(amputated, 1.0, np.nan),
        "alpha_pre": 0.03 * (1 + 0.02 * rng.standard_normal((n, L))),
        "alpha_end": 0.03 * (1 + 0.02 * rng.standard_normal((n, L))),
        "duty_pre": np.full((n, L), 0.5),
        "duty_end": np.full((n, L), 0.5),
        "rel_phase_pre": np.broadcast_to(rel, (n, L, L)).copy(),
        "rel_strength_pre": np.full((n, L, L), 0.95),
        "rel_phase_end": np.broadcast_to(rel, (n, L, L)).copy(),
        "rel_strength_end": np.full((n, L, L), 0.95),
        "gait_class_pre": np.full(n, CLASS["trot"]),
        "gait_class_end": np.full(n, CLASS["trot"]),
        "gait_score_pre": np.full(n, 0.9),
        "gait_score_end": np.full(n, 0.9),
        "wave_lag_pre": np.full(n, np.nan),
        "wave_lag_end": np.full(n, np.nan),
        "fell": np.zeros(n, bool),
        "diverged": np.zeros(n, bool),
    }
    for key, value in metrics_.items():
        m[key] = np.asarray(value(table) if callable(value) else value)
        if m[key].ndim == 0:
            m[key] = np.full(n, m[key])
    seconds = seconds or study.seconds
    times = (np.arange(round(seconds / DT)) + 1) * DT
    series = tb.series_trials(study, table)
    s, T = len(series), len(times)
    res = {"trial": table.trial, "series_trial": series}
    res.update(
        {f"m.{k}": np.asarray(v, np.int32 if "class" in k else v.dtype) for k, v in m.items()}
    )
    theta = 2 * np.pi * 1.4 * times[None, :, None] + phase[None, None, :]
    ripple = 1 + 0.05 * np.sin(2 * np.pi * 1.4 * times)[None, :, None]
    active = np.ones((s, T, L), bool)
    for i, trial in enumerate(series):
        active[i, times >= table.amputation_time[trial]] &= ~table.disabled[trial]
    res.update(
        {
            "s.pos": np.zeros((s, T, 3), np.float32),
            "s.yaw": np.zeros((s, T), np.float32),
            "s.up_z": np.ones((s, T), np.float32),
            "s.o": np.stack([np.cos(-theta), np.sin(-theta)], -1).repeat(s, 0).astype(np.float32),
            "s.alpha": (0.03 * ripple * np.ones((s, T, L))).astype(np.float32),
            "s.load": np.zeros((s, T, L), np.float32),
            "s.f_pred": np.zeros((s, T, L), np.float32),
            "s.error": np.zeros((s, T, L), np.float32),
            "s.expected": np.zeros((s, T, L), np.float32),
            "s.contact": np.broadcast_to(np.cos(theta) > 0, (s, T, L)).copy(),
            "s.active": active,
        }
    )
    attrs = {
        "study": st.to_json(study),
        "study_name": study.name,
        "n_legs": n_legs,
        "device_kind": "cpu",
        "platform": "cpu",
        "n_devices": 1,
    }
    return store.build_dataset(table, res, robots.leg_names(n_legs), times, attrs)


def intact_study(trials=40, seconds=10.0, robots=(4,)):
    return st.Study(
        robots=robots,
        name="intact",
        seconds=seconds,
        save_series=4,
        groups=(st.Group(name="intact", trials=trials),),
    )


def amputation_study(trials=40, seconds=10.0):
    return st.Study(
        robots=(4,),
        name="amputation",
        seconds=seconds,
        save_series=4,
        groups=(st.Group(name="random", trials=trials, amputation="random", amputation_time=5.0),),
    )


def baselines_study(trials=60, seconds=10.0):
    groups = tuple(
        st.Group(name=m, mode=m, trials=trials, alpha_fixed=0.03 if m == "fixed" else None)
        for m in presets.BASELINE_MODES
    )
    return st.Study(name="baselines", robots=(4,), seconds=seconds, save_series=8, groups=groups)


def by_mode(table, values: dict, default):
    return np.array([values.get(m, default) for m in table.mode], float)


def part(rows, claim, part_, robot=4):
    (row,) = [
        r
        for r in rows
        if r["kind"] == "part" and (r["claim"], r["part"], r["robot"]) == (claim, part_, robot)
    ]
    return row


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
        speed_end=0.05,
        alpha_pre=lambda t: np.full((len(t), 4), 0.03),
    )
    intact = fake_dataset(intact_study())
    rows = claims.evaluate({4: {"intact": intact, "amputation": up}})
    for p in "abcde":
        assert part(rows, 4, p)["verdict"] == "reproduced", p
    assert part(rows, 4, "a")["value"] == pytest.approx(1 / 3, rel=1e-4)
    assert claims.verdicts(rows)[4] == "reproduced"
    down = fake_dataset(
        amputation_study(),
        alpha_end=lambda t: np.full((len(t), 4), 0.02),
        alpha_pre=lambda t: np.full((len(t), 4), 0.03),
        duty_end=lambda t: np.full((len(t), 4), 0.4),
        readapt_time=lambda t: np.full(len(t), np.inf),
        speed_end=-0.05,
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
    assert part(claims.evaluate({4: {"amputation": ds}}), 4, "a")["verdict"] == "reproduced"
    # without an intact study, "more slowly" pairs each trial with its speed before
    row = part(claims.evaluate({4: {"amputation": ds}}), 4, "e")
    assert "paired" in row["measure"] and row["verdict"] == "not reproduced"  # equal speeds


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


# --- Report ------------------------------------------------------------------------------------


def write_results(directory: pathlib.Path, with_sensitivity=True) -> pathlib.Path:
    directory.mkdir(parents=True, exist_ok=True)
    store.write_dataset(fake_dataset(intact_study()), directory / "intact-legs4.nc")
    store.write_dataset(fake_dataset(amputation_study()), directory / "amputation-legs4.nc")
    store.write_dataset(fake_dataset(baselines_study(trials=4)), directory / "baselines-legs4.nc")
    if with_sensitivity:
        s = small_sensitivity_study()
        store.write_dataset(fake_dataset(s, seconds=s.seconds), directory / "sensitivity-legs4.nc")
    return directory


def small_sensitivity_study():
    grid = {
        "slow": {"a_slow": (0.98, 0.992), "b_slow": (2e-4, 4e-4)},
        "noise": {"noise_std": (0.05, 0.1)},
    }
    return sensitivity.sensitivity_study(
        "quick", robots=(4,), seconds=6.0, trials=2, planes=("slow", "noise"), grid=grid
    )


def test_find_results_by_name_then_by_groups(tmp_path):
    write_results(tmp_path, with_sensitivity=False)
    # an intact adaptive study under another name: used only where no "intact" file exists
    ref = dataclasses.replace(
        intact_study(trials=16, robots=(4, 6)), name="baselines-intact-reference"
    )
    store.write_dataset(fake_dataset(ref), tmp_path / "baselines-intact-reference-legs4.nc")
    store.write_dataset(fake_dataset(ref, 6), tmp_path / "baselines-intact-reference-legs6.nc")
    (tmp_path / "junk.nc").write_text("not netCDF")
    found = report.find_results(tmp_path)
    assert found.files["intact"] == {
        4: tmp_path / "intact-legs4.nc",
        6: tmp_path / "baselines-intact-reference-legs6.nc",
    }
    assert found.files["baselines"][4].name == "baselines-legs4.nc"
    assert any("junk.nc: unreadable" in n for n in found.notes)
    assert any("ignored" in n and "reference-legs4" in n for n in found.notes)
    assert "sensitivity" not in found.files
    assert report.classify({"study_name": "sensitivity-x"})[0] == "sensitivity"
    renamed = dataclasses.replace(small_sensitivity_study(), name="grid6")
    assert report.classify({"study_name": "grid6", "study": st.to_json(renamed)}) == (
        "sensitivity",
        False,
    )
    assert report.classify({"study_name": "x", "study": st.to_json(baselines_study())}) == (
        "baselines",
        False,
    )


def test_report_writes_figures_claims_and_index(tmp_path):
    written = report.build(write_results(tmp_path / "res"), tmp_path / "out")
    for name in figures.FIGURES:
        assert (tmp_path / "out" / f"{name}.png").stat().st_size > 1000, name
    assert (tmp_path / "out" / "sensitivity-slow-legs4.png").exists()
    assert (tmp_path / "out" / "sensitivity-noise-legs4.png").exists()
    csv_text = (tmp_path / "out" / "sensitivity.csv").read_text().splitlines()
    assert len(csv_text) == 1 + 2 * (4 + 2)  # header + (4 + 2 points) x 2 conditions
    claims_md = (tmp_path / "out" / "claims.md").read_text()
    assert "| 1a | 4 |" in claims_md
    index = (tmp_path / "out" / "report.md").read_text()
    assert "## Runs" in index and "not recorded" in index and "(cpu) x 1" in index
    assert "![" in index and "## Skipped" not in index
    assert set(written) >= {"claims.md", "report.md", "alpha", "sensitivity.csv"}


def test_report_skips_what_is_missing(tmp_path):
    res = tmp_path / "res"
    res.mkdir()
    store.write_dataset(fake_dataset(intact_study()), res / "intact-legs4.nc")
    report.build(res, tmp_path / "out")
    out = tmp_path / "out"
    assert (out / "alpha.png").exists() and not (out / "readapt.png").exists()
    index = (out / "report.md").read_text()
    assert "- readapt: no amputation results" in index and "- sensitivity:" in index
    assert "not measured" in (out / "claims.md").read_text()
    empty = tmp_path / "empty"
    empty.mkdir()
    report.build(empty, tmp_path / "out2")
    assert "No results files found." in (tmp_path / "out2" / "report.md").read_text()


def test_report_command(tmp_path, capsys):
    res = write_results(tmp_path / "res", with_sensitivity=False)
    assert cli.main(["report", str(res)]) == 0
    assert (res / "report" / "claims.md").exists()
    assert "The study's claims" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        cli.main(["report", str(tmp_path / "missing")])
    assert e.value.code == 2


def test_sensitivity_table_reads_planes_from_the_data():
    s = small_sensitivity_study()
    ds = fake_dataset(
        s, seconds=s.seconds, gait_time=lambda t: np.where(t.b_slow > 3e-4, 2.0, np.inf)
    )
    rows = sensitivity_table(ds)
    assert len(rows) == 12
    slow = [r for r in rows if r["plane"] == "slow"]
    assert all(r["axes"] == ("b_slow", "a_slow") for r in slow)
    noise = [r for r in rows if r["plane"] == "noise"]
    assert all(r["axes"] == ("noise_std",) for r in noise)
    for r in slow:
        formed = r["b_slow"] > 3e-4
        assert r["formed"] == (1.0 if formed else 0.0)
        assert r["gait_time"] == (2.0 if formed else 6.0)  # never = censored at the horizon
        if r["condition"] == "amputation":
            assert r["readapt_time"] == 1.0 and r["reformed"] == 1.0
        else:
            assert math.isnan(r["readapt_time"])


# --- The sensitivity study -----------------------------------------------------------------------


def test_sensitivity_presets():
    quick = sensitivity.sensitivity_study("quick")
    assert len(quick.groups) == (9 + 9 + 3 + 3) * 2 and quick.robots == (6,)
    assert {g.trials for g in quick.groups} == {2} and quick.save_series == 0
    paper = sensitivity.sensitivity_study("paper")
    assert len(paper.groups) == (4 * 5 + 5 * 5 + 5 + 6) * 2
    assert paper.robots == (4, 6, 8, 20) and paper.seconds == 30.0
    assert {g.trials for g in paper.groups} == {16}
    bs = sorted({g.b_slow for g in paper.groups if g.name.startswith("slow")})
    assert bs == [1e-4, 2e-4, 4e-4, 8e-4, 1.6e-3]
    for study in (quick, paper):
        names = [g.name for g in study.groups]
        assert len(set(names)) == len(names)
        amp = [g for g in study.groups if "-amputation-" in g.name]
        assert len(amp) == len(study.groups) / 2
        assert {g.amputation_time for g in amp} == {study.seconds / 2}
        assert all(g.amputation == "random" for g in amp)
        assert all(g.mode == "fixed" for g in study.groups if g.name.startswith("fixed"))
        # every plane passes through the study's own learner values
        for plane, fields in (("slow", ("a_slow", "b_slow")), ("fast", ("a_fast", "b_fast"))):
            points = {
                tuple(getattr(g, f) for f in fields)
                for g in study.groups
                if g.name.startswith(plane)
            }
            assert tuple(sensitivity.STUDY_RATES[f] for f in fields) in points
        # one robot = one program: every group shares the study's static settings
        assert len({study.settings()}) == 1


def test_sensitivity_write_spec_round_trips(tmp_path):
    path = tmp_path / "s.json"
    assert (
        sensitivity.main(["--preset", "quick", "--seconds", "12", "--write-spec", str(path)]) == 0
    )
    back = st.load(path)
    assert back == sensitivity.sensitivity_study("quick", seconds=12.0)
    assert {g.amputation_time for g in back.groups if g.amputates} == {6.0}


def test_run_table_shows_the_engine_wall_time():
    assert report._wall_text({}, None) == "not recorded"
    assert report._wall_text({}, 12.4) == "12 s"
    engine_attrs = {"compile_wait_s": 80.2, "run_s": 19.6, "wall_s": 99.8}
    assert report._wall_text(engine_attrs, 99.8) == "100 s (compile wait 80 s, run 20 s)"


# --- Explanations and figure layout ------------------------------------------------------------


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


def test_report_index_explains_every_verdict(tmp_path):
    res = tmp_path / "res"
    res.mkdir()
    store.write_dataset(fake_dataset(intact_study()), res / "intact-legs4.nc")
    report.build(res, tmp_path / "out")
    index = (tmp_path / "out" / "report.md").read_text()
    assert "### What the verdicts rest on" in index
    for claim in range(1, 7):
        assert f"\n{claim}. **" in index
    assert "Intact trials in which a gait formed" in index and "40/40" in index
    saved = json.loads((tmp_path / "out" / "claims.json").read_text())
    assert all(r["explanation"] for r in saved if r["kind"] == "claim")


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
