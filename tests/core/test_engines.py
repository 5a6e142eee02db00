"""mjx_legs.core.engines: the engines by name, one signature for all.

The MJX engine's trials reuse the session's benchmark program (tests/programs.py: bench_smoke
compiles ``engines.mjx_program`` of the 4-legged robot at batch 2 through benchmarks.harness):
no test here compiles an MJX program of its own. The C engine compiles no physics.
"""

import contextlib
import dataclasses

import jax
import numpy as np
import pytest

from benchmarks import harness
from mjx_legs.core import cengine, engines
from mjx_legs.core import loop as lp
from mjx_legs.study import schema, validation
from mjx_legs.study import spec as st
from tests.programs import BENCH_LEGS, BENCH_SETTINGS


def test_an_unknown_engine_is_refused_naming_the_allowed_ones():
    for bad in ("nope", "MJX", None):
        with pytest.raises(ValueError, match=rf"unknown engine {bad!r}: one of mjx, c"):
            engines.get(bad)


def test_every_engine_is_registered_under_its_name_once():
    assert engines.ENGINES == ("mjx", "c")
    assert [engines.get(n).name for n in engines.ENGINES] == list(engines.ENGINES)
    # the study field offers exactly the registered engines
    assert st.ENGINES is engines.ENGINES
    for name in engines.ENGINES:
        e = engines.get(name)
        assert e.description and e.label and set(e.physics) <= set(lp.PHYSICS)


def test_what_the_study_layer_asks_of_an_engine():
    mjx, c = engines.get("mjx"), engines.get("c")
    assert mjx.study_program and not c.study_program
    assert c.mixed_layouts and not mjx.mixed_layouts
    assert mjx.physics == lp.PHYSICS and c.physics == ("jax",)
    device = jax.local_devices()[0]
    assert mjx.hardware() == (device.platform, device.device_kind)
    assert c.hardware([device]) == ("cpu", f"{cengine.host_cores()} host cores")
    # the study rules ask the engine, not its name
    study = st.Study(name="s", groups=(st.Group(name="g", trials=1),), physics="warp")
    with pytest.raises(schema.StudyError, match="physics = 'warp'.*'jax' with engine 'c'"):
        validation.validate(dataclasses.replace(study, engine="c"))


def test_options_are_the_engines_own():
    """An option the engine does not take is refused before anything runs; one given as None
    is the engine's default, so a caller may pass it whatever the engine."""
    seen = []
    fake = dataclasses.replace(engines.get("c"), run=lambda *a, **kw: seen.append(kw))
    fake.run_trials(None, None, None, None, workers=None)
    fake.run_trials(None, None, None, None, workers=2)
    assert seen == [{}, {"workers": 2}]
    with pytest.raises(TypeError, match=r"'mjx' takes no option workers \(its options: none\)"):
        engines.get("mjx").run_trials(None, None, None, None, workers=2)
    with pytest.raises(TypeError, match=r"no option device \(its options: workers\)"):
        engines.get("c").run_trials(None, None, None, None, device=0)


@contextlib.contextmanager
def backend_compiles():
    """A list that counts the XLA compilations inside the block."""
    seen: list[str] = []

    def listen(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            seen.append(kwargs.get("fun_name", "?"))

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


def test_both_engines_run_the_same_trials_into_records_of_one_shape(bench_smoke):
    robot = harness.bench_robot(BENCH_LEGS)
    compiled = harness.compile_rollout(BENCH_LEGS, BENCH_SETTINGS, 1)  # bench_smoke's program
    params, keys = harness.call_args(robot, 1)
    with backend_compiles() as compiles:
        mjx = engines.get("mjx").run_trials(robot, BENCH_SETTINGS, params, keys)
    assert not compiles, f"the MJX engine compiled {compiles}: not the benchmark's program"
    c = engines.get("c").run_trials(robot, BENCH_SETTINGS, params, keys, workers=1)
    ref = jax.device_get(compiled.fn(params, keys))
    n, t, legs = 1, BENCH_SETTINGS.n_records, BENCH_LEGS
    assert mjx.pos.shape == (n, t, 3) and mjx.o.shape == (n, t, legs, 2)
    for f in dataclasses.fields(lp.Record):
        a, b = getattr(mjx, f.name), getattr(c, f.name)
        assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), f.name
        assert a.shape == b.shape and a.dtype == b.dtype, (f.name, a.shape, b.shape)
        # the MJX engine runs exactly the program the benchmark compiled
        assert a.tobytes() == np.asarray(getattr(ref, f.name)).tobytes(), f.name
    # the same trials: both engines start from the same pose and agree on the first frame
    np.testing.assert_allclose(mjx.pos[:, 0], c.pos[:, 0], atol=1e-3)
