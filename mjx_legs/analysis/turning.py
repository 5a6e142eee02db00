"""What makes a robot turn: left-right asymmetries of a trial, window by window, against its turn.

Every robot and controller of mjx_legs is mirror-symmetric (left and right legs are mirror
images, their circuits identical, all legs start in phase), so a robot that turns has broken that
symmetry. This module measures, in consecutive windows of a trial's records, the turn and the
mirror-odd quantities that could produce it or follow from it; each changes sign when left and
right are swapped, so a symmetric gait has all of them at 0:

- ``turn`` [deg]: the heading change over the window, from the record before it (unwrapped;
  > 0 to the left).
- ``chirality``: the mean over contralateral pairs (L_j, R_j) of ``sin`` of their mean relative
  phase ``theta_Lj - theta_Rj`` (advancing phases, :mod:`mjx_legs.core.metrics`). 0 for pairs
  in phase or in antiphase (trot), +-sin(2 pi / 3) for a bipod's front and hind pairs; > 0 when
  each left leg leads its partner by less than half a cycle.
- ``alpha_lr``: mean feedback strength alpha of the left legs minus the right legs: each leg
  learns its own.
- ``cpg_amp_lr``: mean CPG amplitude ``|o|`` left minus right.
- ``tc_command_lr``: the TC command's amplitude (half its range over the window, in the
  command's units of [-1, 1], :func:`mjx_legs.core.controller.motor_commands`) left minus right:
  how far each CPG asks its leg to swing.
- ``duty_lr``: mean duty factor of the left legs minus the right legs.
- ``load_lr``: mean foot load (the error's normalized load, noise included) left minus right.
- with joint positions (``qpos``, C engine): ``stance_sweep_lr`` [rad/s], the mean TC joint
  velocity of a leg in stance, left minus right (how fast the feet push back: a stride measure;
  the leg joints' axes are mirrored so that a positive angle means the same on both sides);
  ``slip_lr`` [m/s], the mean horizontal speed of a foot on the ground, left minus right; and
  ``body_bend`` [rad], the sum of the inter-segment yaw angles, each signed so that > 0 bends
  the front of the body to the left of its rear.

:func:`window_measures` computes them for one trial from plain arrays; :func:`correlations`
relates each to the turn over all windows of many trials (Spearman's rank correlation with its
interval, and how often its sign is the turn's). Conventions: legs ``[L1..Lk, R1..Rk]``,
records ``dt`` [s] apart, ``+y`` left.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import scipy.stats

from mjx_legs.analysis import stats
from mjx_legs.core import controller as ctl
from mjx_legs.core import metrics

WINDOW_S = 3.0  # [s] window length: about 4 CPG cycles, the metrics' steady-state window
# Windows ending at or before this [s] are left out of the correlations: the legs are in phase
# and the CPGs still growing (every trial forms its gait after about 5 s).
SKIP_S = 3.0
# The mirror-odd measures, in table order; those needing joint positions come last.
MEASURES = (
    "chirality", "alpha_lr", "cpg_amp_lr", "tc_command_lr", "duty_lr", "load_lr",
    "stance_sweep_lr", "slip_lr", "body_bend",
)  # fmt: skip
QPOS_MEASURES = ("stance_sweep_lr", "slip_lr", "body_bend")


def _advancing_phase(o: np.ndarray) -> np.ndarray:
    """(T, L, 2) CPG outputs -> (T, L) advancing phase -atan2(o2, o1) [rad]."""
    return -np.arctan2(o[..., 1], o[..., 0])


def _windows(n_records: int, dt: float, window_s: float) -> list[slice]:
    """Consecutive windows of ``window_s`` [s] (the last partial one dropped)."""
    w = max(2, int(round(window_s / dt)))
    return [slice(i, i + w) for i in range(0, n_records - w + 1, w)]


def tc_commands(o: np.ndarray) -> np.ndarray:
    """(T, L, 2) CPG outputs -> (T, L) TC commands in [-1, 1], the controller's post-processing
    (psi = 0.9 o1 + 0.1 psi_prev from psi = 0, TC = 0.7 sin(1.5 psi)) with lift_sign 1."""
    psi = np.zeros(o.shape[:2])
    prev = np.zeros(o.shape[1])
    for k in range(o.shape[0]):
        prev = (1.0 - ctl.PSI_SMOOTHING) * o[k, :, 0] + ctl.PSI_SMOOTHING * prev
        psi[k] = prev
    return ctl.TC_GAIN * np.sin(ctl.TC_FREQ * psi)


def bend_signs(joint_x: np.ndarray) -> np.ndarray:
    """(J,) +1 for an inter-segment joint whose child segment lies in front of its parent, -1
    behind: its yaw angle times this bends the front of the body to the left. joint_x: (J,) [m]
    each joint's position along its child segment (in front of the parent: < 0)."""
    return np.where(np.asarray(joint_x) < 0, 1.0, -1.0)


def foot_positions(model: mujoco.MjModel, qpos: np.ndarray, foot_geoms: np.ndarray) -> np.ndarray:
    """(T, L, 3) [m] world positions of the foot geoms ``foot_geoms`` (L,) for qpos (T, nq)."""
    data = mujoco.MjData(model)
    out = np.empty((qpos.shape[0], len(foot_geoms), 3))
    for k, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out[k] = data.geom_xpos[foot_geoms]
    return out


def window_measures(
    o: np.ndarray,
    contact: np.ndarray,
    load: np.ndarray,
    yaw: np.ndarray,
    alpha: np.ndarray,
    dt: float,
    *,
    tc: np.ndarray | None = None,
    feet: np.ndarray | None = None,
    body_yaw: np.ndarray | None = None,
    window_s: float = WINDOW_S,
) -> dict[str, np.ndarray]:
    """The turn and the mirror-odd measures of one trial, per window (module docstring).

    o: (T, L, 2) CPG outputs; contact: (T, L) bool; load: (T, L); yaw: (T,) [rad]; alpha:
    (T, L); dt [s].
    With joint positions: tc (T, L) [rad] TC angles, feet (T, L, 3) [m] foot positions (world),
    body_yaw (T, J) [rad] inter-segment yaw angles already signed by :func:`bend_signs`.
    Returns ``t_end`` [s] (each window's last record time, records at (k + 1) dt), ``turn``
    and every measure as (W,) arrays; the joint-position measures NaN without them.
    """
    n_t, n_legs = contact.shape
    k = n_legs // 2
    left, right = slice(0, k), slice(k, n_legs)
    theta = _advancing_phase(o)
    z = np.exp(1j * (theta[:, left] - theta[:, right]))  # (T, k) contralateral phasors
    heading = np.asarray(metrics.unwrapped_heading(yaw))
    amp = np.linalg.norm(o, axis=-1)
    cmd = tc_commands(o)
    on = contact.astype(float)
    dtc = np.gradient(tc, dt, axis=0) if tc is not None else None
    if feet is not None:
        vel = np.linalg.norm(np.gradient(feet[..., :2], dt, axis=0), axis=-1)  # (T, L)
        stance = contact & np.roll(contact, 1, 0) & np.roll(contact, -1, 0)  # whole steps
    out = {name: [] for name in ("t_end", "turn", *MEASURES)}
    nan = math.nan

    def lr(x, w):  # left-legs mean minus right-legs mean of x (T, L) over mask w (T, L)
        num = np.where(w, x, 0.0).sum(0)
        den = w.sum(0)
        per_leg = np.where(den > 0, num / np.maximum(den, 1), np.nan)
        return float(np.nanmean(per_leg[left]) - np.nanmean(per_leg[right]))

    for s in _windows(n_t, dt, window_s):
        out["t_end"].append((s.stop) * dt)
        # from the record before the window, so that the windows' turns add up to the trial's
        out["turn"].append(math.degrees(heading[s.stop - 1] - heading[max(s.start - 1, 0)]))
        out["chirality"].append(float(np.mean(np.sin(np.angle(z[s].mean(0))))))
        out["alpha_lr"].append(float(alpha[s, left].mean() - alpha[s, right].mean()))
        out["cpg_amp_lr"].append(float(amp[s, left].mean() - amp[s, right].mean()))
        half_range = 0.5 * np.ptp(cmd[s], axis=0)
        out["tc_command_lr"].append(float(half_range[left].mean() - half_range[right].mean()))
        out["duty_lr"].append(float(on[s, left].mean() - on[s, right].mean()))
        out["load_lr"].append(float(load[s, left].mean() - load[s, right].mean()))
        c = contact[s]
        out["stance_sweep_lr"].append(lr(dtc[s], c) if dtc is not None else nan)
        out["slip_lr"].append(lr(vel[s], stance[s]) if feet is not None else nan)
        out["body_bend"].append(float(body_yaw[s].sum(1).mean()) if body_yaw is not None else nan)
    return {name: np.asarray(v, float) for name, v in out.items()}


def correlations(windows: list[dict[str, np.ndarray]], skip_s: float = SKIP_S) -> list[dict]:
    """Each measure against the turn over the windows of many trials (one dict per measure).

    windows: :func:`window_measures` of each trial; windows ending at or before ``skip_s`` [s] are
    left out. Per measure: ``n`` windows, Spearman's ``rho`` with its 95 % interval (Fisher's z
    with the Bonett-Wright standard error, sqrt((1 + rho^2 / 2) / (n - 3))), and
    ``same_sign``, the fraction of windows turning more than 5 deg whose measure has the turn's
    sign, with its Wilson interval.
    """
    cat = {k: np.concatenate([w[k] for w in windows]) for k in windows[0]}
    keep = cat["t_end"] > skip_s + 1e-9
    turn = cat["turn"][keep]
    rows = []
    for name in MEASURES:
        x = cat[name][keep]
        ok = np.isfinite(x) & np.isfinite(turn)
        row = {"measure": name, "n": int(ok.sum())}
        if row["n"] < 4 or np.ptp(x[ok]) == 0:
            rows.append(row | {"rho": math.nan, "lo": math.nan, "hi": math.nan})
            continue
        rho = float(scipy.stats.spearmanr(x[ok], turn[ok]).statistic)
        se = math.sqrt((1 + rho**2 / 2) / (row["n"] - 3))
        zr = math.atanh(max(min(rho, 1 - 1e-12), -1 + 1e-12))
        z = scipy.stats.norm.ppf(0.5 + stats.CONFIDENCE / 2)
        row |= {"rho": rho, "lo": math.tanh(zr - z * se), "hi": math.tanh(zr + z * se)}
        turning = ok & (np.abs(turn) > 5.0)
        agree = int(np.sum(np.sign(x[turning]) == np.sign(turn[turning])))
        row["same_sign"] = agree / max(int(turning.sum()), 1)
        row["same_sign_lo"], row["same_sign_hi"] = stats.proportion_ci(agree, int(turning.sum()))
        row["n_turning"] = int(turning.sum())
        rows.append(row)
    return rows
