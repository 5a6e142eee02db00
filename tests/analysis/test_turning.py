"""mjx_legs.analysis.turning on synthetic trials with known asymmetries; the ablation's cells."""

import numpy as np
import pytest

from mjx_legs.analysis import turning
from mjx_legs.core import controller as ctl
from mjx_legs.study import turning as ablation
from tests.signals import DT, OMEGA, PI, times


def synthetic(t, offsets, *, amp=(1.0, 1.0), alpha=(0.02, 0.02), duty=(0.5, 0.5), turn=0.0):
    """One 4-legged trial: CPG phases ``OMEGA t + offsets`` (L1, L2, R1, R2), left and right
    amplitudes ``amp``, alphas ``alpha`` and duty factors ``duty``; turning at ``turn``
    [rad/s]. Returns the arguments of window_measures."""
    theta = OMEGA * t[:, None] + np.asarray(offsets)[None, :]
    side = np.array([0, 0, 1, 1])
    a = np.asarray(amp)[side]
    o = np.stack([a * np.cos(-theta), a * np.sin(-theta)], -1)  # advancing phase = theta
    contact = np.mod(theta, 2 * PI) / (2 * PI) < np.asarray(duty)[side]  # stance: duty
    load = contact * 1.0
    yaw = np.angle(np.exp(1j * (0.2 + turn * t)))
    alphas = np.broadcast_to(np.asarray(alpha)[side], theta.shape)
    return o, contact, load, yaw, alphas


def test_a_symmetric_trot_has_no_asymmetry():
    t = times(12.0)
    m = turning.window_measures(*synthetic(t, [0, PI, PI, 0]), DT)
    assert m["t_end"].tolist() == pytest.approx([3, 6, 9, 12], abs=DT)
    for name in ("turn", "chirality", "alpha_lr", "cpg_amp_lr", "tc_command_lr", "duty_lr"):
        np.testing.assert_allclose(m[name], 0.0, atol=1e-6, err_msg=name)
    assert np.isnan(m["slip_lr"]).all() and np.isnan(m["body_bend"]).all()  # no qpos given


def test_each_left_right_asymmetry_has_its_sign():
    t = times(12.0)
    lead = 0.4  # each left leg leads its partner by half a cycle minus 0.4 rad
    args = synthetic(
        t, [0, PI, PI + lead, lead], amp=(1.0, 0.8), alpha=(0.03, 0.02), duty=(0.6, 0.5),
        turn=np.radians(10.0),
    )  # fmt: skip
    m = turning.window_measures(*args, DT)
    # sin(theta_L - theta_R) = sin(-(pi + lead)) = sin(lead)
    np.testing.assert_allclose(m["chirality"], np.sin(lead), atol=1e-6)
    np.testing.assert_allclose(m["alpha_lr"], 0.01, atol=1e-9)
    np.testing.assert_allclose(m["cpg_amp_lr"], 0.2, atol=1e-6)
    assert (m["tc_command_lr"] > 0).all()  # the larger CPG swings its leg further
    np.testing.assert_allclose(m["duty_lr"], 0.1, atol=0.02)
    np.testing.assert_allclose(m["turn"][1:], 10.0 * 3.0, rtol=1e-4)  # 10 deg/s for 3 s, left
    total = np.degrees(np.unwrap(args[3])[-1 - (t.size % 81)] - np.unwrap(args[3])[0])
    np.testing.assert_allclose(m["turn"].sum(), total, rtol=1e-4)  # the windows add up


def test_tc_commands_follow_the_controller():
    t = times(2.0)
    o = synthetic(t, [0, PI, PI, 0])[0]
    cmd = turning.tc_commands(o)
    psi = 0.0
    for k in range(t.size):  # the controller's own post-processing, leg L1
        psi, c = ctl.motor_commands(o[k, 0], psi)
        np.testing.assert_allclose(cmd[k, 0], float(c[0]), atol=1e-5)


def test_body_bend_signs_and_the_mirror():
    # a joint on a child segment in front of its parent (joint at x < 0 of the child) bends
    # the front left with a positive yaw; one behind, with a negative yaw
    np.testing.assert_array_equal(turning.bend_signs([-0.175, 0.175]), [1.0, -1.0])
    t = times(6.0)
    o, contact, load, yaw, alpha = synthetic(t, [0, PI, PI, 0])
    mirror = o[:, [2, 3, 0, 1]], contact[:, [2, 3, 0, 1]], load, -yaw, alpha
    a = turning.window_measures(o, contact, load, yaw, alpha, DT)
    b = turning.window_measures(*mirror, DT)
    for name in ("turn", "chirality", "duty_lr"):  # mirror-odd: the sign flips
        np.testing.assert_allclose(a[name], -b[name], atol=1e-6, err_msg=name)


def test_correlations_find_the_measure_that_follows_the_turn():
    rng = np.random.default_rng(0)
    trials = []
    for _ in range(20):
        turn = rng.normal(0, 20, 10)
        w = {"t_end": np.arange(1, 11) * 3.0, "turn": turn}
        for name in turning.MEASURES:
            w[name] = rng.normal(size=10)
        w["alpha_lr"] = 0.001 * turn + rng.normal(0, 0.002, 10)  # follows the turn
        trials.append(w)
    rows = {r["measure"]: r for r in turning.correlations(trials)}
    assert rows["alpha_lr"]["n"] == 20 * 9  # the first window (ending at 3 s) is left out
    assert rows["alpha_lr"]["lo"] > 0.8 and rows["alpha_lr"]["same_sign"] > 0.8
    assert rows["chirality"]["lo"] < 0 < rows["chirality"]["hi"]  # unrelated: rho near 0


def test_the_ablation_cells():
    studies = ablation.studies((4, 6), trials=32)
    by = {s.name.removeprefix("turning-"): s for s in studies}
    assert list(by) == [c.name for c in ablation.CELLS]
    for s in studies:
        assert s.engine == "c" and s.seed == 0 and s.save_series == -1
    default = by["default"]
    assert by["no_pose_jitter"].joint_jitter == by["no_pose_jitter"].yaw_jitter == 0.0
    assert by["no_noise"].groups[0].noise_std == 0.0 and default.groups[0].noise_std == 0.1
    assert tuple(by["fixed_friction"].friction) == (1.0, 1.0)
    assert by["yaw_locked"].groups[0].model == "lab_yawlock"
    sym = by["symmetric"]
    assert sym.groups[0].trials == ablation.DETERMINISTIC_TRIALS and sym.groups[0].noise_std == 0
    fixed = by["fixed_alpha"].groups[0]
    assert fixed.mode == "fixed" and fixed.alpha_fixed == {4: 0.0258435, 6: 0.0303752}
    with pytest.raises(ValueError, match="robots = \\[12\\]"):
        ablation.studies((12,))
