"""The closed loop's MuJoCo Warp physics (``Settings.physics = "warp"``).

The setting, its study field and the refusal without warp-lang run everywhere (host-only);
the rollouts need warp-lang (the "warp" extra) and are skipped where it is not installed (CI).
"""

import dataclasses

import jax
import numpy as np
import pytest

from mjx_legs.core import loop as lp
from mjx_legs.core import robots, warp_physics
from mjx_legs.core import rollout as ro
from mjx_legs.study import provenance, schema, validation
from mjx_legs.study import spec as st

needs_warp = pytest.mark.skipif(
    not warp_physics.warp_installed(),
    reason="warp-lang is not installed (pip install 'mjx_legs[warp]')",
)
# A short closed loop: 3 ticks of 8 substeps (MuJoCo Warp compiles its kernels on first use,
# minutes on a CPU), 2 trials on different ground friction.
SETTINGS = lp.Settings(seconds=3 / 27, substeps=8)


def test_physics_is_a_checked_setting_of_the_study():
    assert lp.Settings().physics == "jax"
    with pytest.raises(ValueError, match="physics must be one of jax, warp"):
        lp.Settings(physics="cuda")
    study = st.Study(name="s", groups=(st.Group(name="g", trials=1),), physics="warp")
    assert validation.validate(study).settings().physics == "warp"
    with pytest.raises(schema.StudyError, match="physics = 'warp'.*engine 'c'"):
        validation.validate(dataclasses.replace(study, engine="c"))
    assert provenance.physics_versions(lp.Settings()) == {}


def test_warp_is_refused_before_compiling_without_warp_lang(monkeypatch):
    monkeypatch.setattr(warp_physics, "warp_installed", lambda: False)
    with pytest.raises(RuntimeError, match=r"warp-lang.*mjx_legs\[warp\]"):
        ro.make_rollout(robots.load_robot(4), dataclasses.replace(SETTINGS, physics="warp"))


def test_warp_capacity_is_what_the_jax_physics_allocates():
    m = lp.physics_model(robots.load_robot(4), SETTINGS)
    # 4 feet (sphere-plane: 1 contact each) and 2 box segments (box-plane: 4 each); 4 pyramid
    # rows per contact and the 2 limited joints
    assert warp_physics.warp_capacity(m) == (12, 50)


@needs_warp
def test_an_overflow_is_an_error_naming_the_trial():
    warp_physics._raise_on_warp_overflow(np.zeros(3, np.int32))
    with pytest.raises(RuntimeError, match=r"NARROWPHASE.*trial\(s\) \[1\] of this batch of 3"):
        warp_physics._raise_on_warp_overflow(np.array([0, 8, 0], np.int32))


@needs_warp
@pytest.mark.slow
def test_warp_closed_loop_agrees_with_jax_on_the_first_ticks():
    robot = robots.load_robot(4)
    p = lp.default_params(robot, noise_std=0.0)
    params = jax.tree.map(lambda x: np.stack([x, x]), p)
    params = dataclasses.replace(params, friction=np.asarray([0.9, 1.1], np.float32))
    keys = jax.vmap(jax.random.key)(np.arange(2))
    rec = {}
    for physics in lp.PHYSICS:
        rollout = ro.make_rollout(robot, dataclasses.replace(SETTINGS, physics=physics))
        rec[physics] = jax.device_get(jax.jit(jax.vmap(rollout))(params, keys))
    j, w = rec["jax"], rec["warp"]
    # The same equations; different kernels, contact points and solver paths (3 Newton
    # iterations, seldom converged) at this coarse step: on a 2-core CPU 3.2e-4 m, 1.1e-4 and
    # 0.14 were the largest differences of position, CPG output and foot load.
    assert np.isfinite(w.pos).all()
    np.testing.assert_allclose(w.pos, j.pos, atol=1e-3)
    np.testing.assert_allclose(w.o, j.o, atol=1e-3)
    np.testing.assert_allclose(w.load, j.load, atol=0.3)
    # one trial alone (a Warp Data of one world) runs the batch's trial
    one = jax.jit(ro.make_rollout(robot, dataclasses.replace(SETTINGS, physics="warp")))
    r0 = jax.device_get(one(jax.tree.map(lambda x: x[0], params), keys[0]))
    np.testing.assert_allclose(r0.pos, w.pos[0], atol=1e-5)


@dataclasses.dataclass
class _Static:
    tree: tuple


def test_static_fields_held_as_tuples_of_arrays_are_compared_element_by_element():
    # MJX-Warp's Model keeps some static fields (its _impl.body_tree) as tuples of arrays
    a = _Static(tree=(np.arange(3), np.arange(2)))
    assert ro._static_difference(a, _Static(tree=(np.arange(3), np.arange(2)))) is None
    b = _Static(tree=(np.arange(3), np.arange(2) + 1))
    assert ro._static_difference(a, b) == "model.tree[1]"
    assert ro._static_difference(a, _Static(tree=(np.arange(3),))) == "model.tree"


@needs_warp
@pytest.mark.slow
def test_body_variants_share_one_warp_program_where_warp_batches_what_differs():
    """Variants that differ only in fields MuJoCo Warp batches per world (the lab's foot
    contact: geom_solref) run in one program, each trial as its variant alone; variants whose
    difference Warp holds static (the as-written legs: dof_length) are refused naming it."""
    settings = dataclasses.replace(SETTINGS, physics="warp")
    variants = ("lab", "lab-contact")
    rset = robots.load_set(4, variants)
    params = jax.tree.map(
        lambda *x: np.stack(x),
        *[lp.default_params(rset, body=float(i), noise_std=0.0) for i in range(len(variants))],
    )
    keys = jax.vmap(jax.random.key)(np.arange(len(variants)))
    rec = jax.device_get(jax.jit(jax.vmap(ro.make_rollout(rset, settings)))(params, keys))
    for i, v in enumerate(variants):
        alone = robots.load_set(4, [v])
        p = jax.tree.map(lambda x: x[None], lp.default_params(alone, noise_std=0.0))
        one = jax.device_get(
            jax.jit(jax.vmap(ro.make_rollout(alone, settings)))(p, keys[i : i + 1])
        )
        np.testing.assert_array_equal(rec.pos[i], one.pos[0], err_msg=v)
    with pytest.raises(ValueError, match=r"static MJX field model\._impl\.dof_length"):
        ro.make_rollout(robots.load_set(4, ("lab", "as_written")), settings)
