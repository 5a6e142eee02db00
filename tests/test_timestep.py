"""The chosen physics settings give the science of a finer timestep.

The default is 8 physics substeps per 1/27 s controller tick (dt = 4.63 ms). Halving dt (16
substeps) must leave the study's observables where they were, within stated tolerances: the
gait still forms, at about the same time, and the robot walks forward at about the same speed.

Tolerances, from an intact study on the 2-core CPU (16 trials per robot, 30 s, seed 0;
median gait-formed time [s] / mean forward speed over the last 3 s [m/s]):

    substeps        4              8 (default)      16
    4 legs    12.2 / +0.009   12.6 / +0.004   11.9 / -0.002
    6 legs     7.8 / +0.252    7.4 / +0.137    7.8 / +0.119
    8 legs     8.8 / +0.113    8.3 / +0.085    8.5 / +0.109

Gait formation is insensitive to the timestep; speed is not: 4 substeps (dt 9.3 ms) nearly
doubles the 6-legged robot's speed, while 8 and 16 agree to 0.02 m/s (about one trial-to-trial
standard deviation). Hence the default of 8, and these bounds for 4 trials of the 6-legged
robot: median formed time within FORMED_TOL_S, mean speed within SPEED_TOL (4 substeps would
fail it by 0.1 m/s).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_legs import metrics, robots
from mjx_legs import rollout as ro

N_LEGS = 6
TRIALS = 4
FORMED_TOL_S = 1.5  # [s] median gait-formed time, 8 vs 16 substeps (measured: 0.4 s)
SPEED_TOL = 0.05  # [m/s] mean speed, 8 vs 16 substeps (measured: 0.018; 8 vs 4: 0.115)

pytestmark = pytest.mark.slow


def _study(substeps: int) -> dict[str, np.ndarray]:
    """Metrics of TRIALS intact 30 s trials (the study's randomization, keys 0..TRIALS-1)."""
    robot = robots.load_robot(N_LEGS)
    settings = ro.Settings(seconds=30.0, substeps=substeps)
    rollout = ro.make_rollout(robot, settings)
    times = settings.record_times()

    def trial(p, key):
        rec = rollout(p, key)
        return metrics.rollout_metrics(rec, times, p.disabled, p.amputation_time)

    base = ro.default_params(robot, joint_jitter=0.02, yaw_jitter=0.05)
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (TRIALS,) + jnp.shape(x)), base)
    keys = jax.random.split(jax.random.key(0), TRIALS)
    return {k: np.asarray(v) for k, v in jax.jit(jax.vmap(trial))(params, keys).items()}


@pytest.fixture(scope="module")
def default_and_fine():
    return _study(ro.Settings.substeps), _study(2 * ro.Settings.substeps)


def test_default_timestep_is_the_study_setting():
    assert ro.Settings.substeps == 8
    assert ro.Settings().timestep == pytest.approx(1 / 216)


def test_gait_forms_at_the_same_time_with_half_the_timestep(default_and_fine):
    default, fine = default_and_fine
    assert np.isfinite(default["gait_time"]).all() and np.isfinite(fine["gait_time"]).all()
    diff = abs(np.median(default["gait_time"]) - np.median(fine["gait_time"]))
    assert diff <= FORMED_TOL_S, (default["gait_time"], fine["gait_time"])


def test_speed_is_the_same_with_half_the_timestep(default_and_fine):
    default, fine = default_and_fine
    assert (default["speed_end"] > 0).all() and (fine["speed_end"] > 0).all()
    diff = abs(default["speed_end"].mean() - fine["speed_end"].mean())
    assert diff <= SPEED_TOL, (default["speed_end"], fine["speed_end"])
