"""mjx_legs.core.mjcf: the generated models, committed files, layouts and contacts."""

import mujoco
import numpy as np
import pytest

from mjx_legs.core import bodies, mjcf, robots
from mjx_legs.core.robots import COMMITTED_LAYOUTS, DEFAULT_BODY, STUDY_ROBOTS

# (legs, body, pairs per segment) of every committed model file.
COMMITTED = [(n, b, None) for b in robots.COMMITTED_BODIES for n in STUDY_ROBOTS] + [
    (n, DEFAULT_BODY, pairs) for n, pairs in COMMITTED_LAYOUTS
]


@pytest.mark.parametrize("n, body, pairs", COMMITTED)
def test_committed_model_matches_generator(n, body, pairs):
    path = robots.model_path(n, body, pairs)
    assert path.read_text() == mjcf.generate_mjcf(n, body, pairs), (
        f"{path} is stale: run `python -m mjx_legs.core.robots` to regenerate"
    )


def test_model_files_of_layouts():
    assert robots.model_path(8, "lab", 1) == robots.model_path(8) == robots.MODELS_DIR / "legs8.xml"
    assert robots.model_path(8, "lab", 2).name == "legs8-pairs2.xml"
    assert (
        robots.model_path(20, "as_written", 1) == robots.MODELS_DIR / "as_written/legs20-pairs1.xml"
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


@pytest.mark.parametrize(
    "n, pairs, segments", [(8, 2, 2), (20, 1, 10), (8, 1, 4), (20, 2, 5), (4, 2, 1)]
)
def test_layout_of_a_model(n, pairs, segments):
    """pairs_per_segment chooses the layout; legs stay L1..Lk, R1..Rk front to back."""
    assert mjcf.layout(n, pairs) == mjcf.Layout(n, segments, pairs)
    r = robots.load_robot(n, DEFAULT_BODY, pairs)
    m = r.mj_model
    assert (r.n_segments, r.pairs_per_segment, m.nu, m.nsensor) == (segments, pairs, 3 * n, n)
    assert len([j for j in range(m.njnt) if m.joint(j).name.startswith("seg")]) == 2 * (
        segments - 1
    )
    k = n // 2
    for seg in range(segments):
        on_it = sorted(
            m.body(b).name[:-5] for b in range(m.nbody)
            if m.body(b).name.endswith("_coxa") and m.body_parentid[b] == m.body(f"seg{seg}").id
        )  # fmt: skip
        legs = range(seg * pairs + 1, (seg + 1) * pairs + 1)
        assert on_it == sorted([f"L{i}" for i in legs] + [f"R{i}" for i in legs])
    assert m.body(r.root_body).name == f"seg{segments // 2}"
    assert r.leg_names == robots.leg_names(n) and len(r.leg_names) == 2 * k


def test_a_segment_weighs_the_same_whatever_its_legs():
    # The lab's segments carry one box of one mass however many legs they carry.
    box = bodies.LAB_BODY.segment_mass
    eight, twenty = robots.load_robot(8), robots.load_robot(20)
    np.testing.assert_allclose(
        eight.total_mass - robots.load_robot(8, "lab", 2).total_mass, 2 * box
    )
    np.testing.assert_allclose(
        robots.load_robot(20, "lab", 1).total_mass - twenty.total_mass, 5 * box
    )


@pytest.mark.parametrize("n, pairs", [(6, 2), (8, 3), (8, 0), (8, True), (20, "2")])
def test_bad_layouts_are_refused(n, pairs):
    with pytest.raises(ValueError, match=f"pairs_per_segment={pairs!r} does not divide"):
        robots.load_robot(n, DEFAULT_BODY, pairs)


@pytest.mark.parametrize("n, pairs", [(n, None) for n in STUDY_ROBOTS] + list(COMMITTED_LAYOUTS))
def test_leg_one_is_the_front_leg(n, pairs):
    r = robots.load_robot(n, DEFAULT_BODY, pairs)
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
