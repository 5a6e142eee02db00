"""The per-leg controller in plain numpy (float64), written straight from docs/model.md §1.

The one numpy reference of :mod:`mjx_legs.core.controller`: tests/core/test_controller.py
checks the JAX controller against it. The numbers are the model's, written out here, not read
from the controller module, so a changed constant there shows up as a disagreement. Every
function is vectorized over any leading axes: ``a``, ``o`` are (..., 2), every other state field
and input is (...), so the same code runs one leg (shape ()) or trials x legs (N, L).
"""

from __future__ import annotations

import dataclasses

import numpy as np

# docs/model.md §1.1: the CPG's weights w11 = w22 = 1.4, w12 = -w21 = 0.18 + MI, bias 0.01.
MI = 0.34753
W_SELF = 1.4
W_CROSS_BASE = 0.18
CPG_BIAS = 0.01


@dataclasses.dataclass(frozen=True)
class NpControllerParams:
    """The controller's parameters (``ControllerParams``) as Python floats, shared by all legs.

    Defaults are the model's (docs/model.md §1.3, §1.4): As, Af, Bs, Bf, gamma, alpha = Df + Ds.
    """

    a_slow: float = 0.992
    a_fast: float = 0.57
    b_slow: float = 0.0004
    b_fast: float = 0.005
    gamma: float = 0.5
    learn: float = 1.0  # 1: alpha = Df + Ds; 0: alpha = alpha_fixed
    alpha_fixed: float = 0.0
    signed_error: float = 0.0  # 0: e = |F' - F|; 1: e = F - F'
    mi: float = MI
    lift_sign: float = 1.0

    @classmethod
    def of(cls, p) -> NpControllerParams:
        """From ``mjx_legs.core.controller.ControllerParams`` (scalar leaves, any array type)."""
        names = [f.name for f in dataclasses.fields(cls)]
        return cls(**{n: float(np.asarray(getattr(p, n))) for n in names})


@dataclasses.dataclass
class NpLegState:
    """Controller state of any number of legs (float64), fields as in ``LegState``.

    a, o: (..., 2) CPG pre-activations and outputs; psi, ctr_cmd, f_pred, d_fast, d_slow: (...).
    """

    a: np.ndarray
    o: np.ndarray
    psi: np.ndarray
    ctr_cmd: np.ndarray
    f_pred: np.ndarray
    d_fast: np.ndarray
    d_slow: np.ndarray


# --- §1.1 CPG -------------------------------------------------------------------------------


def np_cpg_step(a, o, alpha, load, mi=MI) -> tuple[np.ndarray, np.ndarray]:
    """a(t+1) = W o(t) + b + alpha S(t), S = (-F cos a1, -F sin a2); returns (a, tanh a)."""
    a, o = np.asarray(a, np.float64), np.asarray(o, np.float64)
    w = W_CROSS_BASE + mi
    o1, o2 = o[..., 0], o[..., 1]
    a1 = W_SELF * o1 + w * o2 + CPG_BIAS + alpha * (-load * np.cos(a[..., 0]))
    a2 = -w * o1 + W_SELF * o2 + CPG_BIAS + alpha * (-load * np.sin(a[..., 1]))
    a_next = np.stack([a1, a2], axis=-1)
    return a_next, np.tanh(a_next)


# --- §1.2 Post-processing to joint targets --------------------------------------------------


def np_motor_commands(o, psi_prev, lift_sign: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """o (..., 2), psi(t-1) (...) -> psi (...), commands TC, CTr, FTi (..., 3).

    psi = 0.9 o1 + 0.1 psi(t-1); TC = 0.7 sin(1.5 psi); y = sin(o2) if o2 > 0 else -1;
    CTr = 0.4 y; FTi = 0.2 y (``lift_sign`` -1 flips TC and the lift together).
    """
    o = np.asarray(o, np.float64)
    psi = 0.9 * o[..., 0] + 0.1 * psi_prev
    tc = lift_sign * 0.7 * np.sin(1.5 * psi)
    o2 = lift_sign * o[..., 1]
    y = np.where(o2 > 0.0, np.sin(o2), -1.0)
    return psi, np.stack([tc, 0.4 * y, 0.2 * y], axis=-1)


def np_command_to_angle(cmd, ranges) -> np.ndarray:
    """Commands (..., 3), clipped to [-1, 1] -> angles lo + (cmd + 1) / 2 (hi - lo) [rad]."""
    ranges = np.asarray(ranges, np.float64)
    lo, hi = ranges[:, 0], ranges[:, 1]
    return lo + (np.clip(cmd, -1.0, 1.0) + 1.0) * 0.5 * (hi - lo)


# --- §1.3 Forward model and error; §1.4 dual-rate learner -----------------------------------


def np_expected_contact(ctr_cmd, ctr_prev) -> np.ndarray:
    """G(t) = 1 if CTr(t+1) <= CTr(t) (the command lowers or holds the leg) else 0."""
    return np.where(ctr_cmd <= ctr_prev, 1.0, 0.0)


def np_forward_model_step(f_pred, g, gamma) -> np.ndarray:
    """F'(t+1) = gamma G(t) + (1 - gamma) F'(t)."""
    return gamma * g + (1.0 - gamma) * f_pred


def np_prediction_error(f_pred, load, signed: float = 0.0) -> np.ndarray:
    """e(t) = |F'(t) - F(t)|, or F(t) - F'(t) when ``signed`` is 1."""
    return np.where(signed > 0.5, load - f_pred, np.abs(f_pred - load))


def np_learner_step(d_fast, d_slow, e, p: NpControllerParams) -> tuple[np.ndarray, np.ndarray]:
    """Df(t+1) = Af Df(t) + Bf e(t), Ds(t+1) = As Ds(t) + Bs e(t)."""
    return p.a_fast * d_fast + p.b_fast * e, p.a_slow * d_slow + p.b_slow * e


def np_alpha(s: NpLegState, p: NpControllerParams) -> np.ndarray:
    """alpha = Df + Ds when learning, else the fixed alpha."""
    return np.where(p.learn > 0.5, s.d_fast + s.d_slow, p.alpha_fixed)


# --- One tick (§1.5) --------------------------------------------------------------------------


def np_init_state(*shape: int) -> NpLegState:
    """Legs of ``shape`` (none: one leg) at the study's start: a = o = 0, alpha = 0, F' = 1."""
    o = np.zeros(shape + (2,))
    psi, cmd = np_motor_commands(o, np.zeros(shape))
    return NpLegState(
        a=o.copy(),
        o=o,
        psi=psi,
        ctr_cmd=cmd[..., 1],
        f_pred=np.ones(shape),
        d_fast=np.zeros(shape),
        d_slow=np.zeros(shape),
    )


def np_leg_step(
    s: NpLegState, feedback, load, p: NpControllerParams
) -> tuple[NpLegState, np.ndarray, dict[str, np.ndarray]]:
    """One controller tick of every leg: ``feedback`` F(t) drives the CPG, ``load`` the error.

    Returns (state at t + 1, commands (..., 3), signals alpha, error, expected (...) each).
    """
    alpha = np_alpha(s, p)
    e = np_prediction_error(s.f_pred, load, p.signed_error)
    a, o = np_cpg_step(s.a, s.o, alpha, feedback, p.mi)
    psi, cmd = np_motor_commands(o, s.psi, p.lift_sign)
    # G from the efference copy of the CTr command just issued: it predicts F(t + 1).
    g = np_expected_contact(cmd[..., 1], s.ctr_cmd)
    f_pred = np_forward_model_step(s.f_pred, g, p.gamma)
    d_fast, d_slow = np_learner_step(s.d_fast, s.d_slow, e, p)
    new = NpLegState(
        a=a, o=o, psi=psi, ctr_cmd=cmd[..., 1], f_pred=f_pred, d_fast=d_fast, d_slow=d_slow
    )
    return new, cmd, dict(alpha=alpha, error=e, expected=g)
