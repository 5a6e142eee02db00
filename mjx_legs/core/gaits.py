"""Gait classification (docs/model.md §6, "Gait class" and its table of templates) in pure JAX.

``classify_gait`` names the pattern of ONE relative phase matrix by its nearest phase template:
the matrix is ``(angle, strength)``, each (L, L), from
:func:`mjx_legs.core.metrics.relative_phase_matrix` over a window, and
:func:`mjx_legs.core.metrics.trial_metrics` classifies its "pre" and "end" windows with it. It is
jit- and vmap-able (callers add the trial axis with ``jax.vmap``); the leg count ``n_legs`` and
the lag grid's size are static Python ints, the mask of active legs may be traced. This module
imports no other of mjx_legs: :mod:`mjx_legs.core.metrics` imports it.

Conventions
-----------
Those of :mod:`mjx_legs.core.metrics`:

- Legs are ordered ``[L1, ..., Lk, R1, ..., Rk]`` (k = n_legs / 2), index 1 = front-most
  (``_side_and_segment``: side 0 = left, 1 = right; segment 0 = the front-most pair).
- Phases are advancing phases ``theta`` [rad], which increase in time. ``angle[i, j]`` in
  (-pi, pi] is the circular mean of ``theta_i - theta_j`` (> 0: leg j lags leg i),
  ``strength[i, j]`` in [0, 1] its locking.
- A template is a vector of leg phases ``phi`` (L,) [rad] (a leg with a larger value leads);
  its relative phases are ``phi_i - phi_j``. Its score, in [-1, 1], is the mean over pairs
  i < j of active legs (``upper_pairs``) of ``strength_ij * cos(angle_ij - (phi_i - phi_j))``,
  maximised over the template's variants. The best class wins if its score is above
  MIN_GAIT_SCORE (0.7), otherwise the class is "none".
- Class ids index GAIT_CLASSES (0 = "none"); results files store the ids, with the names in
  this order (``mjx_legs.study.store``, the provenance's ``gait_classes``).

Templates
---------
The table of docs/model.md §6. ``gait_templates`` holds the fixed ones, ``classify_gait`` fits
the waves:

- in_phase (every leg count): all legs together.
- trot (4 legs): L1 with R2, R1 with L2, the two pairs in antiphase.
- bipod (6): {L1, R3}, {L2, R2}, {R1, L3} a third of a cycle apart, in either order.
- tripod (6): {L1, R2, L3} vs {R1, L2, R3} in antiphase.
- wave_forward / wave_backward (>= 6): fitted, not fixed. phi = seg * lag on the left and
  seg * lag + c on the right, lag = theta_behind - theta_front [rad] per neighbour (> 0: the
  wave runs from the hind legs to the front, "forward"). |lag| is fitted on a grid over [0, pi]
  (N_LAG_GRID points over [MIN_WAVE_LAG, pi - MIN_WAVE_LAG], no coarser over the edges), the
  contralateral offset c in closed form; a direction whose best |lag| is outside that band is
  no wave (score -inf), and so is one that some ipsilateral neighbour pair does not step in: a
  pair in phase, or one of the other sign away from pi (``_steps_along``; the wave runs along
  each whole side).
- side_waves_forward / side_waves_backward (>= 6): a metachronal wave on each side, fitted per
  side (``side_waves``): each side's lag fitted on its own and in the band, no neighbour pair in
  phase or running the other way, the sides' relation free; scored by the worse side. Read only
  where no other class scores above MIN_GAIT_SCORE (FALLBACK_CLASSES).

So 4 legs have in_phase and trot; 6 legs in_phase, bipod, tripod and the waves; 8 and 20 legs
in_phase and the waves.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

# --- Constants --------------------------------------------------------------------------------

# Gait classes returned by ``classify_gait`` (class id = index).
GAIT_CLASSES = (
    "none",
    "in_phase",
    "trot",
    "bipod",
    "tripod",
    "wave_forward",
    "wave_backward",
    # Appended, so the ids of files written before them keep their meaning.
    "side_waves_forward",
    "side_waves_backward",
)
# The classes that are metachronal waves (docs/model.md §6): claim 2's gait on 8 and 20 legs.
WAVE_CLASSES = ("wave_forward", "wave_backward", "side_waves_forward", "side_waves_backward")
# Classes read only where no other class scores above the threshold: a side-waves pattern is
# a weaker statement than a template of the whole body, which keeps its class.
FALLBACK_CLASSES = ("side_waves_forward", "side_waves_backward")
# A template score is the mean over active pairs of strength * cos(measured - template), in
# [-1, 1]. 0.7 = every pair locked at the gait threshold (strength 0.9) and off by ~40 deg
# (0.9 * cos 39 deg = 0.7); below it the pattern is "none".
MIN_GAIT_SCORE = 0.7
# A wave's per-neighbour lag must lie in [MIN_WAVE_LAG, pi - MIN_WAVE_LAG] (or its negative):
# near 0 it is an in-phase pattern, near pi its direction is undefined (tripod/trot-like). The
# lag is fitted over all of [0, pi] per direction; a direction whose best lag falls outside the
# band is no wave (its score is -inf), and so is a side with a neighbour pair within it of 0
# (those two legs step together: the sequence breaks there).
MIN_WAVE_LAG = np.pi / 8
# Grid points per wave direction inside the band: step (3 pi / 4) / 255 ~ 0.5 deg, so even the
# 20-leg robot's pairs 9 legs apart are off by < 2.5 deg from the best lag. The two edges [0,
# MIN_WAVE_LAG) and (pi - MIN_WAVE_LAG, pi] get points at no coarser a step.
N_LAG_GRID = 256


# --- Active leg pairs -------------------------------------------------------------------------


def upper_pairs(active: jax.Array) -> jax.Array:
    """(L, L) bool: pairs i < j with both legs active; active: (L,) bool (traced ok).

    The pairs a template score averages over, and the pairs the locking rule of
    :func:`mjx_legs.core.metrics.gait_formed_time` judges.
    """
    n = active.shape[0]
    return jnp.asarray(np.triu(np.ones((n, n), bool), 1)) & active[:, None] & active[None, :]


# --- Gait classification ----------------------------------------------------------------------


class GaitClass(NamedTuple):
    """Result of ``classify_gait`` (a pytree, so it batches under vmap)."""

    class_id: jax.Array  # () int32, index into GAIT_CLASSES
    score: jax.Array  # () best template score in [-1, 1] (even if below the threshold)
    scores: jax.Array  # (len(GAIT_CLASSES),); [0] = threshold; -inf: not applicable or no wave
    wave_lag: (
        jax.Array
    )  # () [rad] fitted lag of the better wave (theta_behind - theta_front); NaN < 6 legs
    side_lags: jax.Array  # (2,) [rad] per side (left, right): fitted neighbour lag; NaN < 6 legs


def _side_and_segment(n_legs: int) -> tuple[np.ndarray, np.ndarray]:
    k = n_legs // 2
    side = np.repeat([0, 1], k)  # 0 = left, 1 = right
    seg = np.tile(np.arange(k), 2)  # 0 = front-most pair
    return side, seg


def neighbour_pairs(n_legs: int) -> tuple[np.ndarray, np.ndarray]:
    """Ipsilateral neighbours (static): (front, behind) leg indices, each (2, k - 1), row 0 =
    left, column n = segments n and n + 1 (k = n_legs / 2)."""
    k = n_legs // 2
    front = np.stack([np.arange(k - 1), k + np.arange(k - 1)])
    return front, front + 1


def _neighbour_lags(rel_angle, strength, n_legs, active):
    """Per side (2, k - 1): lag_p = theta_behind - theta_front [rad], its strength, and
    whether both legs are active."""
    front, behind = neighbour_pairs(n_legs)
    return -rel_angle[front, behind], strength[front, behind], active[front] & active[behind]


def _steps_along(lag, ok, sign, min_wave_lag):
    """(2,) bool per side: every active neighbour pair (lag, ok: (2, k - 1)) is a step in the
    direction ``sign`` (+1 / -1, (2,) or ()): not in phase (|lag| >= min_wave_lag) and, where
    its order is readable (|lag| <= pi - min_wave_lag), of that sign. A pair near pi alternates:
    its order is not read."""
    apart = jnp.abs(lag) >= min_wave_lag
    readable = jnp.abs(lag) <= np.pi - min_wave_lag
    agree = ~readable | (jnp.sign(lag) == jnp.reshape(sign, (-1, 1)))
    return jnp.all(~ok | (apart & agree), axis=1)


def side_waves(
    rel_angle: jax.Array,
    strength: jax.Array,
    n_legs: int,
    active: jax.Array,
    min_wave_lag: float = MIN_WAVE_LAG,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """A metachronal wave on each side, fitted per side on its neighbour pairs (docs/model.md
    §6, "Metachronal wave").

    rel_angle, strength: (L, L) as in ``classify_gait``; active: (L,) bool (traced ok). A side's
    neighbour pairs are the pairs of ``neighbour_pairs`` with both legs active; pair p has lag
    ``lag_p = theta_behind - theta_front = -rel_angle[front, behind]`` and strength ``s_p``.

    Returns (score (2,), lag (2,) [rad], direction (2,) int32), per side (left, right):
      score = max over lag of mean_p s_p cos(lag_p - lag) = |mean_p s_p e^{i lag_p}|, in [0, 1];
      lag = its arg (the side's fitted lag; NaN without a neighbour pair);
      direction = the sign of ``lag`` where the side is a sequence of steps: ``|lag|`` in
        [min_wave_lag, pi - min_wave_lag] and every pair a step in that direction
        (``_steps_along``: none in phase, none whose order is readable of the other sign); 0
        otherwise or without a pair. +1: each leg steps after the leg behind it, the wave runs
        to the front.
    """
    lag, s, ok = _neighbour_lags(rel_angle, strength, n_legs, active)
    n = jnp.sum(ok, axis=1)
    mean = jnp.sum(jnp.where(ok, s * jnp.exp(1j * lag), 0.0), axis=1) / jnp.maximum(n, 1)
    has = n > 0
    fit = jnp.where(has, jnp.angle(mean), jnp.nan)
    sign = jnp.sign(fit)
    in_band = (jnp.abs(fit) >= min_wave_lag) & (jnp.abs(fit) <= np.pi - min_wave_lag)
    steps = _steps_along(lag, ok, sign, min_wave_lag)
    direction = jnp.where(has & in_band & steps, sign, 0)
    return jnp.abs(mean), fit.astype(jnp.float32), direction.astype(jnp.int32)


def gait_templates(n_legs: int) -> dict[str, np.ndarray]:
    """Fixed phase templates per class for ``n_legs`` (static): name -> (variants, L) [rad].

    Template phases are advancing phases (leg with a larger value leads). Only classes that apply
    to ``n_legs`` are present; waves are fitted separately (see ``classify_gait``).
    """
    out = {"in_phase": np.zeros((1, n_legs))}
    pi = np.pi
    if n_legs == 4:
        # [L1, L2, R1, R2]: diagonal pairs L1-R2 and R1-L2 together, pairs in antiphase.
        out["trot"] = np.array([[0, pi, pi, 0]])
    if n_legs == 6:
        # [L1, L2, L3, R1, R2, R3]; groups A = {L1, R3}, B = {L2, R2}, C = {R1, L3} a third of a
        # cycle apart. The two orderings (A, B, C) and (A, C, B) are each other's mirror image;
        # cyclic shifts are global phase shifts.
        g = 2 * pi / 3
        out["bipod"] = np.array([[0, g, 2 * g, 2 * g, g, 0], [0, -g, -2 * g, -2 * g, -g, 0]])
        # {L1, R2, L3} vs {R1, L2, R3} in antiphase (mirror-symmetric).
        out["tripod"] = np.array([[0, pi, 0, pi, 0, pi]])
    return out


def classify_gait(
    rel_angle: jax.Array,
    strength: jax.Array,
    n_legs: int,
    active: jax.Array,
    *,
    min_score: float = MIN_GAIT_SCORE,
    min_wave_lag: float = MIN_WAVE_LAG,
    n_lag_grid: int = N_LAG_GRID,
) -> GaitClass:
    """Nearest phase template of a relative phase matrix (docs/model.md §6 gait types).

    rel_angle, strength: (L, L) from ``relative_phase_matrix``; n_legs: static int (= L);
    active: (L,) bool (traced ok) — only pairs of active legs count, so after an amputation every
    template is scored on the remaining legs.

    Score of a template with leg phases phi (L,): mean over active pairs i < j of
    ``strength_ij * cos(rel_angle_ij - (phi_i - phi_j))``, maximised over the template's
    variants. Templates by leg count:
      - in_phase (all): all legs together.
      - trot (4): L1 with R2, R1 with L2, the two pairs in antiphase.
      - bipod (6): {L1, R3}, {L2, R2}, {R1, L3} a third of a cycle apart, either ordering.
      - tripod (6): {L1, R2, L3} vs {R1, L2, R3} in antiphase.
      - wave_forward / wave_backward (>= 6): phi = seg * lag on the left, seg * lag + c on the
        right (seg = 0 at the front). lag = theta_behind - theta_front per neighbour; lag > 0: each
        leg lags the leg behind it, the wave runs from the hind legs to the front ("forward",
        millipede-like); lag < 0: "backward". |lag| is fitted on a grid over [0, pi] per
        direction, the contralateral offset c in closed form. A direction counts only if its
        best |lag| lies in [min_wave_lag, pi - min_wave_lag] (``n_lag_grid`` points there):
        direction is undefined near 0 and pi, so a pattern that fits best there (in phase or
        left-right alternating along each side, tripod/trot-like) is no wave, and that wave's
        score is -inf; so is a direction that some active neighbour pair does not step in
        (``_steps_along``: a pair in phase, or one whose order is readable of the other sign).
        ``wave_lag`` is the better direction's best lag even then.
      - side_waves_forward / side_waves_backward (>= 6): both sides carry a wave of that
        direction by ``side_waves`` (each its own lag, the sides' relation free); score = the
        worse side's score. These FALLBACK_CLASSES win only where every other class scores
        <= ``min_score``.
    The best class wins if its score > ``min_score``, otherwise "none" (class 0). ``score`` is
    the winning class's score, for "none" the best score of any class; ``side_lags`` (2,) [rad]
    the two sides' fitted lags (``side_waves``; NaN for a side without an active neighbour pair
    and below 6 legs).
    """
    side, seg = _side_and_segment(n_legs)
    pairs = upper_pairs(active)
    n_pairs = jnp.maximum(jnp.sum(pairs), 1)
    m = jnp.where(pairs, strength * jnp.exp(1j * rel_angle), 0.0)  # (L, L) complex

    def template_score(phi: np.ndarray) -> jax.Array:
        rot = jnp.asarray(np.exp(-1j * (phi[:, :, None] - phi[:, None, :])), jnp.complex64)
        return jnp.max(jnp.real(jnp.sum(m * rot, axis=(1, 2)))) / n_pairs

    templates = gait_templates(n_legs)
    neg_inf = jnp.array(-jnp.inf, jnp.float32)
    scores = {name: template_score(phi) for name, phi in templates.items()}

    wave_lag = jnp.array(jnp.nan, jnp.float32)
    side_lags = jnp.full(2, jnp.nan, jnp.float32)
    if n_legs >= 6:
        band = np.linspace(min_wave_lag, np.pi - min_wave_lag, n_lag_grid)
        step = (np.pi - 2 * min_wave_lag) / max(n_lag_grid - 1, 1)
        # [0, min_wave_lag) and its mirror (pi - min_wave_lag, pi]: the band's points unchanged.
        edge = np.linspace(0.0, min_wave_lag, int(np.ceil(min_wave_lag / step)) + 1)[:-1]
        lags = np.concatenate([edge, band, np.pi - edge[::-1]])
        in_band = np.zeros(lags.size, bool)
        in_band[edge.size : edge.size + n_lag_grid] = True
        in_band = jnp.asarray(in_band)
        dseg = (seg[:, None] - seg[None, :]).astype(np.float64)
        same = jnp.asarray(side[:, None] == side[None, :])
        # pairs i < j on different sides have i left, j right: template = dseg * lag - c, and
        # max over c of Re(e^{ic} sum m e^{-i dseg lag}) is |sum m e^{-i dseg lag}|.
        # a wave runs along each whole side: every active neighbour pair steps in its direction
        ipsi_lag, _, ipsi_ok = _neighbour_lags(rel_angle, strength, n_legs, active)
        side_score, side_lags, direction = side_waves(
            rel_angle, strength, n_legs, active, min_wave_lag
        )
        best, fit = {}, {}
        for name, sign in (("wave_forward", 1.0), ("wave_backward", -1.0)):
            rot = np.exp(-1j * dseg[None] * (sign * lags)[:, None, None])  # (grid, L, L)
            rot = jnp.asarray(rot, jnp.complex64)
            terms = m[None] * rot  # (grid, L, L)
            ipsi = jnp.real(jnp.sum(jnp.where(same, terms, 0.0), axis=(1, 2)))
            contra = jnp.abs(jnp.sum(jnp.where(same, 0.0, terms), axis=(1, 2)))
            s = (ipsi + contra) / n_pairs
            k = jnp.argmax(s)
            fit[name] = s[k]
            along = jnp.all(_steps_along(ipsi_lag, ipsi_ok, sign, min_wave_lag))
            scores[name] = jnp.where(in_band[k] & along, s[k], -jnp.inf)
            best[name] = sign * jnp.asarray(lags, jnp.float32)[k]
        wave_lag = jnp.where(
            fit["wave_forward"] >= fit["wave_backward"],
            best["wave_forward"],
            best["wave_backward"],
        )
        # both sides must run the same way; the class scores its worse side
        worse = jnp.min(side_score)
        for name, sign in (("side_waves_forward", 1), ("side_waves_backward", -1)):
            scores[name] = jnp.where(jnp.all(direction == sign), worse, -jnp.inf)

    vec = jnp.stack(
        [jnp.array(min_score, jnp.float32)]
        + [scores.get(name, neg_inf).astype(jnp.float32) for name in GAIT_CLASSES[1:]]
    )
    # the whole-body templates first; the fallback classes only where none of them wins
    fallback = jnp.asarray(np.isin(GAIT_CLASSES, FALLBACK_CLASSES))
    first = jnp.argmax(jnp.where(fallback, -jnp.inf, vec))
    class_id = jnp.where(first == 0, jnp.argmax(vec), first).astype(jnp.int32)
    return GaitClass(
        class_id=class_id,
        score=jnp.where(class_id == 0, jnp.max(vec[1:]), vec[class_id]),
        scores=vec,
        wave_lag=wave_lag,
        side_lags=side_lags,
    )
