"""mjx_legs.core.bodies: body variants, their names, and the lab body's numbers."""

import numpy as np
import pytest

from mjx_legs.core import bodies, robots


def test_body_variant_names():
    assert bodies.body_ingredients("as_written") == frozenset()
    assert bodies.body_ingredients("lab") == frozenset(bodies.BODY_INGREDIENTS)
    assert bodies.body_ingredients("lab-servo-contact") == {"legs", "body_joint"}
    assert bodies.body_ingredients("as_written+servo") == {"servo"}
    # canonical names: one name per set of ingredients
    for name in ("as_written+legs+servo+contact", "lab-body_joint"):
        assert bodies.body_name(bodies.body_ingredients(name)) == "lab-body_joint"
    assert bodies.body_name(set()) == "as_written" and bodies.body_name({"servo"}) == (
        "as_written+servo"
    )
    for bad, match in (
        ("labx", "unknown body .labx.: one of"),
        ("lab-wheels", "unknown body ingredient"),
    ):
        with pytest.raises(ValueError, match=match):
            robots.load_robot(6, bad)


def test_lab_body_follows_the_lab_code():
    """The lab's masses and servo (millipede.cpp): ~0.95 kg links, 0.2 kg feet, ~163 N m."""
    lab = bodies.LAB_BODY
    for f in ("shoulder_mass", "coxa_mass", "femur_mass", "tibia_mass"):
        assert getattr(lab, f) == pytest.approx(0.95, abs=0.01), f
    assert lab.foot_mass == 0.2 and lab.servo == "velocity"
    assert lab.max_vel == pytest.approx(1.7 * 1.961 * np.pi, rel=1e-3)
    assert lab.power == pytest.approx(163, abs=1)
    # a lab leg (shoulder, three links, foot) outweighs a 3 kg trunk segment
    leg = lab.shoulder_mass + lab.coxa_mass + lab.femur_mass + lab.tibia_mass + lab.foot_mass
    assert leg > lab.segment_mass
    r = robots.load_robot(6, "lab")
    assert r.total_mass == pytest.approx(3 * 3.0 + 6 * leg, rel=1e-6)
