"""mjx_legs.core.cengine: the closed loop on MuJoCo's C engine, against the MJX rollout.

The C engine steps float64 physics and runs the MJX rollout's own sensing and control
(``loop.make_loop``), so with the same trial parameters and keys the two engines compute the
same trial up to round-off, until contact chaos amplifies it. The MJX side is the session's
engine program (tests/programs.py: ENGINE_STUDY on 4 legs), run here on the C engine through
the study runner (``engine = "c"``): same table in, same store out.
"""

import dataclasses
import functools

import jax
import mujoco
import numpy as np
import pytest

from mjx_legs.core import cengine, models, robots
from mjx_legs.core import loop as lp
from mjx_legs.core import rollout as ro
from mjx_legs.core import servo as sv
from mjx_legs.study import schema, store, validation
from tests.programs import ENGINE_STUDY, assert_same_results, run_engine

# Ticks over which the engines agree within the tolerances below, with noise (the same draws)
# and the study's randomization: float32 MJX against float64 C physics, 4 legs.
AGREE_TICKS = 10
POS_TOL = 1e-3  # [m] root position
O_TOL = 1e-3  # CPG outputs


@pytest.fixture(scope="module")
def c_results(tmp_path_factory):
    """ENGINE_STUDY on the C engine, loaded."""
    study = dataclasses.replace(ENGINE_STUDY, engine="c")
    return store.load(run_engine(tmp_path_factory.mktemp("c-engine"), study), lazy=False)


def test_same_table_in_same_store_out(engine_reference, c_results):
    mjx, c = engine_reference, c_results
    assert c.attrs["engine"] == "c" and mjx.attrs["engine"] == "mjx"
    assert c.attrs["platform"] == "cpu"
    assert set(c.data_vars) == set(mjx.data_vars)
    assert dict(c.sizes) == dict(mjx.sizes)
    for name, coord in mjx.coords.items():  # every per-trial parameter, leg names, times
        np.testing.assert_array_equal(c[name].values, coord.values, err_msg=name)
    assert c.attrs["run_key"] != mjx.attrs["run_key"], "the engine is part of the run key"


def test_engines_agree_on_the_first_ticks(engine_reference, c_results):
    for k in range(engine_reference.sizes["series"]):
        a, b = engine_reference.isel(series=k), c_results.isel(series=k)
        first = slice(0, AGREE_TICKS)
        np.testing.assert_allclose(b.pos.values[first], a.pos.values[first], atol=POS_TOL)
        np.testing.assert_allclose(b.o.values[first], a.o.values[first], atol=O_TOL)
        np.testing.assert_array_equal(b.active.values, a.active.values)
        # The same noise draws: the load signals agree as closely as the forces do.
        np.testing.assert_allclose(b["load"].values[first], a["load"].values[first], atol=0.05)


def test_results_do_not_depend_on_the_chunking():
    # a position and a velocity servo
    robot = robots.load_set(4, ("as_written", models.DEFAULT_MODEL))
    settings = lp.Settings(seconds=0.2, substeps=8, servo_scheme="implicit")
    p = lp.default_params(robot, joint_jitter=0.02, yaw_jitter=0.05)
    params = jax.tree.map(lambda x: np.stack([x] * 3), p)
    params = dataclasses.replace(
        params, body=np.array([0, 1, 1], np.float32), friction=np.array([0.9, 1.0, 1.1])
    )
    keys = jax.vmap(jax.random.key)(np.arange(3))
    together = cengine.run_trials(robot, settings, params, keys, workers=1)
    for i in range(3):
        one = jax.tree.map(lambda x, i=i: x[i : i + 1], params)
        alone = cengine.run_trials(robot, settings, one, keys[i : i + 1], workers=1)
        for f in dataclasses.fields(alone):
            np.testing.assert_array_equal(
                getattr(alone, f.name)[0], getattr(together, f.name)[i], err_msg=f.name
            )


def test_numpy_servo_matches_the_rollout_servo():
    body = robots.load_robot(4).spec
    servo = sv.ServoParams.of(body)
    rng = np.random.default_rng(0)
    target, q = rng.uniform(-1, 1, (2, 4, 3))
    qd = rng.uniform(-5, 5, (4, 3))
    span = np.array([2.4, 2.6, 1.9])
    for implicit in (True, False):
        law = functools.partial(sv.servo_torque, implicit=implicit)
        want = jax.vmap(law, in_axes=(0, 0, 0, None, None))(target, q, qd, span, servo)
        got = sv.np_servo_torque(target, q, qd, span, jax.tree.map(np.asarray, servo), implicit)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-4)


def test_unknown_engine_is_refused_before_anything_runs():
    with pytest.raises(schema.StudyError, match="engine.*gpu.*mjx, c"):
        validation.validate(dataclasses.replace(ENGINE_STUDY, engine="gpu"))


class _Stop(Exception):
    pass


def test_an_interrupted_c_engine_study_resumes_to_the_same_results(c_results, tmp_path):
    """Finished chunks stay on disk; a rerun runs only the rest and gives the same bits."""
    study = dataclasses.replace(ENGINE_STUDY, engine="c")
    seen = []

    def stop_after_first(n_legs, chunk):
        seen.append(chunk)
        raise _Stop

    with pytest.raises(_Stop):
        run_engine(tmp_path, study, on_chunk=stop_after_first)
    assert seen == [0]
    resumed = []
    path = run_engine(tmp_path, study, on_chunk=lambda n, c: resumed.append(c))
    assert 0 not in resumed and resumed, "the finished chunk is reused, the others run"
    assert_same_results(store.load(path, lazy=False), c_results)


def _legs_front_to_back(robot: robots.Robot, qpos: np.ndarray) -> None:
    """Each side's coxae lie front (+x of the root segment) to back in leg order, L on +y."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    root = d.xmat[robot.root_body].reshape(3, 3)
    local = lambda name: root.T @ (d.xpos[m.body(name).id] - d.xpos[robot.root_body])  # noqa: E731
    k = robot.n_legs // 2
    for side, sign in (("L", 1), ("R", -1)):
        xy = np.array([local(f"{side}{i}_coxa")[:2] for i in range(1, k + 1)])
        assert np.all(np.diff(xy[:, 0]) < 0), f"{robot.label}: {side} legs front to back"
        assert np.all(sign * xy[:, 1] > 0), f"{robot.label}: {side} legs on their side"


def test_models_of_two_layouts_run_together():
    """The default 8-legged robot (4 x 1) and lab_pairs2 (2 x 2) in one call: each trial as
    when its layout runs alone; the legs stay in order front to back after the short trial."""
    n = 8
    layouts = [models.resolve(m).pairs_per_segment for m in ("lab", "lab_pairs2")]
    mixed = robots.load_set(n, [("lab", p) for p in layouts])
    assert [r.n_segments for r in mixed.members] == [4, 2]
    settings = lp.Settings(seconds=0.2, substeps=8, servo_scheme="implicit")
    p = lp.default_params(mixed, joint_jitter=0.02, yaw_jitter=0.05)
    params = jax.tree.map(lambda x: np.stack([x] * 3), p)
    params = dataclasses.replace(params, body=np.array([1, 0, 1], np.float32))
    keys = jax.vmap(jax.random.key)(np.arange(3))
    together = cengine.run_trials(mixed, settings, params, keys, workers=1)
    with pytest.raises(ValueError, match="joint positions"):
        cengine.run_trials(mixed, dataclasses.replace(settings, record_qpos=True), params, keys)
    record_qpos = dataclasses.replace(settings, record_qpos=True)
    for b, robot in enumerate(mixed.members):
        rows = np.flatnonzero(params.body == b)
        one = jax.tree.map(lambda x, rows=rows: x[rows], params)
        one = dataclasses.replace(one, body=np.zeros(len(rows), np.float32))
        alone = cengine.run_trials(robot, record_qpos, one, keys[rows], workers=1)
        for f in dataclasses.fields(alone):
            if f.name != "qpos":
                np.testing.assert_array_equal(
                    getattr(alone, f.name), getattr(together, f.name)[rows], err_msg=f.name
                )
        assert np.all(alone.up_z > 0.99), f"{robot.label} stays upright"
        _legs_front_to_back(robot, alone.qpos[0, -1])


def test_ten_segments_of_one_pair_run_on_the_c_engine():
    robot = robots.load_robot(20, "lab", models.resolve("lab_pairs1").pairs_per_segment)
    assert (robot.n_segments, robot.pairs_per_segment) == (10, 1)
    settings = lp.Settings(seconds=0.2, substeps=8, servo_scheme="implicit", record_qpos=True)
    params = jax.tree.map(lambda x: x[None], lp.default_params(robot, joint_jitter=0.02))
    record = cengine.run_trials(robot, settings, params, jax.random.key(0)[None], workers=1)
    assert np.all(np.isfinite(record.pos)) and np.all(record.up_z > 0.99)
    _legs_front_to_back(robot, record.qpos[0, -1])


def test_one_mjx_program_refuses_two_layouts():
    mixed = robots.load_set(8, ["lab", ("lab", 2)])
    with pytest.raises(ValueError, match=r"one segment layout.*lab \(2 segments x 2 pairs\)"):
        ro.make_rollout(mixed, lp.Settings(seconds=0.2))
