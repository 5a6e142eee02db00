"""mjx_legs.core.models: the registry resolves every model name, refuses bad ones, and a newly
registered entry runs as a study on both engines with its own numbers."""

import dataclasses

import numpy as np
import pytest

from mjx_legs.core import bodies, models, robots
from mjx_legs.core import sensing as sn
from mjx_legs.study import schema, store, validation
from mjx_legs.study import spec as st
from tests.programs import ENGINE_TILE, run_engine

# A new model as a user would add it: the lab's body with feet twice as heavy, and the lab's
# sensing reading half the load (a doubled load unit).
HEAVY_FOOT = 2 * bodies.LAB_BODY.foot_mass
NEW = "test_heavy_feet"


@pytest.fixture(scope="module")
def new_model():
    body = dataclasses.replace(bodies.LAB_BODY, foot_mass=HEAVY_FOOT)
    sensing = dataclasses.replace(sn.LAB, load_unit=2 * sn.LAB.load_unit)
    return models.register(NEW, body, sensing, "heavier feet, half the load reading")


def test_written_out_and_composed_names():
    assert models.resolve("lab") == models.Model("lab", "lab", "lab", models.MODELS["lab"].doc)
    assert (models.resolve("as_written").body, models.resolve("as_written").sensing) == (
        "as_written",
        "as_written",
    )
    m = models.resolve("lab-sensing-servo")
    assert (m.body, m.sensing) == ("lab-servo", "as_written")
    m = models.resolve("as_written+sensing+contact")
    assert (m.body, m.sensing) == ("as_written+contact", "lab")
    assert models.spec("lab") == bodies.body_of(frozenset(bodies.BODY_INGREDIENTS))
    assert models.spec("as_written") == bodies.body_of(frozenset())
    assert models.DEFAULT_MODEL == bodies.DEFAULT_BODY == "lab"


def test_layout_models():
    for name, pairs in (("lab_pairs1", 1), ("lab_pairs2", 2)):
        m = models.resolve(name)
        assert (m.body, m.sensing, m.pairs_per_segment) == ("lab", "lab", pairs)
    assert models.resolve("lab").pairs_per_segment is None  # the default layout
    assert models.resolve("lab-servo").pairs_per_segment is None
    with pytest.raises(ValueError, match="pairs_per_segment = 3.*None.*or one of 1, 2"):
        models.register("test_pairs3", "lab", "lab", pairs_per_segment=3)
    assert "test_pairs3" not in models.MODELS


@pytest.mark.parametrize(
    "name, says",
    [
        ("labb", "unknown model 'labb'.*one of lab, as_written"),
        ("lab+wings", "unknown model ingredient 'wings'.*sensing, legs, servo"),
    ],
)
def test_unknown_names_are_refused(name, says):
    with pytest.raises(ValueError, match=says):
        models.resolve(name)


def test_registering_checks_names_and_values(new_model):
    assert models.register(NEW, models.BODIES[NEW], models.SENSINGS[NEW]) == new_model  # again
    with pytest.raises(ValueError, match="registered already, with other values"):
        models.register(NEW, bodies.LAB_BODY, sn.LAB)
    with pytest.raises(ValueError, match="'lab-x'.*'\\+' and '-' compose names"):
        models.register("lab-x", bodies.LAB_BODY, "lab")
    with pytest.raises(ValueError, match="unknown body 'nobody'"):
        models.register("test_other", "nobody", "lab")
    with pytest.raises(ValueError, match="unknown sensing map 'nosense'"):
        models.register("test_other", "lab", "nosense")
    with pytest.raises(ValueError, match="window"):
        models.register("test_other", "lab", dataclasses.replace(sn.LAB, window=0.0))
    assert "test_other" not in models.MODELS


def test_a_registered_model_is_one_study_value(new_model):
    """The study validates it, the MJCF carries its body, the trial table its sensing."""
    robot, lab = robots.load_robot(4, NEW), robots.load_robot(4)
    heavier = robot.total_mass - lab.total_mass  # the foot sphere hangs on the tibia
    np.testing.assert_allclose(heavier, 4 * (HEAVY_FOOT - bodies.LAB_BODY.foot_mass), rtol=1e-6)
    assert robot.spec == models.BODIES[NEW]
    with pytest.raises(schema.StudyError, match="model.*'test_unregistered'"):
        validation.validate(_study("test_unregistered"))


def _study(model: str, engine: str = "mjx") -> st.Study:
    return st.Study(
        name="registry",
        robots=(4,),
        seconds=0.3,
        save_series=2,
        engine=engine,
        groups=(st.Group(name="intact", trials=2, model=model),),
    )


@pytest.mark.slow
def test_a_registered_model_runs_on_both_engines(new_model, tmp_path):
    """Its trials run on MJX and on the C engine (whose worker processes never registered it:
    the robot carries its body, the trial parameters its sensing); the two agree on the first
    ticks, and its numbers are part of the run key."""
    runs = {
        e: store.load(run_engine(tmp_path / e, _study(NEW, e), tile=ENGINE_TILE), lazy=False)
        for e in ("mjx", "c")
    }
    for ds in runs.values():
        assert set(ds.body.values) == {NEW} and set(ds.sensing.values) == {NEW}
        assert np.isfinite(ds.walk_speed_end.values).all()
    a, b = runs["mjx"].isel(series=0), runs["c"].isel(series=0)
    first = slice(0, 5)
    np.testing.assert_allclose(b.pos.values[first], a.pos.values[first], atol=1e-3)
    np.testing.assert_allclose(b.o.values[first], a.o.values[first], atol=1e-3)
    # The halved load reading reached the controller: standing feet read about half the lab's.
    standing = a["load"].values[first][a.contact.values[first]]
    assert 0 < standing.mean() < 0.75
