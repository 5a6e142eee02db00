"""The default physics timestep against a finer one, on the default model.

The default is 8 physics substeps per 1/27 s controller tick (dt = 4.63 ms). With the as-written
model (stiff contacts, position servos) 8 and 16 substeps agreed in speed and gait-formed time.
The default model's soft foot contacts and velocity servos converge slowly in dt. Intact trials
of the 6-legged robot (4 trials, 30 s, seed 0, 2-core CPU; median formed time [s] / mean duty
factor / mean |speed| [m/s]):

    substeps        4                  8 (default)        16
    6 legs     2.1 / 0.51 / 0.40   3.1 / 0.62 / 0.33   4.2 / 0.68 / 0.12

Gait formation (within FORMED_TOL_S) and the duty factor (within DUTY_TOL) agree between 8 and
16 substeps; the speed does not (REPORT.md: not converged, an open numerical issue), so it is
not asserted here. 4 substeps (the nearest to the lab's 0.01 s) differs more: it is not the
default.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_legs.core import robots
from mjx_legs.core import rollout as ro
from mjx_legs.core.trial import make_trial

N_LEGS = 6
TRIALS = 4
FORMED_TOL_S = 1.5  # [s] median gait-formed time, 8 vs 16 substeps (measured: 1.15 s)
DUTY_TOL = 0.1  # mean duty factor, 8 vs 16 substeps (measured: 0.06; 8 vs 4: 0.11)

pytestmark = pytest.mark.slow


def _study(substeps: int) -> dict[str, np.ndarray]:
    """Metrics of TRIALS intact 30 s trials (the study's randomization, keys 0..TRIALS-1)."""
    robot = robots.load_robot(N_LEGS)
    settings = ro.Settings(seconds=30.0, substeps=substeps)
    trial = make_trial(robot, settings)

    base = ro.default_params(robot, joint_jitter=0.02, yaw_jitter=0.05)
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (TRIALS,) + jnp.shape(x)), base)
    keys = jax.random.split(jax.random.key(0), TRIALS)
    metrics = jax.jit(jax.vmap(lambda p, k: trial(p, k)[0]))(params, keys)
    return {k: np.asarray(v) for k, v in metrics.items()}


@pytest.fixture(scope="module")
def default_and_fine():
    return _study(ro.Settings.substeps), _study(2 * ro.Settings.substeps)


def test_default_timestep():
    assert ro.Settings.substeps == 8
    assert ro.Settings().timestep == pytest.approx(1 / 216)


def test_gait_forms_at_the_same_time_with_half_the_timestep(default_and_fine):
    default, fine = default_and_fine
    assert np.isfinite(default["gait_time"]).all() and np.isfinite(fine["gait_time"]).all()
    diff = abs(np.median(default["gait_time"]) - np.median(fine["gait_time"]))
    assert diff <= FORMED_TOL_S, (default["gait_time"], fine["gait_time"])


def test_duty_factor_is_the_same_with_half_the_timestep(default_and_fine):
    default, fine = default_and_fine
    diff = abs(default["duty_end"].mean() - fine["duty_end"].mean())
    assert diff <= DUTY_TOL, (default["duty_end"].mean(1), fine["duty_end"].mean(1))
