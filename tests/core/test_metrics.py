"""mjx_legs.core.metrics (phases, locking, gait classes, trial metrics) on synthetic signals with
known answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_legs.core import metrics as M

DT = 1.0 / 27.0  # docs/model.md §1 controller / record rate
OMEGA = 2 * np.pi * 1.4  # docs/model.md §1 walking frequency [rad/s]
PI = np.pi
WIN = M.window_records(DT)  # 39 records = 2 cycles
HOLD = M.hold_records(DT)  # 81 records = 3 s


def times(duration: float) -> np.ndarray:
    return (np.arange(round(duration / DT)) * DT).astype(np.float32)


def outputs(theta, amp=1.0) -> jax.Array:
    """CPG outputs (T, L, 2) whose advancing phase is theta (T, L): the lab's clockwise rotation
    o = amp (cos(-theta), sin(-theta)). Pure JAX (usable under jit)."""
    theta = jnp.asarray(theta, jnp.float32)
    amp = jnp.broadcast_to(jnp.asarray(amp, jnp.float32), theta.shape)
    return amp[..., None] * jnp.stack([jnp.cos(-theta), jnp.sin(-theta)], -1)


def locked(t: np.ndarray, offsets) -> np.ndarray:
    """Advancing phases (T, L) of legs at 1.4 Hz with fixed offsets [rad]."""
    return OMEGA * t[:, None] + np.asarray(offsets, np.float64)[None]


def wave_offsets(n_legs: int, lag: float, contra: float) -> np.ndarray:
    """theta_behind - theta_front = lag on each side, right side offset by contra."""
    seg = np.arange(n_legs // 2)
    return np.concatenate([seg * lag, seg * lag + contra])


def mirror(offsets) -> np.ndarray:
    """The left-right mirror image of a pattern [L1..Lk, R1..Rk]: sides swapped."""
    k = len(offsets) // 2
    return np.concatenate([offsets[k:], offsets[:k]])


TROT = [0, PI, PI, 0]  # [L1, L2, R1, R2]
G3 = 2 * PI / 3
BIPOD_ABC = [0, G3, 2 * G3, 2 * G3, G3, 0]  # A={L1,R3}, B={L2,R2}, C={R1,L3}
BIPOD_ACB = [0, 2 * G3, G3, G3, 2 * G3, 0]
TRIPOD = [0, PI, 0, PI, 0, PI]


def relative_phase(theta, t: np.ndarray, active, last_s: float = 3.0):
    """``relative_phase_matrix`` over the last ``last_s`` seconds of the record (pure JAX)."""
    theta = jnp.asarray(theta, jnp.float32)
    return M.relative_phase_matrix(theta, jnp.asarray(t), active, t[-1] - last_s, t[-1])


def classify(theta, t: np.ndarray, active=None, last_s: float = 3.0) -> M.GaitClass:
    n = theta.shape[1]
    active = jnp.ones(n, bool) if active is None else jnp.asarray(active)
    return M.classify_gait(*relative_phase(theta, t, active, last_s), n, active)


def class_name(c: M.GaitClass) -> str:
    return M.GAIT_CLASSES[int(c.class_id)]


def gait_time(theta, t, active=None, amp=1.0, t_from=0.0, **kw):
    n = theta.shape[1]
    active = jnp.ones(n, bool) if active is None else jnp.asarray(active)
    o = outputs(theta, amp)
    return float(
        M.gait_formed_time(
            M.advancing_phase(jnp.asarray(o)),
            M.cpg_amplitude(jnp.asarray(o)),
            jnp.asarray(t),
            active,
            t_from,
            kw.pop("window", WIN),
            kw.pop("hold", HOLD),
            **kw,
        )
    )


# --- phase conventions ------------------------------------------------------------------------


def test_lab_cpg_advancing_phase_increases():
    # model.md §1 weights with MI = 0.34 and bias 0.01, from o = 0: theta = -atan2(o2, o1) advances.
    w = 0.18 + 0.34
    o = np.zeros(2)
    hist = []
    for _ in range(300):
        o = np.tanh(np.array([[1.4, w], [-w, 1.4]]) @ o + 0.01)
        hist.append(o.copy())
    o_hist = jnp.asarray(np.array(hist)[:, None, :], jnp.float32)  # (T, 1, 2)
    theta = np.unwrap(np.asarray(M.advancing_phase(o_hist))[:, 0])
    amp = np.asarray(M.cpg_amplitude(o_hist))[:, 0]
    steady = amp > M.MIN_AMP
    assert amp[0] < M.MIN_AMP and steady[-100:].all()
    assert np.all(np.diff(theta[steady]) > 0)
    np.testing.assert_allclose(
        np.asarray(M.cpg_phase(o_hist)), -np.asarray(M.advancing_phase(o_hist))
    )


def test_locking_index_matches_numpy_loop():
    rng = np.random.default_rng(0)
    n_t, n_legs, win = 60, 4, 7
    theta = np.cumsum(rng.normal(0.3, 0.4, (n_t, n_legs)), axis=0)
    valid = rng.random((n_t, n_legs)) > 0.1
    got = np.asarray(M.locking_index(jnp.asarray(theta, jnp.float32), win, jnp.asarray(valid)))
    ref = np.zeros((n_t, n_legs, n_legs))
    for k in range(n_t):
        for i in range(n_legs):
            for j in range(n_legs):
                acc = 0j
                for m in range(max(0, k - win + 1), k + 1):
                    if valid[m, i] and valid[m, j]:
                        acc += np.exp(1j * (theta[m, i] - theta[m, j]))
                ref[k, i, j] = abs(acc) / win
    np.testing.assert_allclose(got, ref, atol=2e-5, err_msg="locking index")


def test_lock_flags_match_the_full_windowed_coherence():
    """The scan (window buffer) gives the (T, L, L) cumulative-sum version's flags."""
    rng = np.random.default_rng(1)
    n_t, n_legs = 300, 6
    # Legs that drift into and out of lock: phase increments shared plus a slow per-leg walk.
    common = np.cumsum(np.full(n_t, OMEGA * DT))[:, None]
    theta = common + np.cumsum(rng.normal(0, 0.05, (n_t, n_legs)), axis=0)
    theta[:, 3:] += np.array([0.4, 1.5, 2.5])  # some pairs out of phase (spread)
    valid = rng.random((n_t, n_legs)) > 0.02
    active = np.ones(n_legs, bool)
    after = active.copy()
    after[[1, 4]] = False
    pairs = jnp.stack([M._upper_pairs(jnp.asarray(a)) for a in (active, after)])
    th, va = jnp.asarray(theta, jnp.float32), jnp.asarray(valid)
    got = np.asarray(M.lock_flags(th, va, pairs, WIN))
    coh = M.windowed_phase_coherence(th, WIN, va)
    for s, p in enumerate(pairs):
        locked = jnp.all(jnp.where(p, jnp.abs(coh) >= M.LOCK_THRESHOLD, True), axis=(1, 2))
        spread = jnp.any(jnp.where(p, jnp.abs(jnp.angle(coh)) > M.MIN_SPREAD, False), (1, 2))
        np.testing.assert_array_equal(got[s], np.asarray(locked & spread))
    assert 0 < got.mean() < 1  # both outcomes occur: the comparison is not vacuous


def test_relative_phase_sign_convention():
    # Leg 1 lags leg 0 by 1 rad: theta_0 - theta_1 = 1 -> angle[0, 1] = +1.
    t = times(5.0)
    ang, s = M.relative_phase_matrix(
        jnp.asarray(locked(t, [0.0, -1.0]), jnp.float32), jnp.asarray(t), jnp.ones(2, bool), 0, 5
    )
    np.testing.assert_allclose(np.asarray(ang), [[0, 1], [-1, 0]], atol=1e-5)
    np.testing.assert_allclose(np.asarray(s), np.ones((2, 2)), atol=1e-5)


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
    assert class_name(c) == expected, (np.asarray(c.scores), M.GAIT_CLASSES)
    assert float(c.score) > 0.9
    if expected.startswith("wave"):
        lag = np.angle(np.exp(1j * (offsets[1] - offsets[0])))
        assert abs(float(c.wave_lag) - lag) < 0.05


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
        return ang, s, M.classify_gait(ang, s, offsets.shape[0], active)

    return jax.vmap(one)(draws)


def run_synthetic(offsets, dead=(), noise=NOISE, bias=0.0, spread=0.0, seed=0):
    """N_SEEDS noisy trials of a pattern (legs in ``dead`` inactive).

    Returns (angle, strength, class names (S,), wave_lag (S,), active (L,)) as numpy.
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
    names = np.asarray(M.GAIT_CLASSES)[np.asarray(c.class_id)]
    return np.asarray(ang), np.asarray(s), names, np.asarray(c.wave_lag), active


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
]


@pytest.mark.parametrize("offsets, expected, dead", NOISY_CASES)
def test_classify_noisy_patterns(offsets, expected, dead):
    ang, s, names, wave_lag, active = run_synthetic(offsets, dead=dead)
    check_relative_phases(ang, s, offsets, active, NOISE)
    assert np.all(names == expected), tally(names)
    if expected.startswith("wave"):
        lag = wrap(offsets[1] - offsets[0])  # theta_behind - theta_front
        assert np.abs(wave_lag - lag).max() < 3 * DEG, np.degrees(wave_lag)


@pytest.mark.parametrize("n_legs", [4, 6, 8, 20])
def test_classify_unlocked_legs_is_none(n_legs):
    # every leg at its own frequency (1.4 Hz + N(0, 0.5 Hz)): nothing locked
    ang, s, names, _, _ = run_synthetic(np.zeros(n_legs), spread=0.5)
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
    ],
)
def test_classify_noise_robustness(offsets, expected):
    # moderate noise: 0.4 rad per record (strength ~ 0.85) and a fixed 0.15 rad error per leg
    _, _, names, _, _ = run_synthetic(offsets, noise=0.4, bias=0.15, seed=1)
    assert np.mean(names == expected) >= 0.95, tally(names)
    assert np.all((names == expected) | (names == "none")), tally(names)  # never another class


# --- gait-formed time -------------------------------------------------------------------------


def test_in_phase_never_forms_a_gait():
    t = times(10.0)
    assert gait_time(locked(t, np.zeros(6)), t) == np.inf


def test_in_phase_then_trot_forms_at_switch():
    # In phase until 4.0 s (record 108), trot after. A pair switching by pi has locking index
    # (W - 2 n0) / W with n0 in-phase records in the window: >= 0.9 needs n0 <= 0.05 W = 1.95,
    # so the first locked window starts exactly one record before the switch.
    t = times(10.0)
    theta = locked(t, np.zeros(4))
    theta[t >= 4.0 - DT / 2] += np.array(TROT)
    got = gait_time(theta, t)
    assert abs(got - 4.0) <= 2 * DT  # tolerance: ceil(0.05 W) records
    np.testing.assert_allclose(got, t[107], atol=1e-6)


def test_low_amplitude_records_are_not_locked():
    # Locked trot from the start, but amplitude 0.05 < MIN_AMP until 2.0 s (record 54): invalid
    # records count as unlocked, R = n_valid / W >= 0.9 needs <= 3 invalid records.
    t = times(10.0)
    amp = np.where(t[:, None] < 2.0 - DT / 2, 0.05, 1.0)
    np.testing.assert_allclose(gait_time(locked(t, TROT), t, amp=amp), t[54 - 3], atol=1e-6)
    assert gait_time(locked(t, TROT), t) == 0.0


def test_lock_must_hold_for_hold_records():
    # Trot only from 2 s to 4 s, then every leg drifts at its own frequency.
    t = times(10.0)
    theta = locked(t, np.zeros(4))
    mid = (t >= 2.0 - DT / 2) & (t < 4.0 - DT / 2)
    theta[mid] += np.array(TROT)
    late = t >= 4.0 - DT / 2
    theta[late] = locked(t, TROT)[late] + 2 * PI * 0.3 * np.arange(4) * (t[late, None] - 4.0)
    assert gait_time(theta, t) == np.inf  # 3 s hold
    # 2 s of trot = 54 records holds a full 39-record window for only ~16 records (0.6 s)
    assert abs(gait_time(theta, t, hold=M.hold_records(DT, 0.5)) - 2.0) <= 2 * DT


def test_t_from_and_t_until():
    t = times(10.0)
    theta = locked(t, TROT)
    np.testing.assert_allclose(gait_time(theta, t, t_from=5.0), 5.0, atol=1e-5)
    # the hold (window + hold - 1 records = 119 records = 4.4 s) cannot end before 3 s
    assert gait_time(theta, t, t_until=3.0) == np.inf
    assert gait_time(theta, t, t_until=5.0) == 0.0
    assert gait_time(theta, t, t_from=np.inf) == np.inf


def test_amputated_leg_ignored_in_gait_time():
    t = times(10.0)
    theta = locked(t, TROT)
    theta[:, 1] = np.random.default_rng(3).uniform(0, 2 * PI, t.size)  # L2 disabled, random
    assert gait_time(theta, t, active=[True, False, True, True]) == 0.0
    assert gait_time(theta, t) == np.inf


# --- window metrics and flags -----------------------------------------------------------------


def test_forward_speed_rotated_heading():
    t = times(6.0)
    psi, v, lateral = 0.7, 0.25, 0.1
    fwd = np.array([np.cos(psi), np.sin(psi)])
    side = np.array([-np.sin(psi), np.cos(psi)])
    xy = np.array([1.0, -2.0]) + t[:, None] * (v * fwd + lateral * side)
    pos = jnp.asarray(np.concatenate([xy, np.full((t.size, 1), 0.3)], 1), jnp.float32)
    speed = jax.jit(M.forward_speed)(pos, psi, jnp.asarray(t), 1.01, 4.0)  # 1.01 -> record 1.0
    np.testing.assert_allclose(float(speed), v, rtol=1e-4)
    np.testing.assert_allclose(float(M.forward_speed(pos, psi + PI, t, 1.0, 4.0)), -v, rtol=1e-4)
    assert np.isnan(float(M.forward_speed(pos, psi, t, 2.0, 2.0)))


def test_duty_factor_known_pattern():
    t = times(8.0)
    stance = np.array([9, 18, 27, 0, 13, 5])  # records of stance per 27-record cycle
    contact = (np.arange(t.size)[:, None] % 27) < stance[None]
    got = M.duty_factor(jnp.asarray(contact), jnp.asarray(t), t[27], t[27 + 4 * 27 - 1])
    np.testing.assert_allclose(np.asarray(got), stance / 27, atol=1e-6)


def test_fell_and_diverged():
    up = np.ones(100, np.float32)
    assert not bool(M.fell(jnp.asarray(up)))
    up[50] = 0.6
    assert not bool(M.fell(jnp.asarray(up)))
    up[60] = 0.3
    assert bool(M.fell(jnp.asarray(up)))
    pos = np.zeros((100, 3), np.float32)
    assert not bool(M.diverged(jnp.asarray(pos)))
    pos[70, 1] = np.nan
    assert bool(M.diverged(jnp.asarray(pos)))
    pos[70, 1] = np.inf
    assert bool(M.diverged(jnp.asarray(pos), jnp.zeros(3)))


# --- trial_metrics ----------------------------------------------------------------------------

N6 = 6
DURATION = 20.0


def synthetic_trial(kind: str, t_amp: float, yaw: float = 0.0):
    """6-legged record: tripod (or in phase), optional amputation of R2 at t_amp, after which the
    remaining legs are in phase for 2 s and then form a forward wave."""
    t = times(DURATION)
    after = t >= t_amp - DT / 2
    theta = locked(t, TRIPOD if kind == "tripod" else np.zeros(N6))
    rng = np.random.default_rng(4)
    if np.isfinite(t_amp):
        theta[after] = OMEGA * t[after, None]
        re = t >= t_amp + 2.0 - DT / 2
        theta[re] += wave_offsets(N6, PI / 2, PI)
        theta[after, 4] = rng.uniform(0, 2 * PI, after.sum())  # R2 disabled
    amp = np.minimum(1.0, 0.02 + t / 1.0)[:, None]  # grows from ~0 over the first second
    v = np.where(after, 0.1, 0.3)  # slower after the amputation
    dist = np.concatenate([[0.0], np.cumsum(v[:-1] * DT)])
    pos = np.stack([dist * np.cos(yaw), dist * np.sin(yaw), np.full_like(dist, 0.3)], 1)
    alpha_pre = 0.1 + 0.01 * np.arange(N6)
    alpha = np.where(after[:, None], 2 * alpha_pre[None], alpha_pre[None])
    stance = np.array([12, 14, 16, 18, 20, 22])
    contact = (np.arange(t.size)[:, None] % 27) < stance[None]
    rec = {
        "t": t,
        "o": outputs(theta, amp),
        "contact": contact,
        "pos": pos.astype(np.float32),
        "yaw": np.full(t.size, yaw, np.float32),
        "up_z": np.ones(t.size, np.float32),
        "alpha": alpha.astype(np.float32),
    }
    return jax.tree.map(jnp.asarray, rec)


ACTIVE_AFTER = np.array([1, 1, 1, 1, 0, 1], bool)


def metrics6(record, amputation_time, active_after):
    return M.trial_metrics(record, N6, DT, amputation_time, active_after)


def test_trial_metrics_values():
    fn = jax.jit(metrics6)
    intact = fn(synthetic_trial("tripod", np.inf), jnp.inf, jnp.ones(N6, bool))
    np.testing.assert_allclose(float(intact["speed_pre"]), 0.3, rtol=1e-3)
    np.testing.assert_allclose(float(intact["speed_end"]), 0.3, rtol=1e-3)
    # amplitude reaches MIN_AMP at 0.08 s (record 3): first window starts at record 0
    assert float(intact["gait_time"]) == 0.0
    assert np.isnan(float(intact["readapt_time"]))
    assert M.GAIT_CLASSES[int(intact["gait_class_pre"])] == "tripod"
    assert M.GAIT_CLASSES[int(intact["gait_class_end"])] == "tripod"
    np.testing.assert_allclose(
        np.asarray(intact["alpha_pre"]), 0.1 + 0.01 * np.arange(N6), rtol=1e-5
    )
    np.testing.assert_allclose(np.asarray(intact["duty_pre"]), np.arange(12, 23, 2) / 27, rtol=1e-5)
    assert not bool(intact["fell"]) and not bool(intact["diverged"])
    # "no amputation" may also be passed as the horizon or the last record's time
    for horizon in (DURATION, DURATION - DT):
        same = fn(synthetic_trial("tripod", np.inf), horizon, jnp.zeros(N6, bool))
        for key, val in intact.items():
            np.testing.assert_array_equal(np.asarray(same[key]), np.asarray(val), err_msg=key)

    amp = fn(synthetic_trial("tripod", 10.0, yaw=1.0), 10.0, jnp.asarray(ACTIVE_AFTER))
    np.testing.assert_allclose(float(amp["speed_pre"]), 0.3, rtol=1e-3)
    np.testing.assert_allclose(float(amp["speed_end"]), 0.1, rtol=1e-3)
    assert float(amp["gait_time"]) == 0.0
    # in phase (not a gait) for 2 s after the amputation, then a wave: re-adapted at 2 s, up to
    # ceil(0.05 W) records early (pairs switching by pi, see test_in_phase_then_trot...)
    assert 2.0 - 2 * DT - 1e-4 <= float(amp["readapt_time"]) <= 2.0 + 1e-4
    assert M.GAIT_CLASSES[int(amp["gait_class_pre"])] == "tripod"
    assert M.GAIT_CLASSES[int(amp["gait_class_end"])] == "wave_forward"
    np.testing.assert_allclose(np.asarray(amp["alpha_end"]), 0.2 + 0.02 * np.arange(N6), rtol=1e-5)
    assert np.all(np.asarray(amp["rel_strength_end"])[4] == 0)

    flat = fn(synthetic_trial("in_phase", np.inf), jnp.inf, jnp.ones(N6, bool))
    assert float(flat["gait_time"]) == np.inf
    assert M.GAIT_CLASSES[int(flat["gait_class_end"])] == "in_phase"


def test_trial_metrics_vmap_equals_single_calls():
    specs = [("tripod", np.inf), ("tripod", 10.0), ("in_phase", 12.0)]
    recs = [synthetic_trial(kind, ta) for kind, ta in specs]
    t_amp = jnp.asarray([ta for _, ta in specs], jnp.float32)
    active = jnp.asarray([np.ones(N6, bool), ACTIVE_AFTER, ACTIVE_AFTER])
    batch = jax.tree.map(lambda *x: jnp.stack(x), *recs)
    fn = metrics6
    batched = jax.jit(jax.vmap(fn))(batch, t_amp, active)
    single = jax.jit(fn)
    for b, rec in enumerate(recs):
        one = single(rec, t_amp[b], active[b])
        for key, val in one.items():
            np.testing.assert_allclose(
                np.asarray(batched[key][b]), np.asarray(val), atol=1e-5, err_msg=key
            )
