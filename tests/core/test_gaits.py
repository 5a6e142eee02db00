"""mjx_legs.core.gaits (the gait class of a relative phase matrix: phase templates, the wave
fit) on synthetic signals with known answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_legs.core import gaits as G
from mjx_legs.core import metrics as M
from tests.signals import (
    BIPOD_ABC,
    BIPOD_ACB,
    DT,
    PI,
    TRIPOD,
    TROT,
    locked,
    outputs,
    times,
    wave_offsets,
)


def mirror(offsets) -> np.ndarray:
    """The left-right mirror image of a pattern [L1..Lk, R1..Rk]: sides swapped."""
    k = len(offsets) // 2
    return np.concatenate([offsets[k:], offsets[:k]])


def relative_phase(theta, t: np.ndarray, active, last_s: float = 3.0):
    """``relative_phase_matrix`` over the last ``last_s`` seconds of the record (pure JAX)."""
    theta = jnp.asarray(theta, jnp.float32)
    return M.relative_phase_matrix(theta, jnp.asarray(t), active, t[-1] - last_s, t[-1])


def classify(theta, t: np.ndarray, active=None, last_s: float = 3.0) -> G.GaitClass:
    n = theta.shape[1]
    active = jnp.ones(n, bool) if active is None else jnp.asarray(active)
    return G.classify_gait(*relative_phase(theta, t, active, last_s), n, active)


def class_name(c: G.GaitClass) -> str:
    return G.GAIT_CLASSES[int(c.class_id)]


def side_offsets(lags, start: float = 0.0) -> np.ndarray:
    """Phases (k,) along one side, front to hind: lags (k - 1,) [rad] = theta_behind -
    theta_front of each neighbour pair, the front leg at ``start``."""
    return start + np.concatenate([[0.0], np.cumsum(lags)])


def two_sides(left_lags, right_lags, contra: float = PI) -> np.ndarray:
    """Phases [L1..Lk, R1..Rk] of a wave per side, R1 ``contra`` after L1 [rad]."""
    return np.concatenate([side_offsets(left_lags), side_offsets(right_lags, contra)])


def expected_side_lags(offsets) -> np.ndarray:
    """(2,) each side's circular mean neighbour lag (theta_behind - theta_front) [rad]."""
    k = len(offsets) // 2
    sides = np.reshape(offsets, (2, k))
    return np.angle(np.mean(np.exp(1j * np.diff(sides, axis=1)), axis=1))


# The names of the classes before the side waves were appended: results files store ids.
CLASSES_BEFORE_SIDE_WAVES = (
    "none",
    "in_phase",
    "trot",
    "bipod",
    "tripod",
    "wave_forward",
    "wave_backward",
)


def test_class_ids_of_older_files_keep_their_names():
    n = len(CLASSES_BEFORE_SIDE_WAVES)
    assert G.GAIT_CLASSES[:n] == CLASSES_BEFORE_SIDE_WAVES
    assert set(G.WAVE_CLASSES) <= set(G.GAIT_CLASSES)
    assert set(G.FALLBACK_CLASSES) <= set(G.WAVE_CLASSES)


# --- gait classification ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "offsets, expected",
    [
        (TROT, "trot"),
        (BIPOD_ABC, "bipod"),
        (BIPOD_ACB, "bipod"),
        (TRIPOD, "tripod"),
        (wave_offsets(6, PI / 2, PI), "wave_forward"),
        (wave_offsets(8, PI / 2, PI), "wave_forward"),
        (wave_offsets(8, -PI / 2, PI), "wave_backward"),
        (wave_offsets(20, 0.6, PI / 3), "wave_forward"),
        (wave_offsets(20, -0.6, PI / 3), "wave_backward"),
        (wave_offsets(20, 2.5, 0.0), "wave_forward"),
        (np.zeros(4), "in_phase"),
        (np.zeros(6), "in_phase"),
        (np.zeros(20), "in_phase"),
    ],
)
def test_classify_templates(offsets, expected):
    t = times(6.0)
    rng = np.random.default_rng(1)
    theta = locked(t, offsets) + rng.normal(0, 0.15, (t.size, len(offsets)))  # phase jitter
    c = classify(theta, t)
    assert class_name(c) == expected, (np.asarray(c.scores), G.GAIT_CLASSES)
    assert float(c.score) > 0.9
    if expected.startswith("wave"):
        lag = np.angle(np.exp(1j * (offsets[1] - offsets[0])))
        assert abs(float(c.wave_lag) - lag) < 0.05


def test_side_waves_noise_free():
    # 8 legs: left lags 40, 60, 80 deg, right 130 deg each; exact matrix, strength 0.9
    d = PI / 180
    offsets = two_sides(np.array([40, 60, 80]) * d, np.full(3, 130 * d))
    ang = np.angle(np.exp(1j * (offsets[:, None] - offsets[None, :])))
    s = np.full((8, 8), 0.9)
    score, lag, direction = G.side_waves(jnp.asarray(ang), jnp.asarray(s), 8, jnp.ones(8, bool))
    np.testing.assert_allclose(np.degrees(lag), [60, 130], atol=1e-3)
    # mean of cos(-20, 0, 20 deg) on the left
    np.testing.assert_allclose(score, [0.9 * (1 + 2 * np.cos(20 * d)) / 3, 0.9], rtol=1e-5)
    assert list(np.asarray(direction)) == [1, 1]
    c = G.classify_gait(jnp.asarray(ang), jnp.asarray(s), 8, jnp.ones(8, bool))
    assert class_name(c) == "side_waves_forward"
    assert float(c.score) == pytest.approx(float(np.min(score)), rel=1e-6)
    # a side without an active neighbour pair has no wave: L2 and L4 gone leave none on the left
    active = jnp.asarray([1, 0, 1, 0, 1, 1, 1, 1], bool)
    score, lag, direction = G.side_waves(jnp.asarray(ang), jnp.asarray(s), 8, active)
    assert np.isnan(lag[0]) and int(direction[0]) == 0 and int(direction[1]) == 1
    c = G.classify_gait(jnp.asarray(ang), jnp.asarray(s), 8, active)
    assert not class_name(c).startswith("side_waves")


def test_whole_body_templates_take_precedence_over_side_waves():
    # one lag on both sides: both classes score above the threshold; the whole-body wave keeps
    # its class
    t = times(6.0)
    offsets = wave_offsets(8, 1.0, PI)
    theta = locked(t, offsets) + np.random.default_rng(3).normal(0, 0.3, (t.size, 8))
    c = classify(theta, t)
    scores = dict(zip(G.GAIT_CLASSES, np.asarray(c.scores), strict=True))
    assert min(scores["side_waves_forward"], scores["wave_forward"]) > G.MIN_GAIT_SCORE
    assert class_name(c) == "wave_forward"
    assert float(c.score) == pytest.approx(scores["wave_forward"])
    np.testing.assert_allclose(np.asarray(c.side_lags), 1.0, atol=0.05)


def test_classify_drifting_phases_is_none():
    t = times(6.0)
    freqs = 1.4 + 0.17 * np.arange(8)  # every leg at its own frequency: nothing locked
    c = classify(2 * PI * freqs[None] * t[:, None], t)
    assert class_name(c) == "none"


def test_classify_only_active_legs():
    # 6 legs, R2 amputated and random: the rest is a tripod on the remaining pairs.
    t = times(6.0)
    theta = locked(t, TRIPOD)
    theta[:, 4] = np.random.default_rng(2).uniform(0, 2 * PI, t.size)
    active = np.array([1, 1, 1, 1, 0, 1], bool)
    assert class_name(classify(theta, t, active)) == "tripod"
    assert class_name(classify(theta, t)) == "none"


# --- gait classification on noisy synthetic CPG outputs ---------------------------------------

SYN_T = times(4.0)  # 108 records: one cycle of lead-in, then the 3 s classification window
N_SEEDS = 50  # trials per case, vmapped
NOISE = 0.25  # [rad] Gaussian phase noise per record and leg
JITTER = 0.03  # relative common frequency jitter, per trial and per record
DEG = PI / 180


def random_draws(n_legs: int, seed: int) -> dict:
    """Standard normal / uniform draws for N_SEEDS synthetic trials (numpy: drawing them with
    jax.random under jit costs seconds of compile time on CPU)."""
    rng = np.random.default_rng(seed)
    shapes = {"f_trial": (), "f_rec": (SYN_T.size,), "bias": (n_legs,), "freq": (n_legs,)}
    draws = {k: rng.standard_normal((N_SEEDS, *shp)) for k, shp in shapes.items()}
    draws["noise"] = rng.standard_normal((N_SEEDS, SYN_T.size, n_legs))
    draws["start"] = rng.uniform(0, 2 * PI, N_SEEDS)
    draws["dead"] = rng.uniform(0, 2 * PI, (N_SEEDS, SYN_T.size, n_legs))
    return {k: jnp.asarray(v, jnp.float32) for k, v in draws.items()}


def synthetic_phases(draws, offsets, active, noise, bias, spread):
    """Advancing phases (SYN_T.size, L) of a noisy 1.4 Hz rhythm, one trial (pure JAX).

    Common rhythm: 1.4 Hz * (1 + JITTER N(0, 1)) per trial, times (1 + JITTER N(0, 1)) per
    record, random start phase. Leg l adds offsets[l], a fixed error bias * N(0, 1) [rad],
    phase noise noise * N(0, 1) [rad] per record and its own frequency offset spread * N(0, 1)
    [Hz] (spread > 0: unlocked legs). Inactive legs get a uniform random phase per record.
    draws: one trial of ``random_draws``.
    """
    f_rec = 1.4 * (1 + JITTER * draws["f_trial"]) * (1 + JITTER * draws["f_rec"])
    common = jnp.cumsum(2 * PI * f_rec * DT) + draws["start"]
    theta = (
        common[:, None]
        + 2 * PI * spread * draws["freq"] * jnp.asarray(SYN_T)[:, None]
        + offsets
        + bias * draws["bias"]
        + noise * draws["noise"]
    )
    return jnp.where(active, theta, draws["dead"])


@jax.jit
def classify_synthetic(draws, offsets, active, noise, bias, spread):
    """Per trial of ``draws`` (S of them): synthetic o (T, L, 2) -> advancing phase -> relative
    phase matrix over the last 3 s -> gait class.

    Returns (angle (S, L, L), strength (S, L, L), GaitClass batched over S).
    """

    def one(d):
        o = outputs(synthetic_phases(d, offsets, active, noise, bias, spread))
        ang, s = relative_phase(M.advancing_phase(o), SYN_T, active)
        return ang, s, G.classify_gait(ang, s, offsets.shape[0], active)

    return jax.vmap(one)(draws)


def run_synthetic(offsets, dead=(), noise=NOISE, bias=0.0, spread=0.0, seed=0):
    """N_SEEDS noisy trials of a pattern (legs in ``dead`` inactive).

    Returns (angle, strength, class names (S,), wave_lag (S,), active (L,), side_lags (S, 2))
    as numpy.
    """
    offsets = np.asarray(offsets, np.float32)
    active = np.ones(offsets.size, bool)
    active[list(dead)] = False
    ang, s, c = classify_synthetic(
        random_draws(offsets.size, seed),
        jnp.asarray(offsets),
        jnp.asarray(active),
        noise,
        bias,
        spread,
    )
    names = np.asarray(G.GAIT_CLASSES)[np.asarray(c.class_id)]
    return (
        np.asarray(ang),
        np.asarray(s),
        names,
        np.asarray(c.wave_lag),
        active,
        np.asarray(c.side_lags),
    )


def wrap(x):
    return np.angle(np.exp(1j * np.asarray(x)))


def tally(names) -> dict:
    """Class name -> count, for assertion messages."""
    return dict(zip(*np.unique(names, return_counts=True), strict=True))


def check_relative_phases(ang, strength, offsets, active, noise):
    """relative_phase_matrix of noisy trials: angle[i, j] ~ offsets[i] - offsets[j] and strength
    ~ E cos(noise difference) = exp(-noise^2) on active pairs; zero on pairs with an inactive
    leg."""
    offsets = np.asarray(offsets)
    both = active[:, None] & active[None, :]
    pairs = both & ~np.eye(active.size, dtype=bool)
    err = np.abs(wrap(ang - (offsets[:, None] - offsets[None, :])))[:, pairs]
    # per-pair estimate: ~0.04 rad std over 81 records at NOISE
    assert err.max() < 0.2 and err.mean() < 0.05, (err.max(), err.mean())
    np.testing.assert_allclose(strength[:, pairs], np.exp(-(noise**2)), atol=0.06)
    assert np.all(ang[:, ~both] == 0) and np.all(strength[:, ~both] == 0)


def case(offsets, expected: str, id: str, dead=()):
    """A test_classify_noisy_patterns case; ``dead``: inactive (amputated) legs."""
    return pytest.param(offsets, expected, dead, id=id)


def side_case(n_legs: int, left_deg, right_deg, contra_deg: float, expected: str, id: str, dead=()):
    """Each side its own neighbour lags [deg] (a number: every pair; a sequence: per pair)."""
    k = n_legs // 2
    left, right = (
        np.broadcast_to(np.asarray(x, float) * DEG, (k - 1,)) for x in (left_deg, right_deg)
    )
    return case(two_sides(left, right, contra_deg * DEG), expected, id, dead)


def wave_case(n_legs: int, lag_deg: float, contra_deg: float, dead=(), id=None):
    name = "wave_forward" if lag_deg > 0 else "wave_backward"
    offsets = wave_offsets(n_legs, lag_deg * DEG, contra_deg * DEG)
    return case(offsets, name, id or f"{name}{n_legs}-lag{lag_deg:+.0f}-c{contra_deg:.0f}", dead)


NOISY_CASES = [
    case(TROT, "trot", "trot"),
    case(mirror(TROT), "trot", "trot-mirror"),
    case(BIPOD_ABC, "bipod", "bipod-ABC"),
    case(BIPOD_ACB, "bipod", "bipod-ACB"),
    case(mirror(BIPOD_ABC), "bipod", "bipod-ABC-mirror"),
    case(mirror(BIPOD_ACB), "bipod", "bipod-ACB-mirror"),
    case(TRIPOD, "tripod", "tripod"),
    # each side alternating, sides 135 deg apart instead of 180: tripod score 0.82 noise-free
    case(wave_offsets(6, PI, 0.75 * PI), "tripod", "tripod-contra135"),
    # waves: the contralateral offset is fitted, so any works (0, 90 and 180 deg checked)
    *[
        wave_case(n, sign * 60, contra)
        for n in (6, 8, 20)
        for sign in (1, -1)
        for contra in ((0, 180) if n == 20 else (0, 90, 180))
    ],
    wave_case(8, 30, 180),
    wave_case(6, -150, 0),
    *[case(np.zeros(n), "in_phase", f"in_phase{n}") for n in (4, 6, 8, 20)],
    # locked, but no template: the classifier must not invent one
    case([0, 0, PI, PI], "none", "pace4"),
    case([0, PI, 0, PI], "none", "bound4"),
    case(wave_offsets(6, 0.0, PI), "none", "pace6"),  # lag 0: no wave direction
    case(wave_offsets(8, 0.0, PI), "none", "pace8"),
    case(wave_offsets(8, PI, PI), "none", "alternating8"),  # lag pi: no direction
    case(wave_offsets(8, PI, 0.0), "none", "alternating8-contra0"),
    # REPORT's 6-leg pattern: middle pair together, 90 deg behind front and hind legs
    case([0, -PI / 2, 0, 0, -PI / 2, 0], "none", "middle-pair-90"),
    # amputated: the inactive legs (uniform random phase) are ignored, the rest keeps its class
    *[case(TRIPOD, "tripod", f"tripod-dead{leg}", (leg,)) for leg in range(6)],
    case(TRIPOD, "tripod", "tripod-deadL2R2", (1, 4)),
    case(BIPOD_ABC, "bipod", "bipod-deadR2", (4,)),
    wave_case(8, 60, 180, (2,), "wave_forward8-deadL3"),
    wave_case(8, -60, 0, (3, 4), "wave_backward8-deadL4R1"),
    # a wave on each side, not one wave of the body: each side its own lag, or a lag that
    # changes along the body (docs/model.md §6, "Side waves")
    side_case(8, -45, -100, 60, "side_waves_backward", "sides8-lag-45-100"),
    side_case(8, 120, 60, 0, "side_waves_forward", "sides8-lag120-60"),
    side_case(20, 60, 90, 180, "side_waves_forward", "sides20-lag60-90"),
    side_case(20, -40, -80, 30, "side_waves_backward", "sides20-lag-40-80"),
    side_case(
        20,
        np.linspace(30, 120, 9),
        np.linspace(30, 120, 9),
        180,
        "side_waves_forward",
        "sides20-ramp30-120",
    ),
    side_case(
        20,
        -np.linspace(120, 40, 9),
        -np.linspace(40, 120, 9),
        90,
        "side_waves_backward",
        "sides20-ramps-opposed",
    ),
    side_case(6, 30, 130, 45, "side_waves_forward", "sides6-lag30-130"),
    side_case(20, 60, 100, 180, "side_waves_forward", "sides20-deadL5R9", (4, 18)),
    # a pair within pi/8 of pi alternates: its order is not read, the side's lags still agree
    side_case(
        20, [-120, -170] * 4 + [-120], [-100] * 9, 90, "side_waves_backward", "sides20-near-pi"
    ),
    # not waves: they stay "none"
    side_case(8, [-80, 180, 80], [-80, 180, 80], 180, "none", "reversal8"),
    side_case(20, [60] * 4 + [-60] * 5, [60] * 9, 180, "none", "reversal20-left"),
    side_case(8, [-70, -85, -95], [-10, -125, -95], 180, "none", "pair-in-phase8-R1R2"),
    side_case(8, 60, -60, 180, "none", "sides8-opposite-directions"),
    side_case(20, 60, -60, 180, "none", "sides20-opposite-directions"),
    side_case(
        20, [60] * 4 + [0] * 5, [60] * 4 + [0] * 5, 180, "none", "front-wave20-hind-in-phase"
    ),
    side_case(
        20,
        [-60] * 5 + [180] * 4,
        [-60] * 5 + [180] * 4,
        180,
        "none",
        "front-wave20-hind-alternating",
    ),
    side_case(8, [60, 60, 0], [60, 60, 0], 180, "none", "front-wave8-hind-pair-in-phase"),
    side_case(20, 15, 15, 180, "none", "lag15-20"),  # every neighbour inside pi/8: no direction
    side_case(8, 180, 180, 180, "none", "tripod-like8"),
    side_case(20, 180, 180, 0, "none", "alternating20-contra0"),
    case(wave_offsets(20, 0.0, PI), "none", "pace20"),
    *[
        case(np.random.default_rng(seed).uniform(0, 2 * PI, n), "none", f"random{n}-{seed}")
        for n in (8, 20)
        for seed in range(3)
    ],
]


@pytest.mark.parametrize("offsets, expected, dead", NOISY_CASES)
def test_classify_noisy_patterns(offsets, expected, dead):
    ang, s, names, wave_lag, active, side_lags = run_synthetic(offsets, dead=dead)
    check_relative_phases(ang, s, offsets, active, NOISE)
    assert np.all(names == expected), tally(names)
    if expected.startswith("wave"):
        lag = wrap(offsets[1] - offsets[0])  # theta_behind - theta_front
        assert np.abs(wave_lag - lag).max() < 3 * DEG, np.degrees(wave_lag)
    if expected.startswith("side_waves") and not dead:
        err = wrap(side_lags - expected_side_lags(offsets))
        assert np.abs(err).max() < 5 * DEG, np.degrees(side_lags)  # 2 pairs a side on 6 legs


@pytest.mark.parametrize("n_legs", [4, 6, 8, 20])
def test_classify_unlocked_legs_is_none(n_legs):
    # every leg at its own frequency (1.4 Hz + N(0, 0.5 Hz)): nothing locked
    ang, s, names, *_ = run_synthetic(np.zeros(n_legs), spread=0.5)
    assert np.all(names == "none"), tally(names)
    assert np.median(s[:, ~np.eye(n_legs, dtype=bool)]) < 0.3


@pytest.mark.parametrize(
    "offsets, expected",
    [
        pytest.param(TROT, "trot", id="trot"),
        pytest.param(BIPOD_ABC, "bipod", id="bipod"),
        pytest.param(TRIPOD, "tripod", id="tripod"),
        pytest.param(np.zeros(6), "in_phase", id="in_phase6"),
        pytest.param(wave_offsets(8, PI / 3, PI), "wave_forward", id="wave_forward8"),
        pytest.param(wave_offsets(20, -PI / 3, 0.0), "wave_backward", id="wave_backward20"),
        pytest.param(
            two_sides(np.full(9, 1.0), np.full(9, 1.6)),
            "side_waves_forward",
            id="side_waves_forward20",
        ),
    ],
)
def test_classify_noise_robustness(offsets, expected):
    # moderate noise: 0.4 rad per record (strength ~ 0.85) and a fixed 0.15 rad error per leg
    _, _, names, *_ = run_synthetic(offsets, noise=0.4, bias=0.15, seed=1)
    assert np.mean(names == expected) >= 0.95, tally(names)
    assert np.all((names == expected) | (names == "none")), tally(names)  # never another class
