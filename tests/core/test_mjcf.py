"""mjx_legs.core.mjcf: the generated models, committed files, layouts and contacts."""

import mujoco
import numpy as np
import pytest

from mjx_legs.core import bodies, mjcf, robots
from mjx_legs.core.robots import STUDY_ROBOTS


@pytest.mark.parametrize("body", robots.COMMITTED_BODIES)
@pytest.mark.parametrize("n", STUDY_ROBOTS)
def test_committed_model_matches_generator(n, body):
    assert robots.model_path(n, body).read_text() == mjcf.generate_mjcf(n, body), (
        f"{robots.model_path(n, body)} is stale: run `python -m mjx_legs.core.robots` to regenerate"
    )


def test_soft_contact_calibration():
    """The lab body's foot solref gives the lab's ~2000 N/m contact on a standing robot."""
    tc = mjcf.calibrate_foot_timeconst(4, "lab")
    assert tc == pytest.approx(bodies.LAB_BODY.foot_timeconst, rel=0.02)


@pytest.mark.parametrize(
    "n, segments, pairs, nu", [(4, 2, 1, 12), (6, 3, 1, 18), (8, 4, 1, 24), (20, 5, 2, 60)]
)
def test_layouts_of_the_study(n, segments, pairs, nu):
    lay = mjcf.layout(n)
    assert (lay.n_segments, lay.pairs_per_segment) == (segments, pairs)
    r = robots.load_robot(n)
    m = r.mj_model
    assert m.nu == nu == 3 * n
    assert r.n_segments == segments
    assert r.leg_names[0] == "L1" and r.leg_names[n // 2] == "R1"
    # 2-DOF passive body joints, one per neighbouring pair of segments, all limited to the
    # default body's range (the lab's stops at 0.03 rad).
    body_joints = [j for j in range(m.njnt) if m.joint(j).name.startswith("seg")]
    assert len(body_joints) == 2 * (segments - 1)
    lim = bodies.parse_body(robots.DEFAULT_BODY).body_range
    assert lim == 0.03
    np.testing.assert_allclose(m.jnt_range[body_joints], [[-lim, lim]] * len(body_joints))
    assert m.nsensor == n  # one touch sensor per foot


@pytest.mark.parametrize("n", STUDY_ROBOTS)
def test_leg_one_is_the_front_leg(n):
    r = robots.load_robot(n)
    m, d = r.mj_model, mujoco.MjData(r.mj_model)
    d.qpos[:] = r.stand_qpos
    mujoco.mj_kinematics(m, d)
    for side in "LR":
        x = [d.xpos[m.body(f"{side}{i}_coxa").id][0] for i in range(1, n // 2 + 1)]
        assert np.all(np.diff(x) < 0), f"{side} legs must be numbered front (+x) to back"
    y = d.xpos[m.body("L1_coxa").id][1], d.xpos[m.body("R1_coxa").id][1]
    assert y[0] > 0 > y[1], "L legs on the +y side"


def test_twenty_legged_tree_is_shallow():
    # Rooted at the middle segment: depth 3 segments + 3 leg links, not 5 + 3.
    m = robots.load_robot(20).mj_model
    depth = np.zeros(m.nbody, int)
    for b in range(1, m.nbody):
        depth[b] = depth[m.body_parentid[b]] + 1
    assert depth.max() == 6


def test_only_feet_and_segments_touch_the_floor():
    m = robots.load_robot(6).mj_model
    for g in range(m.ngeom):
        name = m.geom(g).name
        colliding = bool(m.geom_contype[g] or m.geom_conaffinity[g])
        assert colliding == (name == "floor" or name.endswith("_foot") or name.startswith("seg"))
    # feet never collide with each other or with segments: only the floor has conaffinity
    assert [m.geom(g).name for g in range(m.ngeom) if m.geom_conaffinity[g]] == ["floor"]
