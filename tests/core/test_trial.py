"""mjx_legs.core.trial: a trial's metrics are mjx_legs.core.metrics of its own record."""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_legs.core import metrics
from tests.programs import LOOP_SETTINGS


def test_trial_metrics_are_the_metrics_of_its_record(closed_loop):
    """The shared batch's metrics (computed inside the trial program) against rollout_metrics
    run separately on the records it returned, for intact and amputated rows."""
    names = ("adaptive", "lift", "fix")
    rec = jax.tree.map(lambda *x: jnp.stack(x), *(closed_loop[n][0] for n in names))
    params = [closed_loop["_rows"][n][0] for n in names]
    disabled = jnp.stack([p.disabled for p in params])
    t_amp = jnp.stack([p.amputation_time for p in params])
    times = LOOP_SETTINGS.record_times()
    again = jax.jit(jax.vmap(lambda r, d, t: metrics.rollout_metrics(r, times, d, t)))(
        rec, disabled, t_amp
    )
    for i, name in enumerate(names):
        inside = closed_loop[name][1]
        assert set(inside) == set(again), name
        for k, v in again.items():
            np.testing.assert_allclose(
                np.asarray(v[i]), inside[k], rtol=1e-5, atol=1e-6, err_msg=f"{name}: {k}"
            )
