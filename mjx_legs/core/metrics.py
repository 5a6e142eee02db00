"""Per-trial metrics (docs/model.md §6) as pure JAX functions.

Every function is written for ONE trial and is jit- and vmap-able; callers add the trial axis
with ``jax.vmap``. Times, windows and leg masks may be traced; window lengths counted in records
(``window``, ``hold_records``, ``n_legs``) are static Python ints.

Here: phases and locking, the gait-formed and re-adaptation times, the window metrics (speed,
relative phases, duty factor, converged alpha), the failure flags, and ``trial_metrics``, which
gathers them all. The gait class of a window's relative phase matrix (the phase templates,
``GAIT_CLASSES``, ``classify_gait``) lives in :mod:`mjx_legs.core.gaits`, with the active-pair
mask ``upper_pairs`` that the locking rule shares; this module imports it, never the reverse.

Conventions
-----------
- Legs are ordered ``[L1, ..., Lk, R1, ..., Rk]`` (k = n_legs / 2), index 1 = front-most.
  Left = +y, forward = +x.
- Recorded signals of one trial, ``T`` records at a constant interval ``dt_rec`` [s]:
  ``t`` (T,) [s], ``o`` (T, L, 2) CPG outputs in [-1, 1], ``contact`` (T, L) bool,
  ``pos`` (T, 3) [m] body position (world), ``yaw`` (T,) [rad] body heading,
  ``up_z`` (T,) z-component of the body up vector, ``alpha`` (T, L).
- Phase: the study's oscillator phase is ``cpg_phase(o) = atan2(o2, o1)``; with the lab's weights it
  DECREASES in time. All lag and direction logic uses the advancing phase
  ``theta = -atan2(o2, o1)``, which increases in time. "Leg j lags leg i by d" means
  ``theta_i - theta_j = d (mod 2 pi)``.
- Relative phase matrices are indexed ``[i, j]`` and hold the circular mean of
  ``exp(1j * (theta_i - theta_j))``: angle ``A[i, j]`` > 0 means leg j lags leg i.
- Times are matched to records with a half-record tolerance: a time ``s`` refers to the record
  nearest to it (see ``_first_index_at``); ``+inf`` means "after the last record".
- "Never" (no gait formed) is ``+inf``: medians and "fraction formed = isfinite" stay meaningful,
  a censored trial sorts last. ``NaN`` means "not applicable" (e.g. re-adaptation time of a
  trial without amputation).
"""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_legs.core import gaits

# --- Constants --------------------------------------------------------------------------------

CYCLE_S = 1.0 / 1.4  # docs/model.md §1: the study walks at 1.4 Hz.
LOCK_THRESHOLD = 0.9  # docs/model.md §6: pairwise locking index >= 0.9 ...
LOCK_CYCLES = 2.0  # ... over about 2 cycles ...
HOLD_S = 3.0  # ... held for 3 s.
# Below this CPG amplitude |o| the phase atan2(o2, o1) is unreliable (the oscillator grows from a
# 0.01 bias at the start, docs/model.md §1). Unreliable records contribute zero to locking means.
MIN_AMP = 0.1
# A locked pattern is a gait only if some active pair's mean relative phase is further than this
# from 0: all legs locked in phase (what alpha = 0 gives, study claim 6) is not a gait. pi/4 = an
# eighth of a cycle, well outside the scatter of a locked in-phase pattern and well inside the
# smallest template offset (a third of a cycle, bipod).
MIN_SPREAD = np.pi / 4
# Upright threshold: the robot fell if its up vector tilts more than 60 deg (up_z < cos 60 deg).
FALL_UP_Z = 0.5
# [s] between the samples of a trial's heading track (``heading_track``): fine enough to see
# when a robot turns during the 30 s, coarse enough to store for every trial.
HEADING_TRACK_S = 1.0
# Steady-state averaging window: "converged alpha" = mean over the last 3 s before the
# amputation and at the end (about 4 cycles). Speed, duty factor and phases use the same window.
STEADY_S = 3.0


def window_records(dt_rec: float, cycles: float = LOCK_CYCLES, cycle_s: float = CYCLE_S) -> int:
    """Locking window in records: ``cycles`` CPG cycles of ``cycle_s`` [s] at ``dt_rec`` [s].

    2 cycles at 1.4 Hz with 27 Hz records -> 39 records.
    """
    return max(1, int(round(cycles * cycle_s / dt_rec)))


def hold_records(dt_rec: float, hold_s: float = HOLD_S) -> int:
    """Hold duration in records: ``hold_s`` [s] at ``dt_rec`` [s] (3 s at 27 Hz -> 81)."""
    return max(1, int(round(hold_s / dt_rec)))


# --- Time indexing ----------------------------------------------------------------------------


def _first_index_at(t: jax.Array, time) -> jax.Array:
    """Index of the first record at or after ``time`` with a half-record tolerance.

    For a time within the record span this is the record nearest to it. Returns 0 for times
    before the first record and T (one past the last) for times after it (e.g. +inf).
    t: (T,) [s], constant interval; time: () [s], may be traced.
    """
    half = 0.5 * (t[1] - t[0])
    return jnp.sum(t < jnp.asarray(time, t.dtype) - half).astype(jnp.int32)


def _nearest_index(t: jax.Array, time) -> jax.Array:
    """Record nearest to ``time`` (clipped into [0, T-1]). t: (T,) [s]; time: () [s]."""
    return jnp.clip(_first_index_at(t, time), 0, t.shape[0] - 1)


def _window_mask(t: jax.Array, t_start, t_end) -> jax.Array:
    """(T,) bool: records from the one nearest t_start to the one nearest t_end, inclusive."""
    k = jnp.arange(t.shape[0])
    return (k >= _first_index_at(t, t_start)) & (k <= _first_index_at(t, t_end))


def _masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of x (T, ...) over records where mask (T,) is true; NaN for an empty window."""
    w = mask.astype(x.dtype).reshape(mask.shape + (1,) * (x.ndim - 1))
    n = jnp.sum(mask)
    return jnp.where(n > 0, jnp.sum(w * x, axis=0) / jnp.maximum(n, 1), jnp.nan)


# --- Phase ------------------------------------------------------------------------------------


def cpg_phase(o: jax.Array) -> jax.Array:
    """the study's oscillator phase ``atan2(o2, o1)``: (T, L, 2) -> (T, L) [rad] in (-pi, pi].

    With the lab's CPG weights this angle decreases in time (clockwise rotation).
    """
    return jnp.arctan2(o[..., 1], o[..., 0])


def advancing_phase(o: jax.Array) -> jax.Array:
    """Advancing phase ``theta = -atan2(o2, o1)``: (T, L, 2) -> (T, L) [rad], increases in time."""
    return -cpg_phase(o)


def cpg_amplitude(o: jax.Array) -> jax.Array:
    """CPG amplitude ``|o|``: (T, L, 2) -> (T, L); phase unreliable where < MIN_AMP."""
    return jnp.linalg.norm(o, axis=-1)


def _unit_phasors(theta: jax.Array, valid: jax.Array | None) -> jax.Array:
    """exp(1j theta) (T, L), zeroed where the phase is not valid."""
    z = jnp.exp(1j * theta)
    return z if valid is None else jnp.where(valid, z, 0.0)


def windowed_phase_coherence(
    theta: jax.Array, window: int, valid: jax.Array | None = None
) -> jax.Array:
    """Trailing-window mean of ``exp(1j (theta_i - theta_j))``.

    theta: (T, L) [rad] advancing phase. window: records (static int). valid: (T, L) bool or
    None; records where either leg's phase is invalid contribute 0. The sum over the window
    [t - window + 1, t] is always divided by ``window`` (records before the start count as
    invalid), so ``|result| <= fraction of valid records``: a window with a few unreliable
    records can still pass the lock threshold, one with many cannot.

    Returns (T, L, L) complex; ``angle`` is the mean relative phase (A[t, i, j] > 0: leg j lags
    leg i), ``abs`` the locking index. Uses a cumulative sum over time: O(T L^2), no loop over
    the window.
    """
    z = _unit_phasors(theta, valid)
    pair = z[:, :, None] * jnp.conj(z)[:, None, :]  # (T, L, L)
    csum = jnp.cumsum(pair, axis=0)
    # csum[t] - csum[t - window]; before the start the cumulative sum is 0.
    lagged = jnp.concatenate([jnp.zeros((window,) + pair.shape[1:], pair.dtype), csum[:-window]])
    return (csum - lagged[: csum.shape[0]]) / window


def locking_index(theta: jax.Array, window: int, valid: jax.Array | None = None) -> jax.Array:
    """Pairwise locking index ``R_ij(t) = |trailing-window mean of exp(i(theta_i - theta_j))|``.

    theta: (T, L) [rad]; window: records (static int, about 2 cycles: ``window_records``);
    valid: optional (T, L) bool (see ``windowed_phase_coherence``). Returns (T, L, L) in [0, 1].
    The first ``window - 1`` records have incomplete windows and are biased low.
    """
    return jnp.abs(windowed_phase_coherence(theta, window, valid))


# --- Gait-formed time -------------------------------------------------------------------------


def gait_formed_time(
    theta: jax.Array,
    amp: jax.Array,
    t: jax.Array,
    active: jax.Array,
    t_from,
    window: int,
    hold_records: int,
    *,
    threshold: float = LOCK_THRESHOLD,
    min_spread: float = MIN_SPREAD,
    min_amp: float = MIN_AMP,
    t_until=jnp.inf,
) -> jax.Array:
    """First time a non-trivial gait is locked among the active legs and stays locked.

    theta: (T, L) [rad] advancing phase; amp: (T, L) CPG amplitude |o|; t: (T,) [s];
    active: (L,) bool (traced ok); t_from, t_until: () [s] (traced ok); window, hold_records:
    records (static ints; ``window_records(dt)``, ``hold_records(dt)``).

    Rule. A record k is *locked* when, over its trailing window [k - window + 1, k]:
      - every pair of active legs has locking index >= ``threshold`` (phases with amp <
        ``min_amp`` count as unlocked, see ``windowed_phase_coherence``), and
      - the pattern is not the trivial in-phase one: at least one active pair's mean relative
        phase |angle| > ``min_spread`` [rad].
    The gait is formed at the first k such that records k .. k + hold_records - 1 are all locked,
    the first window starts at or after ``t_from`` (so re-adaptation uses post-amputation data
    only) and the last record of the hold is before ``t_until``. ``min_spread < 0`` disables the
    in-phase exclusion (e.g. to accept two remaining legs locked in phase after an amputation).

    Returns () [s]: the time of the first record of the first locked window, ``t[k - window +
    1]`` — when the locked stretch began (>= t_from). Re-adaptation time after an amputation is
    this minus the amputation time. ``+inf`` when never (also with fewer than 2 active legs).
    Memory: O(window L^2) per trial (``lock_flags``).
    """
    ok = lock_flags(
        theta, amp >= min_amp, gaits.upper_pairs(active)[None], window, threshold, min_spread
    )[0]
    return formed_time_from_flags(ok, t, t_from, window, hold_records, t_until)


def lock_flags(
    theta: jax.Array,
    valid: jax.Array,
    pairs: jax.Array,
    window: int,
    threshold: float = LOCK_THRESHOLD,
    min_spread: float = MIN_SPREAD,
) -> jax.Array:
    """Per pair set and record: locked, not in phase, and at least one pair to judge.

    theta: (T, L) [rad]; valid: (T, L) bool; pairs: (S, L, L) bool, S sets of pairs judged
    together (e.g. all legs, and the legs left after an amputation); window: records (static).
    Returns (S, T) bool: ``gait_formed_time``'s per-record condition for each set.

    Same windowed means as ``windowed_phase_coherence`` (sum over the trailing window, divided
    by ``window``), but one record at a time in a ``lax.scan`` that keeps only the last
    ``window`` pair products: memory O(window L^2) per trial instead of O(T L^2) for each of
    the (T, L, L) arrays a whole-series computation keeps live.
    """
    z = _unit_phasors(theta, valid)  # (T, L)
    n_legs = z.shape[1]

    def step(buf, x):
        k, zk = x
        buf = buf.at[k % window].set(zk[:, None] * jnp.conj(zk)[None, :])
        coh = jnp.sum(buf, axis=0) / window  # (L, L)
        locked = jnp.all(jnp.where(pairs, jnp.abs(coh) >= threshold, True), axis=(1, 2))
        spread = jnp.any(jnp.where(pairs, jnp.abs(jnp.angle(coh)) > min_spread, False), (1, 2))
        return buf, locked & spread & jnp.any(pairs, axis=(1, 2))

    buf = jnp.zeros((window, n_legs, n_legs), z.dtype)
    _, ok = jax.lax.scan(step, buf, (jnp.arange(z.shape[0]), z))
    return ok.T


def formed_time_from_flags(
    ok: jax.Array, t: jax.Array, t_from, window: int, hold_records: int, t_until=jnp.inf
) -> jax.Array:
    """``gait_formed_time`` from its per-record condition ``ok`` (T,) bool (``lock_flags``)."""
    n_t = ok.shape[0]
    # held[k]: ok over records k .. k + hold - 1, from a cumulative count (c[k] = sum ok[:k]).
    count = jnp.concatenate([jnp.zeros(1, jnp.int32), jnp.cumsum(ok.astype(jnp.int32))])
    k = jnp.arange(n_t)
    end = k + hold_records  # one past the hold's last record
    held = (end <= n_t) & (count[jnp.minimum(end, n_t)] - count[k] == hold_records)
    start = k - window + 1  # first record of k's trailing window
    eligible = (
        held
        & (start >= _first_index_at(t, t_from))
        & (end <= _first_index_at(t, t_until))
        & (start >= 0)
    )
    first = jnp.argmax(eligible)
    return jnp.where(jnp.any(eligible), t[jnp.maximum(first - window + 1, 0)], jnp.inf)


# --- Window metrics ---------------------------------------------------------------------------


def forward_speed(pos: jax.Array, yaw0, t: jax.Array, t_start, t_end) -> jax.Array:
    """Speed along a fixed heading between two records [m/s].

    pos: (T, 3) [m] body position; yaw0: () [rad] heading that defines "forward" (the caller
    chooses; ``trial_metrics`` uses the heading at the first record of the trial, the
    study's "initial heading"); t: (T,) [s]; t_start, t_end: () [s] (traced ok), matched to
    the nearest records.
    Returns (displacement(i_end) - displacement(i_start)) . (cos yaw0, sin yaw0) / elapsed time;
    NaN if both times map to the same record.
    """
    i0, i1 = _nearest_index(t, t_start), _nearest_index(t, t_end)
    heading = jnp.stack([jnp.cos(yaw0), jnp.sin(yaw0)])
    along = jnp.dot(pos[i1, :2] - pos[i0, :2], heading)
    elapsed = t[i1] - t[i0]
    return jnp.where(elapsed > 0, along / jnp.where(elapsed > 0, elapsed, 1.0), jnp.nan)


def walking_speed(pos: jax.Array, yaw: jax.Array, t: jax.Array, t_start, t_end) -> jax.Array:
    """Mean velocity along the body's own current heading over a window [m/s].

    pos: (T, 3) [m] body position; yaw: (T,) [rad] its heading; t: (T,) [s]; t_start, t_end:
    () [s] (traced ok), matched to the nearest records. Each step between consecutive records
    of the window is projected on the heading halfway through it (the circular mean of its two
    ends), and the projections are summed and divided by the elapsed time: a robot that walks
    forward while it turns walks forward. NaN if both times map to the same record.
    """
    i0, i1 = _nearest_index(t, t_start), _nearest_index(t, t_end)
    step = pos[1:, :2] - pos[:-1, :2]  # (T-1, 2)
    mid = jnp.angle(jnp.exp(1j * yaw[1:]) + jnp.exp(1j * yaw[:-1]))
    along = jnp.sum(step * jnp.stack([jnp.cos(mid), jnp.sin(mid)], axis=-1), axis=-1)
    k = jnp.arange(along.shape[0])
    total = jnp.sum(jnp.where((k >= i0) & (k < i1), along, 0.0))
    elapsed = t[i1] - t[i0]
    return jnp.where(elapsed > 0, total / jnp.where(elapsed > 0, elapsed, 1.0), jnp.nan)


def turn_rate(yaw: jax.Array, t: jax.Array, t_start, t_end) -> jax.Array:
    """Mean rate of turning over a window [deg/s], > 0 to the left (counter-clockwise from above).

    yaw: (T,) [rad] heading; t: (T,) [s]; t_start, t_end: () [s], nearest records. The heading
    is unwrapped between consecutive records (a step of less than pi each); NaN for an empty
    window.
    """
    i0, i1 = _nearest_index(t, t_start), _nearest_index(t, t_end)
    dyaw = jnp.angle(jnp.exp(1j * (yaw[1:] - yaw[:-1])))
    k = jnp.arange(dyaw.shape[0])
    total = jnp.sum(jnp.where((k >= i0) & (k < i1), dyaw, 0.0))
    elapsed = t[i1] - t[i0]
    rate = jnp.degrees(total) / jnp.where(elapsed > 0, elapsed, 1.0)
    return jnp.where(elapsed > 0, rate, jnp.nan)


def unwrapped_heading(yaw: jax.Array) -> jax.Array:
    """Heading relative to the first record, unwrapped: yaw (T,) [rad] -> (T,) [rad].

    Each step between consecutive records is taken as the shorter way round (less than pi), so
    a robot that turns a full circle reads 2 pi, not 0; > 0 to the left.
    """
    dyaw = jnp.angle(jnp.exp(1j * (yaw[1:] - yaw[:-1])))
    return jnp.concatenate([jnp.zeros(1, dyaw.dtype), jnp.cumsum(dyaw)])


def heading_track_index(n_records: int, dt_rec: float, every_s: float = HEADING_TRACK_S):
    """(K,) int: the records of a heading track, the first record and then the records nearest
    to every ``every_s`` [s] after it (static: ``n_records`` records ``dt_rec`` [s] apart)."""
    span = (n_records - 1) * dt_rec
    k = np.arange(int(np.floor(span / every_s + 1e-9)) + 1)
    return np.minimum(np.round(k * every_s / dt_rec).astype(np.int64), n_records - 1)


def relative_phase_matrix(
    theta: jax.Array,
    t: jax.Array,
    active: jax.Array,
    t_start,
    t_end,
    valid: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Circular mean relative phase over a time window.

    theta: (T, L) [rad] advancing phase; t: (T,) [s]; active: (L,) bool; t_start, t_end: () [s]
    (records nearest to them, inclusive); valid: optional (T, L) bool (e.g. amp >= MIN_AMP);
    invalid records contribute 0 and the mean divides by the window's record count.

    Returns (angle, strength), each (L, L): angle [rad] in (-pi, pi] of the mean of
    exp(1j (theta_i - theta_j)) (> 0: leg j lags leg i), strength its modulus in [0, 1].
    Pairs with an inactive leg get angle 0 and strength 0.
    """
    w = _window_mask(t, t_start, t_end)
    z = _unit_phasors(theta, valid) * w[:, None]
    m = jnp.einsum("ti,tj->ij", z, jnp.conj(z)) / jnp.maximum(jnp.sum(w), 1)
    both = active[:, None] & active[None, :]
    return jnp.where(both, jnp.angle(m), 0.0), jnp.where(both, jnp.abs(m), 0.0)


def duty_factor(contact: jax.Array, t: jax.Array, t_start, t_end) -> jax.Array:
    """Stance fraction per leg over a window: contact (T, L) bool, t (T,) [s] -> (L,) in [0, 1].

    Records nearest t_start .. nearest t_end, inclusive; NaN for an empty window.
    """
    return _masked_mean(contact.astype(jnp.float32), _window_mask(t, t_start, t_end))


def window_mean(x: jax.Array, t: jax.Array, t_start, t_end) -> jax.Array:
    """Mean of x (T, ...) over records nearest t_start .. nearest t_end (e.g. converged alpha)."""
    return _masked_mean(x, _window_mask(t, t_start, t_end))


# --- Failure flags ----------------------------------------------------------------------------


def fell(up_z: jax.Array, threshold: float = FALL_UP_Z) -> jax.Array:
    """() bool: the body's up_z (T,) dropped below ``threshold`` (cos 60 deg) at any record."""
    return jnp.any(up_z < threshold)


def diverged(*signals: jax.Array) -> jax.Array:
    """() bool: any NaN or inf in any of the given arrays (e.g. pos (T, 3))."""
    return jnp.any(jnp.stack([jnp.any(~jnp.isfinite(s)) for s in signals]))


# --- All metrics of one trial -----------------------------------------------------------------


def trial_metrics(
    record: dict,
    n_legs: int,
    dt_rec: float,
    amputation_time,
    active_after: jax.Array,
    *,
    cut_time=None,
    steady_s: float = STEADY_S,
    lock_cycles: float = LOCK_CYCLES,
    hold_s: float = HOLD_S,
    min_spread: float = MIN_SPREAD,
    fall_up_z: float = FALL_UP_Z,
) -> dict:
    """All docs/model.md §6 metrics of one trial as a flat dict of arrays.

    record: {"t": (T,) [s], "o": (T, L, 2), "contact": (T, L) bool, "pos": (T, 3) [m],
    "yaw": (T,) [rad], "up_z": (T,), "alpha": (T, L)}; n_legs = L and dt_rec [s] static;
    amputation_time: () [s], traced ok; ``+inf`` or any time at or after the last record (e.g.
    the horizon) means no amputation;
    active_after: (L,) bool, legs still active after the amputation (ignored without one).
    cut_time: () [s], traced ok: the trial's amputation time setting, also where it disables no
    leg (default: amputation_time), for ``alpha_cut``.

    Keyword settings (static): steady_s [s] window length below; lock_cycles, hold_s, min_spread
    as in ``gait_formed_time``; fall_up_z as in ``fell``.

    Windows (each ``n = round(steady_s / dt_rec)`` records, 3 s by default):
      - "pre": the last n records before the amputation; without an amputation, the last n
        records of the trial. All legs active.
      - "end": the last n records of the trial, starting no earlier than the amputation.
        Active legs = active_after if amputated, else all.

    Keys:
      walk_speed_pre, walk_speed_end: () [m/s] walking speed, along the body's current heading
        (``walking_speed``): the study's "average walking speed".
      turn_rate_pre, turn_rate_end: () [deg/s] (``turn_rate``).
      speed_pre, speed_end: () [m/s] net displacement along the heading at the first record,
        per second (``forward_speed``): a robot walking in circles has walk_speed > 0 and
        speed near 0.
      heading_change: () [rad] the heading's change from the first to the last record,
        unwrapped (``unwrapped_heading``: a full circle is 2 pi; > 0 to the left).
      heading_track: (K,) [rad] the unwrapped heading relative to the first record, at the first
        record and every HEADING_TRACK_S after it (``heading_track_index``; K = 30 for 30 s).
      gait_time: () [s] ``gait_formed_time`` from the start with all legs, hold ending before the
        amputation; +inf if never.
      readapt_time: () [s] after the amputation, ``gait_formed_time(active_after, t_from =
        amputation) - amputation_time``; +inf if never, NaN without an amputation.
      alpha_pre, alpha_end: (L,) mean alpha over the windows (converged alpha).
      alpha_cut: (L,) mean alpha over the n records before ``cut_time`` (the last n records if
        it is at or after the last one): for an intact trial, alpha over the window that is
        "pre" for the amputated trials of its group, so that they compare at the same times.
      duty_pre, duty_end: (L,) stance fraction over the windows.
      rel_phase_pre, rel_strength_pre, rel_phase_end, rel_strength_end: (L, L)
        (``relative_phase_matrix``; [rad] and [0, 1]).
      gait_class_pre, gait_class_end: () int32 into ``gaits.GAIT_CLASSES``; gait_score_*: ()
        score; wave_lag_*: () [rad] (:func:`mjx_legs.core.gaits.classify_gait`).
      fell, diverged: () bool over the whole trial (``fell`` on up_z; ``diverged`` on pos, o,
        up_z, alpha).
    """
    t, o, pos = record["t"], record["o"], record["pos"]
    if o.shape[1] != n_legs:
        raise ValueError(f"record has {o.shape[1]} legs, expected {n_legs}")
    theta, amp = advancing_phase(o), cpg_amplitude(o)
    valid = amp >= MIN_AMP
    t_amp = jnp.asarray(amputation_time, t.dtype)
    t_last = t[-1]
    # An amputation at or after the last record (e.g. +inf or the horizon) leaves nothing to
    # measure after it: treated as no amputation.
    amputated = t_amp < t_last - 0.5 * dt_rec
    all_legs = jnp.ones(n_legs, bool)
    active_end = jnp.where(amputated, active_after, all_legs)
    win, hold = window_records(dt_rec, lock_cycles), hold_records(dt_rec, hold_s)

    # Windows: n records ending at the last record before cut ("pre") / the last record ("end").
    span = (round(steady_s / dt_rec) - 1) * dt_rec
    pre_last = jnp.where(amputated, t_amp - dt_rec, t_last)
    pre = (pre_last - span, pre_last)
    end_first = t_last - span
    end = (jnp.where(amputated, jnp.maximum(end_first, t_amp), end_first), t_last)
    t_cut = t_amp if cut_time is None else jnp.asarray(cut_time, t.dtype)
    cut_last = jnp.where(t_cut < t_last - 0.5 * dt_rec, t_cut - dt_rec, t_last)

    rel_pre = relative_phase_matrix(theta, t, all_legs, *pre, valid=valid)
    rel_end = relative_phase_matrix(theta, t, active_end, *end, valid=valid)
    cls_pre = gaits.classify_gait(*rel_pre, n_legs, all_legs)
    cls_end = gaits.classify_gait(*rel_end, n_legs, active_end)

    # Both lock tests (all legs; legs left after the amputation) in one pass over the records.
    pairs = jnp.stack([gaits.upper_pairs(all_legs), gaits.upper_pairs(active_after)])
    ok = lock_flags(theta, valid, pairs, win, min_spread=min_spread)
    t_until = jnp.where(amputated, t_amp, jnp.inf)
    gait_time = formed_time_from_flags(ok[0], t, t[0], win, hold, t_until)
    regait = formed_time_from_flags(ok[1], t, t_amp, win, hold)
    readapt = jnp.where(amputated, regait - t_amp, jnp.nan)

    yaw = record["yaw"]
    heading = unwrapped_heading(yaw)
    return {
        "walk_speed_pre": walking_speed(pos, yaw, t, *pre),
        "walk_speed_end": walking_speed(pos, yaw, t, *end),
        "turn_rate_pre": turn_rate(yaw, t, *pre),
        "turn_rate_end": turn_rate(yaw, t, *end),
        "speed_pre": forward_speed(pos, yaw[0], t, *pre),
        "speed_end": forward_speed(pos, yaw[0], t, *end),
        "heading_change": heading[-1],
        "heading_track": heading[heading_track_index(t.shape[0], dt_rec)],
        "gait_time": gait_time,
        "readapt_time": readapt,
        "alpha_pre": window_mean(record["alpha"], t, *pre),
        "alpha_end": window_mean(record["alpha"], t, *end),
        "alpha_cut": window_mean(record["alpha"], t, cut_last - span, cut_last),
        "duty_pre": duty_factor(record["contact"], t, *pre),
        "duty_end": duty_factor(record["contact"], t, *end),
        "rel_phase_pre": rel_pre[0],
        "rel_strength_pre": rel_pre[1],
        "rel_phase_end": rel_end[0],
        "rel_strength_end": rel_end[1],
        "gait_class_pre": cls_pre.class_id,
        "gait_score_pre": cls_pre.score,
        "wave_lag_pre": cls_pre.wave_lag,
        "gait_class_end": cls_end.class_id,
        "gait_score_end": cls_end.score,
        "wave_lag_end": cls_end.wave_lag,
        "fell": fell(record["up_z"], fall_up_z),
        "diverged": diverged(pos, o, record["up_z"], record["alpha"]),
    }


def rollout_metrics(record, times: np.ndarray, disabled: jax.Array, amputation_time) -> dict:
    """``trial_metrics`` of one :class:`mjx_legs.core.loop.Record`.

    times: (T,) [s] ``settings.record_times()`` (static); disabled: (L,) 1 for amputated legs;
    amputation_time: () [s]. A trial with no disabled leg counts as not amputated.
    """
    disabled = jnp.asarray(disabled) > 0.5
    t_amp = jnp.where(jnp.any(disabled), amputation_time, jnp.inf)
    fields = {k: getattr(record, k) for k in ("o", "contact", "pos", "yaw", "up_z", "alpha")}
    fields["t"] = jnp.asarray(times, jnp.float32)
    dt_rec = float(times[1] - times[0]) if len(times) > 1 else float(times[0])
    return trial_metrics(
        fields, record.o.shape[1], dt_rec, t_amp, ~disabled, cut_time=amputation_time
    )
