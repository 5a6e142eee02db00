"""mjx_legs.study.run: small studies end to end on CPU, chunking, resume, reuse of finished
results, several studies in one program, and device- and process-count invariance.

In-process tests share the session's engine program (tests/programs.py: 4 legs, 1 s, tile 2).
Tests marked slow run studies in subprocesses (forced host devices, two jax.distributed
processes), which compile their own programs and share a JAX_COMPILATION_CACHE_DIR. Host-side
tests check that run_study refuses bad studies and options before it compiles anything, and that
the baselines' fixed alpha is read from intact results.
"""

import dataclasses
import os
import pathlib
import socket
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from mjx_legs.core import robots
from mjx_legs.study import compile as cp
from mjx_legs.study import executables, presets, schema, store, studyfile
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb
from tests.helpers import fake_results, small_study
from tests.programs import ENGINE_STUDY as STUDY
from tests.programs import ENGINE_TILE as TILE
from tests.programs import ENGINE_TRIALS as N
from tests.programs import assert_same_results
from tests.programs import run_engine as run

WORKER = pathlib.Path(__file__).resolve().parent / "engine_worker.py"
DEVICES = 2  # forced host devices of the device-count test
SPMD_DEVICES = 4  # forced host devices of the SPMD test


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory):
    """Environment of the subprocesses: CPU, a shared compilation cache."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.setdefault("JAX_COMPILATION_CACHE_DIR", str(tmp_path_factory.mktemp("jax_cache")))
    return env


def test_small_study_end_to_end(engine_reference):
    ds = engine_reference
    assert dict(ds.sizes) == {
        "trial": N,
        "leg": 4,
        "leg2": 4,
        "series": 3,
        "time": 27,
        "xyz": 3,
        "neuron": 2,
        "heading_time": 1,  # a 1-s trial: the heading track's first record only
    }
    assert ds.heading_track.dims == ("trial", "heading_time")
    np.testing.assert_array_equal(ds.heading_track.values[:, 0], 0.0)  # relative to the start
    assert ds.series.values.tolist() == [0, 3, 5]  # first trial of each group
    assert ds.group.values.tolist() == ["intact"] * 3 + ["amp"] * 2 + ["fixed"]
    assert ds.pattern.values[5] == "L1" and ds.disabled.values[5].tolist() == [1, 0, 0, 0]
    assert (ds.n_amputated.values[:3] == 0).all() and ds.amputation_time.values[3] == 0.5
    motion = ("walk_speed_pre", "walk_speed_end", "turn_rate_pre", "turn_rate_end")
    motion += ("speed_pre", "speed_end")
    for name in motion + ("gait_time", "readapt_time", "fell", "diverged"):
        assert ds[name].dims == ("trial",), name
    for name in motion:
        assert ds[name].attrs["units"] == store.METRIC_UNITS[name], name
        assert np.isfinite(ds[name]).all(), name
    assert ds.walk_speed_end.attrs["units"] == "m/s" and ds.turn_rate_end.attrs["units"] == "deg/s"
    assert ds.alpha_end.dims == ("trial", "leg") and ds.rel_phase_end.dims[-1] == "leg2"
    assert not ds.diverged.any() and not store.lacking(ds)
    assert np.isnan(ds.readapt_time.values[:3]).all()
    # the fixed-alpha trial keeps alpha = 0.05; disabled legs are inactive after 0.5 s
    np.testing.assert_allclose(ds.alpha.sel(series=5).values, 0.05, rtol=1e-6)
    active = ds.active.sel(series=5, leg="L1").values
    assert active[ds.time.values < 0.49].all() and not active[ds.time.values > 0.51].any()
    assert ds.contact.dtype == bool and ds.pos.dims == ("series", "time", "xyz")
    a = ds.attrs
    assert studyfile.loads(a["study"], fmt="json") == STUDY
    assert a["n_legs"] == 4 and a["tile"] == TILE and a["chunk_size"] == TILE
    assert a["model_hash"] == robots.load_robot(4).model_hash and a["platform"] == "cpu"
    for key in ("git_commit", "jax_version", "mujoco_version", "device_kind", "run_key"):
        assert a[key], key
    # this run's wall time: waiting for the program, then every chunk
    assert a["chunks_run"] == N // TILE and a["run_s"] > 0 and a["compile_wait_s"] >= 0
    assert a["wall_s"] == pytest.approx(a["compile_wait_s"] + a["run_s"])


def test_chunk_size_invariance(engine_reference, tmp_path):
    for given, used in ((3, 4), (6, 6), (1, 2)):  # chunk sizes are rounded to whole tiles
        ds = store.load(run(tmp_path / str(given), chunk_size=given))
        assert ds.attrs["chunk_size"] == used
        assert_same_results(ds, engine_reference)


def test_chunks_without_saved_series(tmp_path):
    """Only the first chunk holds a saved series here; the others lack the series arrays."""
    study = dataclasses.replace(STUDY, groups=STUDY.groups[:1])
    ds = store.load(run(tmp_path, study=study, chunk_size=2))
    assert ds.series.values.tolist() == [0] and ds.sizes["trial"] == 3


class Killed(Exception):
    pass


def test_resume_after_interruption(engine_reference, tmp_path):
    def kill_after_chunk_1(n_legs, chunk):
        if chunk == 1:
            raise Killed

    with pytest.raises(Killed):
        run(tmp_path, on_chunk=kill_after_chunk_1)
    chunks = sorted(p.name for p in store.chunk_dir(tmp_path, "e2e", 4).iterdir())
    assert [c[:11] for c in chunks] == ["chunk-00000", "chunk-00001"]
    assert not store.result_path(tmp_path, "e2e", 4).exists()
    ran = []
    path = run(tmp_path, on_chunk=lambda n, c: ran.append(c))
    assert ran == [2]  # finished chunks were skipped
    assert_same_results(store.load(path), engine_reference)
    assert store.load(path).attrs["chunks_run"] == 1  # the resumed process's share
    assert not store.chunk_dir(tmp_path, "e2e", 4).exists()


def test_deleted_chunk_is_recomputed_alone(engine_reference, tmp_path):
    path = run(tmp_path, keep_chunks=True)
    (chunk1,) = store.chunk_dir(tmp_path, "e2e", 4).glob("chunk-00001-*.npz")
    chunk1.unlink()
    path.unlink()
    ran = []
    run(tmp_path, keep_chunks=True, on_chunk=lambda n, c: ran.append(c))
    assert ran == [1]
    assert_same_results(store.load(path), engine_reference)


def test_no_series_saved(engine_reference, tmp_path):
    ds = store.load(run(tmp_path, study=dataclasses.replace(STUDY, save_series=0)))
    assert ds.sizes["series"] == 0 and "alpha" not in ds
    for name in ("walk_speed_end", "turn_rate_end", "speed_end"):
        xr.testing.assert_identical(ds[name], engine_reference[name])


def test_finished_file_is_reused_and_a_changed_spec_is_not(engine_reference, tmp_path, monkeypatch):
    path = run(tmp_path, keep_chunks=True)
    with monkeypatch.context() as m:
        m.setattr(cp, "compile_program", lambda *a: pytest.fail("recompiled a finished study"))
        assert run(tmp_path) == path
    groups = (st.Group(name="intact", trials=3, noise_std=0.2),) + STUDY.groups[1:]
    changed = dataclasses.replace(STUDY, groups=groups)
    ran = []
    run(tmp_path, study=changed, keep_chunks=True, on_chunk=lambda n, c: ran.append(c))
    assert ran == [0, 1, 2]  # no stale chunk reused
    new = store.load(path)
    assert not np.array_equal(new.pos.sel(series=0), engine_reference.pos.sel(series=0))
    # other groups' trials keep their keys (global index) and parameters: unchanged bits
    other = {"trial": slice(3, None)}
    np.testing.assert_array_equal(new.speed_end[other], engine_reference.speed_end[other])


def test_studies_run_together_give_each_study_its_separate_results(engine_reference, tmp_path):
    """run_studies: two studies as one table per robot; each file as if it ran alone (on CPU
    the bits of a trial do not depend on its tile's other trials, module docstring)."""
    other = dataclasses.replace(STUDY, name="other", seed=7, save_series=2, groups=STUDY.groups[:2])
    alone = store.load(run(tmp_path / "alone", study=other))
    ran = []
    paths = runner.run_studies([STUDY, other], tmp_path / "together", tile=TILE,
                               progress=False, on_chunk=lambda n, c: ran.append(c))  # fmt: skip
    assert ran == list(range(6))  # one table of 6 + 5 trials: 6 tiles of 2, one chunk each
    first, second = store.load(paths["e2e"][4]), store.load(paths["other"][4])
    assert_same_results(first, engine_reference)
    assert_same_results(second, alone)
    assert first.attrs["run_together"] == second.attrs["run_together"] == "e2e+other"
    assert first.attrs["run_key"] == second.attrs["run_key"] != alone.attrs["run_key"]
    assert not (tmp_path / "together" / "e2e+other-legs4.chunks").exists()


def test_studies_run_together_must_share_settings(monkeypatch):
    monkeypatch.setattr(cp, "compile_program", lambda *a: pytest.fail("compiled"))
    longer = dataclasses.replace(STUDY, name="longer", seconds=2.0)
    with pytest.raises(schema.StudyError, match="settings"):
        runner.run_studies([STUDY, longer], "/nonexistent/never-written")
    with pytest.raises(schema.StudyError, match="distinct names"):
        runner.run_studies([STUDY, STUDY], "/nonexistent/never-written")


@pytest.mark.parametrize("physics", ["jax", "warp"])
def test_under_warp_every_program_is_ready_before_the_first_robot_runs(physics, monkeypatch):
    """Robots run as their own program is ready, except under MuJoCo Warp, where no robot runs
    while another's program still compiles (a compilation must not overlap the CUDA graph
    capture of a program's first launch)."""
    import threading

    release = threading.Event()
    seen = []

    def compile(self, job):
        if job.n_legs == 6:  # the second robot's program takes a while (jax: until 4 ran)
            release.wait(timeout=0.5 if physics == "warp" else 30)

    def robot(self, job):
        self.compiled_ahead(job.n_legs)  # as _Run.chunks does before running chunks
        seen.append((job.n_legs, all(f.done() for f in self.pending.values())))
        release.set()
        return [pathlib.Path(f"legs{job.n_legs}.nc")]

    monkeypatch.setattr(runner._Run, "compile", compile)
    monkeypatch.setattr(runner._Run, "robot", robot)
    study = dataclasses.replace(STUDY, robots=(4, 6), physics=physics)
    runner.run_studies([study], "/nonexistent/never-written")
    assert seen == [(4, physics == "warp"), (6, True)]


def _worker(args, env, timeout=900) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(WORKER), *map(str, args)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _finish(proc, timeout=900) -> str:
    out, _ = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, out[-4000:]
    return out


def _spec_file(tmp_path) -> pathlib.Path:
    spec = tmp_path / "e2e.json"
    spec.write_text(studyfile.to_json(STUDY))
    return spec


@pytest.mark.slow
def test_device_count_invariance(engine_reference, tmp_path, cache_env):
    """DEVICES devices give the bits of 1; so does a second process that loads the per-device
    executables from the executables store (each onto its own device)."""
    env = dict(cache_env, XLA_FLAGS=f"--xla_force_host_platform_device_count={DEVICES}")
    env[executables.ENV] = str(tmp_path / "executables")
    # A persistent cache of this test's own: programs that cache served are not stored, and a
    # warm session cache would serve them on a rerun of the suite.
    env["JAX_COMPILATION_CACHE_DIR"] = str(tmp_path / "jax-cache")
    for name, program in (("out", "compiled"), ("again", "store")):
        out = _finish(_worker([_spec_file(tmp_path), tmp_path / name, "--tile", TILE], env))
        assert f"devices {DEVICES}" in out
        ds = store.load(store.result_path(tmp_path / name, "e2e", 4))
        assert ds.attrs["n_devices"] == DEVICES and ds.attrs["chunk_size"] == DEVICES * TILE
        assert ds.attrs["program"] == program
        assert_same_results(ds, engine_reference)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_distributed_processes_equal_one(engine_reference, tmp_path, cache_env):
    spec, out, port = _spec_file(tmp_path), tmp_path / "out", _free_port()
    common = [spec, out, "--tile", TILE, "--chunk-size", 2, "--processes", 2, "--port", port]
    procs = [_worker(common + ["--process", i], cache_env) for i in (0, 1)]
    logs = [_finish(p) for p in procs]
    ran = [
        [int(line.split()[2]) for line in log.splitlines() if line.startswith("ran ")]
        for log in logs
    ]
    assert ran == [[0, 2], [1]]  # chunk i on process i % 2
    ds = store.load(store.result_path(out, "e2e", 4))
    assert ds.attrs["n_processes"] == 2
    assert_same_results(ds, engine_reference)


@pytest.mark.slow
def test_spmd_placement_runs_and_agrees_to_rounding(engine_reference, tmp_path, cache_env):
    """placement="spmd" (jit over a NamedSharding "trials" mesh, the model closed over).

    Runs on SPMD_DEVICES forced CPU devices. Its bits differ from the single-device program's
    in the last place, and the contact dynamics amplify that over 1 s (BENCHMARKS.md, "Bit
    identity of the engine"): floats agree to 1e-3, flags and classes exactly.
    """
    env = dict(cache_env, XLA_FLAGS=f"--xla_force_host_platform_device_count={SPMD_DEVICES}")
    args = [_spec_file(tmp_path), tmp_path / "out", "--tile", TILE, "--placement", "spmd"]
    assert f"devices {SPMD_DEVICES}" in _finish(_worker(args, env))
    ds = store.load(store.result_path(tmp_path / "out", "e2e", 4), lazy=False)
    assert ds.attrs["placement"] == "spmd"
    for name, var in ds.data_vars.items():
        if var.dtype.kind == "f":
            # 1e-3 in SI units: a turn rate in deg/s to 1e-3 rad/s
            atol = np.degrees(1e-3) if var.attrs.get("units") == "deg/s" else 1e-3
            np.testing.assert_allclose(var, engine_reference[name], atol=atol, err_msg=name)
        else:
            np.testing.assert_array_equal(var, engine_reference[name], err_msg=name)


# --- Host side: run_study refuses bad input before compiling -----------------------------


def test_bad_dataclass_study_fails_in_run_study_before_compiling(no_compile, tmp_path):
    bad = dataclasses.replace(small_study(), robots=(4, 7))
    with pytest.raises(schema.StudyError, match="robots = 7"):
        runner.run_study(bad, tmp_path)
    unresolved = presets.preset("quick", "baselines")
    with pytest.raises(schema.StudyError, match="alpha_fixed = 'intact'"):
        runner.run_study(unresolved, tmp_path)


@pytest.mark.parametrize(
    "option, value", [("chunk_size", 0), ("tile", -2), ("memory_budget", 0), ("tile", 2.5)]
)
def test_bad_engine_options_fail_before_compiling(option, value, no_compile, tmp_path):
    with pytest.raises(schema.StudyError, match=f"{option} = {value}"):
        runner.run_study(small_study(), tmp_path, **{option: value})
    with pytest.raises(schema.StudyError, match="placement = 'mesh'"):
        runner.run_study(small_study(), tmp_path, placement="mesh")


def test_bad_per_robot_tile_fails_before_compiling(no_compile, tmp_path):
    with pytest.raises(schema.StudyError, match=r"tile\[4\] = 0"):
        runner.run_study(small_study(), tmp_path, tile={4: 0})


def test_fixed_alpha_from_intact_results(no_compile, tmp_path):
    s = small_study()
    t = tb.expand(s, 4)
    res = fake_results(t)
    ds = store.build_dataset(t, res, ("L1", "L2", "R1", "R2"), np.arange(5) * 0.1, {"n_legs": 4})
    store.write_dataset(ds, tmp_path / "intact-legs4.nc")
    ok = ~res["m.fell"] & ~res["m.diverged"]
    expected = float(res["m.alpha_end"][ok].mean())
    baselines = dataclasses.replace(presets.preset("quick", "baselines"), robots=(4,))
    for source in (tmp_path, tmp_path / "intact-legs4.nc"):
        alpha = runner.fixed_alpha_reference(baselines, tmp_path, intact=source)
        assert alpha == {4: pytest.approx(expected)}
    with pytest.raises(FileNotFoundError, match="legs6"):
        runner.fixed_alpha_reference(
            presets.preset("quick", "baselines"), tmp_path, intact=tmp_path
        )
