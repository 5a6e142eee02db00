"""Plain helpers shared by the test files: small studies, synthetic results in the store format.

Fixtures live in tests/conftest.py. Import as ``from tests import helpers``.
"""

import argparse
import importlib.util
import pathlib

import numpy as np

from mjx_legs.core import gaits, robots
from mjx_legs.study import options, presets, store, studyfile
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb

ROOT = pathlib.Path(__file__).resolve().parents[1]  # the repository


# --- Studies and options of the host-side (no-compile) study tests -----------------------------


def small_study(**overrides) -> st.Study:
    """Three groups on 4 legs: intact, random amputation, fixed alpha with a named pattern."""
    groups = (
        st.Group(name="intact", trials=3),
        st.Group(name="amp", trials=4, amputation="random", amputation_time=1.0),
        st.Group(
            name="fixed",
            mode="fixed",
            alpha_fixed=0.05,
            trials=2,
            amputation=("L1,R2",),
            amputation_time=1.0,
            amputation_mode="fix",
        ),
    )
    return st.Study(name="small", robots=(4,), seconds=2.0, groups=groups, **overrides)


def option_args(kind, *argv):
    """The sweeps' options of ``kind`` (mjx_legs.study.options) parsed from ``argv``."""
    return options.add_arguments(argparse.ArgumentParser(), kind).parse_args(list(argv))


class FakeDevice:
    """Stands in for a jax CPU device where only its description is read."""

    platform, device_kind, id = "cpu", "cpu", 0


def fake_results(table, n_series=2, n_time=5):
    """Engine results (``m.*`` metrics, ``s.*`` series) of ``table``, random, store-shaped."""
    n, L = len(table), table.n_legs
    rng = np.random.default_rng(0)
    res = {"trial": table.trial, "series_trial": table.trial[:n_series]}
    res["m.speed_end"] = rng.normal(0.1, 0.05, n).astype(np.float32)
    res["m.gait_time"] = np.where(np.arange(n) % 2, np.inf, 3.0).astype(np.float32)
    res["m.readapt_time"] = np.where(table.n_amputated == 0, np.nan, 2.0)
    res["m.alpha_end"] = rng.uniform(0, 0.1, (n, L)).astype(np.float32)
    res["m.rel_phase_end"] = rng.uniform(-3, 3, (n, L, L)).astype(np.float32)
    res["m.gait_class_end"] = (np.arange(n) % 3).astype(np.int32)
    res["m.fell"] = np.arange(n) == 1
    res["m.diverged"] = np.zeros(n, bool)
    for k, dims in store.SERIES_DIMS.items():
        shape = (n_series, n_time) + tuple({"xyz": 3, "leg": L, "neuron": 2}[d] for d in dims)
        res[f"s.{k}"] = rng.normal(size=shape).astype(np.float32)
    res["s.contact"] = res["s.contact"] > 0
    # walking along the heading at least as fast as the net speed, turning either way
    for w in ("pre", "end"):
        walk = res["m.speed_end"] + np.abs(rng.normal(0, 0.02, n))
        res[f"m.walk_speed_{w}"] = walk.astype(np.float32)
        res[f"m.turn_rate_{w}"] = rng.normal(0.0, 10.0, n).astype(np.float32)
    # turning up to two full circles either way, a straight track for every trial
    track = np.linspace(0.0, 1.0, 11)[None, :] * rng.uniform(-4 * np.pi, 4 * np.pi, (n, 1))
    res["m.heading_track"] = track.astype(np.float32)
    res["m.heading_change"] = res["m.heading_track"][:, -1].copy()
    return res


# --- Synthetic results with known answers (claims, report, figures, sensitivity) ---------------


DT = 1 / 27  # the record interval of the synthetic results [s]
CLASS = {name: i for i, name in enumerate(gaits.GAIT_CLASSES)}
SWEEP = ROOT / "sweeps" / "sensitivity.py"


def load_sweep():
    """sweeps/sensitivity.py as a module (the sweeps are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location("sensitivity_sweep", SWEEP)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


sensitivity_sweep = load_sweep()


def fake_dataset(study: st.Study, n_legs: int = 4, seconds: float | None = None, **metrics_):
    """A results Dataset of ``study`` on ``n_legs`` legs with chosen metrics.

    Keyword arguments set metrics: an array, or a function of the TrialTable returning one.
    Defaults: every trial walks straight at 0.1 m/s (walking speed and net speed; turn rate 0),
    locks at 2 s into a trot-like pattern (strength 0.95), alpha 0.03 (+-2 %) on every leg, duty
    0.5; amputated trials re-adapt in 1 s. Saved series (first ``save_series`` trials per group)
    hold alpha = 0.03 with a small ripple.
    """
    table = tb.expand(study, n_legs)
    n, L = len(table), n_legs
    rng = np.random.default_rng(1)
    amputated = table.n_amputated > 0
    phase = np.where(np.arange(L) % 2, np.pi, 0.0)  # alternating legs in antiphase
    rel = np.angle(np.exp(1j * (phase[:, None] - phase[None, :])))
    m = {
        "walk_speed_pre": np.full(n, 0.1),
        "walk_speed_end": np.full(n, 0.1),
        "turn_rate_pre": np.zeros(n),
        "turn_rate_end": np.zeros(n),
        "speed_pre": np.full(n, 0.1),
        "speed_end": np.full(n, 0.1),
        "heading_change": np.zeros(n),
        "heading_track": np.zeros((n, int(study.seconds) + 1)),
        "gait_time": np.full(n, 2.0),
        "readapt_time": np.where(amputated, 1.0, np.nan),
        "alpha_pre": 0.03 * (1 + 0.02 * rng.standard_normal((n, L))),
        "alpha_end": 0.03 * (1 + 0.02 * rng.standard_normal((n, L))),
        "alpha_cut": 0.03 * (1 + 0.02 * rng.standard_normal((n, L))),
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
        "study": studyfile.to_json(study),
        "study_name": study.name,
        "study_kind": study.kind,
        "n_legs": n_legs,
        "device_kind": "cpu",
        "platform": "cpu",
        "n_devices": 1,
    }
    return store.build_dataset(table, res, robots.leg_names(n_legs), times, attrs)


def older_file(ds):
    """``ds`` as a results file of an older version leaves it: without the metrics added since
    (store.STAND_INS: the walking speed, the turn rate and the heading track)."""
    return ds.drop_vars([name for name in store.STAND_INS if name in ds.variables])


def intact_study(trials=40, seconds=10.0, robots=(4,)):
    """One intact adaptive group."""
    return st.Study(
        robots=robots,
        name="intact",
        seconds=seconds,
        save_series=4,
        groups=(st.Group(name="intact", trials=trials),),
    )


def amputation_study(trials=40, seconds=10.0):
    """One group amputating 1 .. 2 random legs at 5 s."""
    return st.Study(
        robots=(4,),
        name="amputation",
        seconds=seconds,
        save_series=4,
        groups=(st.Group(name="random", trials=trials, amputation="random", amputation_time=5.0),),
    )


def baselines_study(trials=60, seconds=10.0):
    """One group per baseline learner mode (fixed alpha 0.03)."""
    groups = tuple(
        st.Group(name=m, mode=m, trials=trials, alpha_fixed=0.03 if m == "fixed" else None)
        for m in presets.BASELINE_MODES
    )
    return st.Study(name="baselines", robots=(4,), seconds=seconds, save_series=8, groups=groups)


def by_mode(table, values: dict, default):
    """Per trial of ``table``: ``values[mode]``, else ``default``."""
    return np.array([values.get(m, default) for m in table.mode], float)


def part(rows, claim, part_, robot=4):
    """The one row of ``claim``'s part ``part_`` on ``robot`` in a claims table."""
    (row,) = [
        r
        for r in rows
        if r["kind"] == "part" and (r["claim"], r["part"], r["robot"]) == (claim, part_, robot)
    ]
    return row


def write_results(directory: pathlib.Path, with_sensitivity=True) -> pathlib.Path:
    """Synthetic results files of every study kind in ``directory``, as a run leaves them."""
    directory.mkdir(parents=True, exist_ok=True)
    store.write_dataset(fake_dataset(intact_study()), directory / "intact-legs4.nc")
    store.write_dataset(fake_dataset(amputation_study()), directory / "amputation-legs4.nc")
    store.write_dataset(fake_dataset(baselines_study(trials=4)), directory / "baselines-legs4.nc")
    if with_sensitivity:
        s = small_sensitivity_study()
        store.write_dataset(fake_dataset(s, seconds=s.seconds), directory / "sensitivity-legs4.nc")
    return directory


def small_sensitivity_study():
    """A small sensitivity study on 4 legs: planes slow (2 x 2 points) and noise (2 points)."""
    grid = {
        "slow": {"a_slow": (0.98, 0.992), "b_slow": (2e-4, 4e-4)},
        "noise": {"noise_std": (0.05, 0.1)},
    }
    return sensitivity_sweep.sensitivity_study(
        "quick", robots=(4,), seconds=6.0, trials=2, planes=("slow", "noise"), grid=grid
    )
