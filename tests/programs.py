"""The compiled programs the whole test session shares (fixtures, imported by conftest.py).

Compiling one MJX closed-loop program takes far longer than any test spends running it, so tests
do not compile their own: each fixture here builds one program on first use and runs the trials
that tests of several modules check.

- ``engine_reference``: the study engine's program (ENGINE_STUDY: 4 legs, 1 s, tile 2). Every
  in-process engine test, the paper driver, the sensitivity sweep and the notebook's small study
  run studies with this robot, horizon and tile, so they all reuse it.
- ``closed_loop``: one batch of 30 s trials of the 6-legged robot (the default body and the
  as-written one, as variants of one program), named rows: intact, no feedback, lifted and fixed
  amputations, the as-written model.
- ``bench_smoke``: benchmarks/bench.py run CI-sized; its programs stay compiled in
  ``benchmarks.harness`` for the C-engine agreement and unroll checks.
"""

from __future__ import annotations

import contextlib
import io
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

from mjx_legs.core import bodies, robots
from mjx_legs.core import controller as ctl
from mjx_legs.core import loop as lp
from mjx_legs.core import sensing as sn
from mjx_legs.core.trial import make_trial
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st
from mjx_legs.study import store

# --- The study engine -------------------------------------------------------------------------

ENGINE_TILE = 2
ENGINE_STUDY = st.Study(
    name="e2e",
    robots=(4,),
    seconds=1.0,
    save_series=1,
    groups=(
        st.Group(name="intact", trials=3),
        st.Group(name="amp", trials=2, amputation="random", amputation_time=0.5),
        st.Group(
            name="fixed",
            mode="fixed",
            alpha_fixed=0.05,
            trials=1,
            amputation=("L1",),
            amputation_time=0.5,
            amputation_mode="fix",
        ),
    ),
)
ENGINE_TRIALS = 6


def run_engine(out, study: st.Study = ENGINE_STUDY, **kw) -> pathlib.Path:
    """Run ``study`` with the engine's shared tile; the 4-legged robot's results file."""
    kw.setdefault("tile", ENGINE_TILE)
    return runner.run_study(study, out, progress=False, **kw)[4]


def assert_same_results(a: xr.Dataset, b: xr.Dataset) -> None:
    """Every coordinate and variable bit for bit; global attributes name the run and may differ."""
    a, b = a.copy(), b.copy()
    a.attrs, b.attrs = {}, {}
    xr.testing.assert_identical(a, b)
    for name, var in a.variables.items():
        x, y = np.ascontiguousarray(var.values), np.ascontiguousarray(b[name].values)
        if x.dtype.kind == "f":
            assert x.tobytes() == y.tobytes(), f"{name}: not bit-identical"


@pytest.fixture(scope="session")
def engine_reference(tmp_path_factory) -> xr.Dataset:
    """ENGINE_STUDY's results in one run (one chunk per call, default options), loaded."""
    return store.load(run_engine(tmp_path_factory.mktemp("engine-reference")), lazy=False)


# --- The closed loop on 6 legs ----------------------------------------------------------------

LOOP_LEGS = 6
LOOP_SETTINGS = lp.Settings(seconds=30.0, record_qpos=True)
LOOP_BODIES = (bodies.DEFAULT_BODY, "as_written")
T_AMP = 15.0  # [s] amputation time of the "lift" and "fix" rows


def loop_robot() -> robots.RobotSet:
    return robots.load_set(LOOP_LEGS, LOOP_BODIES)


def loop_rows(robot) -> dict[str, tuple[lp.TrialParams, jax.Array]]:
    """{name: (params, key)} of the shared batch."""
    n = robot.n_legs
    lift, fix = np.zeros(n), np.zeros(n)
    lift[list(robots.parse_legs("L1,R2", n))] = 1
    fix[list(robots.parse_legs("L3", n))] = 1
    named = {
        "adaptive": lp.default_params(robot),
        "none": lp.default_params(robot, controller=ctl.mode_params("none")),
        "lift": lp.default_params(robot, disabled=lift, amputation_time=T_AMP),
        "fix": lp.default_params(
            robot, disabled=fix, amputation_time=T_AMP, amputation_mode=lp.AmputationMode.FIX
        ),
        "as_written": lp.default_params(robot, body=1.0, sensing=sn.AS_WRITTEN),
    }
    keys = list(jax.random.split(jax.random.key(0), len(named)))
    return {name: (p, k) for (name, p), k in zip(named.items(), keys, strict=True)}


def run_rows(robot, settings, rows) -> dict[str, tuple[lp.Record, dict[str, np.ndarray]]]:
    """Run ``rows`` through one jit(vmap(make_trial)): {name: (record, metrics)} as numpy."""
    params = jax.tree.map(lambda *x: jnp.stack(x), *(p for p, _ in rows.values()))
    keys = jnp.stack([k for _, k in rows.values()])
    met, rec = jax.jit(jax.vmap(make_trial(robot, settings)))(params, keys)
    rec, met = jax.device_get((rec, met))
    return {
        name: (
            jax.tree.map(lambda x, i=i: np.asarray(x[i]), rec),
            {k: v[i] for k, v in met.items()},
        )
        for i, name in enumerate(rows)
    }


@pytest.fixture(scope="session")
def closed_loop() -> dict:
    """The shared 30 s batch: {name: (record, metrics)}, plus "_robot" and "_rows"."""
    robot = loop_robot()
    rows = loop_rows(robot)
    out = run_rows(robot, LOOP_SETTINGS, rows)
    out["_robot"], out["_rows"] = robot, rows
    return out


# --- The benchmark harness --------------------------------------------------------------------

BENCH_LEGS = 4
# 10 ticks: round(0.37 s x 27 Hz) = 10 = c_engine.CHECK_TICKS, so the smoke run's batch-1
# program is the one the C-engine agreement check needs.
BENCH_SECONDS = 0.37
BENCH_SETTINGS = lp.Settings(seconds=BENCH_SECONDS)


@pytest.fixture(scope="session")
def bench_smoke(tmp_path_factory):
    """benchmarks/bench.py, CI-sized: (json path, result, stdout). Its programs stay compiled
    in ``benchmarks.harness`` for the tests that follow."""
    from benchmarks import bench  # here: only the benchmark tests need it

    out = tmp_path_factory.mktemp("bench") / "bench.json"
    legs, seconds = BENCH_LEGS, BENCH_SECONDS
    argv = f"--robots {legs} --batches 1 --seconds {seconds} --c-engine --c-workers 1,2"
    argv += f" --c-trials-per-worker 2 --min-time 0 --out {out}"
    # The optimization-study paths: variants (one Settings knob, the physics-only stage), the
    # compile-only memory fit of the study program, all compiled up front on 2 threads.
    argv += f" --variant u2:unroll=2 --variant phys:stage=physics --variant-batches {legs}=1"
    argv += f" --fit {legs}=1 --fit-seconds {seconds} --compile-workers 2"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        result = bench.run_benchmark(bench.parse_args(argv.split()))
    return out, result, stdout.getvalue()
