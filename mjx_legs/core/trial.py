"""One trial: the closed-loop rollout and every metric of its records, as one function.

``trial = make_trial(robot, settings)`` gives ``trial(params, key) -> (metrics, record)`` for a
single trial: :func:`mjx_legs.core.rollout.make_rollout` followed by
:func:`mjx_legs.core.metrics.rollout_metrics` on its records. Callers batch it with
``jax.jit(jax.vmap(trial))``: the study's compiled program
(:func:`mjx_legs.study.compile.program`, which derives each trial's key from its study seed and
index first), ``mjx-legs walk``, the tests and the benchmarks all run this one body.
"""

from __future__ import annotations

from collections.abc import Callable

import jax

from mjx_legs.core import loop as lp
from mjx_legs.core import metrics
from mjx_legs.core import rollout as ro
from mjx_legs.core.robots import Robot, RobotSet


def make_trial(
    robot: Robot | RobotSet, settings: lp.Settings, device: jax.Device | None = None
) -> Callable[[lp.TrialParams, jax.Array], tuple[dict[str, jax.Array], lp.Record]]:
    """``trial(params, key) -> (metrics, record)`` of one trial on ``robot`` under ``settings``.

    metrics: :func:`mjx_legs.core.metrics.rollout_metrics` of the record ({name: array});
    record: the rollout's :class:`mjx_legs.core.loop.Record`. ``device``: where the MJX
    model is placed (default: this process's first local device, as ``make_rollout``).
    Traceable, unbatched: vmap it over trials.
    """
    rollout = ro.make_rollout(robot, settings, device)
    times = settings.record_times()

    def trial(params: lp.TrialParams, key: jax.Array):
        record = rollout(params, key)
        m = metrics.rollout_metrics(record, times, params.disabled, params.amputation_time)
        return m, record

    return trial
