"""mjx_legs.core.metrics (phases, locking, gait-formed time, window metrics, trial metrics) on
synthetic signals with known answers."""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_legs.core import gaits as G
from mjx_legs.core import metrics as M
from tests.signals import DT, OMEGA, PI, TRIPOD, TROT, locked, outputs, times, wave_offsets

WIN = M.window_records(DT)  # 39 records = 2 cycles
HOLD = M.hold_records(DT)  # 81 records = 3 s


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
    pairs = jnp.stack([G.upper_pairs(jnp.asarray(a)) for a in (active, after)])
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


def walking_speed_reference(pos, yaw, t, i0, i1):
    """Plain numpy, one step at a time: each step between records i0 .. i1 projected on the
    heading halfway through it (its start plus half the wrapped turn), summed, per second."""
    total = 0.0
    for k in range(i0, i1):
        half = yaw[k] + 0.5 * np.angle(np.exp(1j * (yaw[k + 1] - yaw[k])))
        step = pos[k + 1, :2] - pos[k, :2]
        total += step[0] * np.cos(half) + step[1] * np.sin(half)
    return total / (t[i1] - t[i0])


def turn_rate_reference(yaw, t, i0, i1):
    """Plain numpy: the unwrapped heading's change from record i0 to i1 [deg] per second."""
    unwrapped = np.unwrap(yaw.astype(np.float64))
    return np.degrees(unwrapped[i1] - unwrapped[i0]) / (t[i1] - t[i0])


def track(t, heading, speed, lateral=0.0):
    """Body positions (T, 3) [m] and headings (T,) [rad, wrapped to (-pi, pi]] of a robot whose
    heading is ``heading`` (T,) [rad] and which moves ``speed`` [m/s] along its heading and
    ``lateral`` [m/s] to its left (each () or (T-1,) per step): each step taken along the
    heading halfway through it."""
    mid = 0.5 * (heading[1:] + heading[:-1])
    speed, lateral = (np.asarray(x, float)[..., None] for x in (speed, lateral))
    step = (speed * np.stack([np.cos(mid), np.sin(mid)], 1)
            + lateral * np.stack([-np.sin(mid), np.cos(mid)], 1)) * np.diff(t)[:, None]  # fmt: skip
    xy = np.array([1.0, -2.0]) + np.concatenate([np.zeros((1, 2)), np.cumsum(step, 0)])
    pos = np.concatenate([xy, np.full((t.size, 1), 0.3)], 1).astype(np.float32)
    return pos, np.angle(np.exp(1j * heading)).astype(np.float32)


def window_values(pos, yaw, t, i0, i1):
    """(walking speed, net speed along yaw[0], turn rate) of records i0 .. i1, through jit."""
    args = (jnp.asarray(t), t[i0], t[i1])
    walk = jax.jit(M.walking_speed)(jnp.asarray(pos), jnp.asarray(yaw), *args)
    net = jax.jit(M.forward_speed)(jnp.asarray(pos), yaw[0], *args)
    turn = jax.jit(M.turn_rate)(jnp.asarray(yaw), *args)
    return float(walk), float(net), float(turn)


def test_walking_speed_and_turn_rate_on_a_circle():
    # 0.2 m/s around a circle at 0.5 rad/s (radius 0.4 m), left and right: one full lap from
    # record 27 on, the heading wrapping through +-pi on the way
    t = times(20.0)
    v, w = 0.2, 0.5
    i0 = 27
    i1 = i0 + round(2 * PI / w / DT)  # one lap, to the nearest record
    for sign in (1, -1):
        pos, yaw = track(t, 2.0 + sign * w * t, v)
        walk, net, turn = window_values(pos, yaw, t, i0, i1)
        np.testing.assert_allclose(walk, v, rtol=1e-3)  # walking at its speed all along
        np.testing.assert_allclose(walk, walking_speed_reference(pos, yaw, t, i0, i1), rtol=1e-4)
        assert abs(net) < 2e-3  # back where it started: no net displacement
        np.testing.assert_allclose(turn, sign * np.degrees(w), rtol=1e-4)  # > 0: to the left
        np.testing.assert_allclose(turn, turn_rate_reference(yaw, t, i0, i1), rtol=1e-4)


def test_heading_change_is_unwrapped_and_tracked_every_second():
    # two and a half laps to the right, then straight on: the heading change is -5 pi (a
    # wrapped difference would read pi, i.e. half a turn the other way); the heading track is
    # the same unwrapped heading at the first record and every second after it
    t = times(30.0)
    w = -5 * PI / 20.0  # [rad/s] for the first 20 s
    heading = 0.3 + w * np.minimum(t - t[0], 20.0)
    _, yaw = track(t, heading, 0.2)
    unwrapped = np.unwrap(yaw.astype(np.float64)) - yaw[0]  # the numpy reference
    got = jax.jit(M.unwrapped_heading)(jnp.asarray(yaw))
    np.testing.assert_allclose(got, unwrapped, atol=2e-5)
    np.testing.assert_allclose(float(got[-1]), -5 * PI, rtol=1e-5)
    idx = M.heading_track_index(t.size, DT)
    assert idx.size == 30 and idx[0] == 0  # 0 .. 29 s after the first record, 30 s in all
    np.testing.assert_allclose(t[idx] - t[0], np.arange(30), atol=DT / 2)
    record = {
        "t": jnp.asarray(t), "yaw": jnp.asarray(yaw), "pos": jnp.zeros((t.size, 3)),
        "o": jnp.asarray(outputs(np.zeros((t.size, 4)) + OMEGA * t[:, None])),
        "contact": jnp.zeros((t.size, 4), bool), "up_z": jnp.ones(t.size),
        "alpha": jnp.zeros((t.size, 4)),
    }  # fmt: skip
    m = M.trial_metrics(record, 4, DT, jnp.inf, jnp.ones(4, bool))
    np.testing.assert_allclose(float(m["heading_change"]), -5 * PI, rtol=1e-5)
    np.testing.assert_allclose(m["heading_track"], unwrapped[idx], atol=2e-5)


def test_alpha_cut_is_the_amputated_trials_pre_window_also_without_an_amputation():
    # alpha rising linearly in time on every leg: alpha_cut is its mean over the 3 s before the
    # trial's amputation time setting, the same window as an amputated trial's alpha_pre, even
    # where no leg is disabled; at or past the last record it is the last 3 s
    t = times(30.0)
    n = t.size
    record = {
        "t": jnp.asarray(t), "yaw": jnp.zeros(n), "pos": jnp.zeros((n, 3)),
        "o": jnp.asarray(outputs(np.zeros((n, 4)) + OMEGA * t[:, None])),
        "contact": jnp.zeros((n, 4), bool), "up_z": jnp.ones(n),
        "alpha": jnp.asarray(np.repeat(t[:, None], 4, 1)),
    }  # fmt: skip
    legs = jnp.ones(4, bool)
    intact = M.trial_metrics(record, 4, DT, jnp.inf, legs, cut_time=15.0)
    amputated = M.trial_metrics(record, 4, DT, 15.0, legs.at[0].set(False))
    np.testing.assert_allclose(intact["alpha_cut"], amputated["alpha_pre"], rtol=1e-6)
    before = (t < 15.0 - DT / 2) & (t > 12.0 - DT / 2)  # the 81 records before 15 s
    np.testing.assert_allclose(intact["alpha_cut"], t[before].mean(), rtol=1e-5)
    np.testing.assert_allclose(intact["alpha_pre"], intact["alpha_end"])  # no amputation: end
    late = M.trial_metrics(record, 4, DT, jnp.inf, legs, cut_time=40.0)
    np.testing.assert_allclose(late["alpha_cut"], late["alpha_end"], rtol=1e-6)


def test_walking_speed_along_a_rotated_heading_ignores_sideways_drift():
    # straight along psi with a sideways drift; psi = pi puts the heading on the wrap, where
    # a small sway makes the recorded yaw jump between +pi and -pi every few records
    t = times(6.0)
    v, lateral = 0.25, 0.1
    i0, i1 = 27, 4 * 27
    for psi in (0.7, PI):
        sway = 0.02 * np.sin(2 * PI * 1.4 * t)
        pos, yaw = track(t, psi + sway, v, lateral)
        walk, net, turn = window_values(pos, yaw, t, i0, i1)
        np.testing.assert_allclose(walk, v, rtol=1e-3)
        np.testing.assert_allclose(walk, walking_speed_reference(pos, yaw, t, i0, i1), rtol=1e-4)
        np.testing.assert_allclose(turn, turn_rate_reference(yaw, t, i0, i1), atol=1e-3)
        assert abs(turn) < 0.5  # sways, does not turn [deg/s]
        np.testing.assert_allclose(net, v, rtol=2e-2)  # straight: the net speed agrees


def test_walking_backward_is_negative():
    t = times(6.0)
    i0, i1 = 27, 4 * 27
    for w in (0.0, 0.5):  # straight, and backing up while turning left
        pos, yaw = track(t, -1.2 + w * t, -0.15)
        walk, _, turn = window_values(pos, yaw, t, i0, i1)
        np.testing.assert_allclose(walk, -0.15, rtol=1e-3)
        np.testing.assert_allclose(walk, walking_speed_reference(pos, yaw, t, i0, i1), rtol=1e-4)
        np.testing.assert_allclose(turn, np.degrees(w), rtol=1e-4, atol=1e-4)


def test_window_of_one_record_is_nan():
    t = times(6.0)
    pos, yaw = track(t, 0.3 + 0.5 * t, 0.2)
    walk, net, turn = window_values(pos, yaw, t, 54, 54)
    assert np.isnan(walk) and np.isnan(net) and np.isnan(turn)
    # times within half a record of one another map to the same record
    args = (jnp.asarray(t), 2.0, 2.0 + 0.4 * DT)
    assert np.isnan(float(M.walking_speed(jnp.asarray(pos), jnp.asarray(yaw), *args)))
    assert np.isnan(float(M.turn_rate(jnp.asarray(yaw), *args)))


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


def synthetic_trial(kind: str, t_amp: float, yaw: float = 0.0, turn: float = 0.0):
    """6-legged record: tripod (or in phase), optional amputation of R2 at t_amp, after which the
    remaining legs are in phase for 2 s and then form a forward wave. The body walks along its
    heading (yaw [rad] at the start, turning ``turn`` [rad/s] to the left) at 0.3 m/s, 0.1 m/s
    after the amputation."""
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
    heading = yaw + turn * t
    pos, _ = track(t, heading, v[:-1])
    alpha_pre = 0.1 + 0.01 * np.arange(N6)
    alpha = np.where(after[:, None], 2 * alpha_pre[None], alpha_pre[None])
    stance = np.array([12, 14, 16, 18, 20, 22])
    contact = (np.arange(t.size)[:, None] % 27) < stance[None]
    rec = {
        "t": t,
        "o": outputs(theta, amp),
        "contact": contact,
        "pos": pos,
        "yaw": np.angle(np.exp(1j * heading)).astype(np.float32),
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
    for key in ("walk_speed_pre", "walk_speed_end", "speed_pre", "speed_end"):
        np.testing.assert_allclose(float(intact[key]), 0.3, rtol=1e-3, err_msg=key)
    assert float(intact["turn_rate_pre"]) == float(intact["turn_rate_end"]) == 0.0
    # amplitude reaches MIN_AMP at 0.08 s (record 3): first window starts at record 0
    assert float(intact["gait_time"]) == 0.0
    assert np.isnan(float(intact["readapt_time"]))
    assert G.GAIT_CLASSES[int(intact["gait_class_pre"])] == "tripod"
    assert G.GAIT_CLASSES[int(intact["gait_class_end"])] == "tripod"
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
    for window, v in (("pre", 0.3), ("end", 0.1)):  # along the heading yaw = 1
        for key in (f"walk_speed_{window}", f"speed_{window}"):
            np.testing.assert_allclose(float(amp[key]), v, rtol=1e-3, err_msg=key)
    assert float(amp["gait_time"]) == 0.0
    # in phase (not a gait) for 2 s after the amputation, then a wave: re-adapted at 2 s, up to
    # ceil(0.05 W) records early (pairs switching by pi, see test_in_phase_then_trot...)
    assert 2.0 - 2 * DT - 1e-4 <= float(amp["readapt_time"]) <= 2.0 + 1e-4
    assert G.GAIT_CLASSES[int(amp["gait_class_pre"])] == "tripod"
    assert G.GAIT_CLASSES[int(amp["gait_class_end"])] == "wave_forward"
    np.testing.assert_allclose(np.asarray(amp["alpha_end"]), 0.2 + 0.02 * np.arange(N6), rtol=1e-5)
    assert np.all(np.asarray(amp["rel_strength_end"])[4] == 0)

    flat = fn(synthetic_trial("in_phase", np.inf), jnp.inf, jnp.ones(N6, bool))
    assert float(flat["gait_time"]) == np.inf
    assert G.GAIT_CLASSES[int(flat["gait_class_end"])] == "in_phase"


def test_trial_metrics_of_a_turning_robot():
    # circling left at 0.4 rad/s: walking at 0.3 m/s (0.1 after the amputation) along its
    # heading, while the net speed along the initial heading is what the circle leaves of it
    turn = 0.4
    fn = jax.jit(metrics6)
    m = fn(synthetic_trial("tripod", 10.0, yaw=-2.0, turn=turn), 10.0, jnp.asarray(ACTIVE_AFTER))
    t = times(DURATION)
    for window, v in (("pre", 0.3), ("end", 0.1)):
        np.testing.assert_allclose(float(m[f"walk_speed_{window}"]), v, rtol=1e-3)
        np.testing.assert_allclose(float(m[f"turn_rate_{window}"]), np.degrees(turn), rtol=1e-3)
        # net speed of a 3 s arc [t0, t1] of the circle, along the initial heading -2.0
        t1 = t[t < 10.0 - DT / 2][-1] if window == "pre" else t[-1]
        t0 = t1 - (round(M.STEADY_S / DT) - 1) * DT
        net = v * (np.sin(turn * t1) - np.sin(turn * t0)) / turn / (t1 - t0)
        np.testing.assert_allclose(float(m[f"speed_{window}"]), net, rtol=1e-2, atol=1e-3)
        assert abs(float(m[f"speed_{window}"]) - v) > 0.2 * v  # not the walking speed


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
