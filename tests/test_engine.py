"""The study engine end to end on CPU: small studies, resume, bit-identity, isolation.

Every in-process test shares one compiled program (4 legs, 1 s, tile 2): the first test pays
the compile (about a minute on 2 cores), the others reuse it. Tests marked slow compile other
programs (other tiles, forced host devices, two jax.distributed processes) in subprocesses that
share a JAX_COMPILATION_CACHE_DIR.
"""

import dataclasses
import json
import os
import pathlib
import socket
import subprocess
import sys

import jax
import numpy as np
import pytest
import xarray as xr

from mjx_legs.analysis import summary
from mjx_legs.core import robots
from mjx_legs.study import compile as cp
from mjx_legs.study import executables, presets, store
from mjx_legs.study import plan as pl
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb

TILE = 2
WORKER = pathlib.Path(__file__).resolve().parent / "engine_worker.py"

STUDY = st.Study(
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
N = 6


def run(out, study=STUDY, **kw) -> pathlib.Path:
    kw.setdefault("tile", TILE)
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


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = run(tmp_path_factory.mktemp("ref"))
    return store.load(path, lazy=False)


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory):
    """Environment of the subprocesses: CPU, a shared compilation cache."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.setdefault("JAX_COMPILATION_CACHE_DIR", str(tmp_path_factory.mktemp("jax_cache")))
    return env


def test_small_study_end_to_end(reference):
    ds = reference
    assert dict(ds.sizes) == {
        "trial": N,
        "leg": 4,
        "leg2": 4,
        "series": 3,
        "time": 27,
        "xyz": 3,
        "neuron": 2,
    }
    assert ds.series.values.tolist() == [0, 3, 5]  # first trial of each group
    assert ds.group.values.tolist() == ["intact"] * 3 + ["amp"] * 2 + ["fixed"]
    assert ds.pattern.values[5] == "L1" and ds.disabled.values[5].tolist() == [1, 0, 0, 0]
    assert (ds.n_amputated.values[:3] == 0).all() and ds.amputation_time.values[3] == 0.5
    for name in ("speed_pre", "speed_end", "gait_time", "readapt_time", "fell", "diverged"):
        assert ds[name].dims == ("trial",), name
    assert ds.alpha_end.dims == ("trial", "leg") and ds.rel_phase_end.dims[-1] == "leg2"
    assert not ds.diverged.any() and np.isfinite(ds.speed_end).all()
    assert np.isnan(ds.readapt_time.values[:3]).all()
    # the fixed-alpha trial keeps alpha = 0.05; disabled legs are inactive after 0.5 s
    np.testing.assert_allclose(ds.alpha.sel(series=5).values, 0.05, rtol=1e-6)
    active = ds.active.sel(series=5, leg="L1").values
    assert active[ds.time.values < 0.49].all() and not active[ds.time.values > 0.51].any()
    assert ds.contact.dtype == bool and ds.pos.dims == ("series", "time", "xyz")
    a = ds.attrs
    assert st.loads(a["study"], fmt="json") == STUDY
    assert a["n_legs"] == 4 and a["tile"] == TILE and a["chunk_size"] == TILE
    assert a["model_hash"] == robots.load_robot(4).model_hash and a["platform"] == "cpu"
    for key in ("git_commit", "jax_version", "mujoco_version", "device_kind", "run_key"):
        assert a[key], key
    # this run's wall time: waiting for the program, then every chunk
    assert a["chunks_run"] == N // TILE and a["run_s"] > 0 and a["compile_wait_s"] >= 0
    assert a["wall_s"] == pytest.approx(a["compile_wait_s"] + a["run_s"])


def test_chunk_size_invariance(reference, tmp_path):
    for given, used in ((3, 4), (6, 6), (1, 2)):  # chunk sizes are rounded to whole tiles
        ds = store.load(run(tmp_path / str(given), chunk_size=given))
        assert ds.attrs["chunk_size"] == used
        assert_same_results(ds, reference)


def test_chunks_without_saved_series(tmp_path):
    """Only the first chunk holds a saved series here; the others lack the series arrays."""
    study = dataclasses.replace(STUDY, groups=STUDY.groups[:1])
    ds = store.load(run(tmp_path, study=study, chunk_size=2))
    assert ds.series.values.tolist() == [0] and ds.sizes["trial"] == 3


class Killed(Exception):
    pass


def test_resume_after_interruption(reference, tmp_path):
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
    assert_same_results(store.load(path), reference)
    assert store.load(path).attrs["chunks_run"] == 1  # the resumed process's share
    assert not store.chunk_dir(tmp_path, "e2e", 4).exists()


def test_deleted_chunk_is_recomputed_alone(reference, tmp_path):
    path = run(tmp_path, keep_chunks=True)
    (chunk1,) = store.chunk_dir(tmp_path, "e2e", 4).glob("chunk-00001-*.npz")
    chunk1.unlink()
    path.unlink()
    ran = []
    run(tmp_path, keep_chunks=True, on_chunk=lambda n, c: ran.append(c))
    assert ran == [1]
    assert_same_results(store.load(path), reference)


def test_no_series_saved(reference, tmp_path):
    ds = store.load(run(tmp_path, study=dataclasses.replace(STUDY, save_series=0)))
    assert ds.sizes["series"] == 0 and "alpha" not in ds
    xr.testing.assert_identical(ds.speed_end, reference.speed_end)


def test_finished_file_is_reused_and_a_changed_spec_is_not(reference, tmp_path, monkeypatch):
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
    assert not np.array_equal(new.pos.sel(series=0), reference.pos.sel(series=0))
    # other groups' trials keep their keys (global index) and parameters: unchanged bits
    other = {"trial": slice(3, None)}
    np.testing.assert_array_equal(new.speed_end[other], reference.speed_end[other])


def test_poisoned_trials_are_flagged_and_never_touch_their_neighbours():
    robot, settings = robots.load_robot(4), STUDY.settings()
    table = tb.expand(STUDY, 4)
    friction, noise = table.friction.copy(), table.noise_std.copy()
    friction[1], noise[2] = np.nan, np.nan  # trial 1 shares a tile with 0, trial 2 with 3
    bad = table.replace(friction=friction, noise_std=noise)
    devices = jax.local_devices()[:1]
    exe = cp.compile_program(robot, settings, table, TILE, devices, "device")
    plan = pl.Plan(N, TILE, 1, N)
    index = np.arange(4)
    clean = cp.run_trials(exe, table, index, plan, devices, series=index)
    poisoned = cp.run_trials(exe, bad, index, plan, devices, series=index)
    assert poisoned["m.diverged"].tolist() == [False, True, True, False]
    assert not clean["m.diverged"].any()
    assert np.isnan(poisoned["s.pos"][1]).any() and np.isnan(poisoned["s.o"][2]).any()
    for name, value in clean.items():  # metrics and time series
        for row in (0, 3):
            assert value[row].tobytes() == poisoned[name][row].tobytes(), f"{name}[{row}]"


def test_executable_store_loads_the_same_program_without_tracing(tmp_path, monkeypatch):
    """mjx_legs.executables: a stored program is loaded instead of traced and compiled, and
    computes the same bits; an unreadable entry is recompiled over, not trusted."""
    monkeypatch.setenv(executables.ENV, str(tmp_path))
    table = tb.expand(STUDY, 4)
    # The engine's own key for this robot (a RobotSet of the table's bodies), so a program an
    # earlier test compiled in this process is reused. A CPU executable that JAX's persistent
    # compilation cache served instead serializes without all of its code ("Function ... not
    # found" when the stored copy runs): an open problem of the store.
    robot, settings = robots.load_set(4, table.bodies), STUDY.settings()
    devices = jax.local_devices()[:1]
    (exe,) = cp.compile_program(robot, settings, table, TILE, devices, "device")
    args = cp._args(table, np.arange(TILE))
    name = cp._store_name(robot, settings, TILE, "device", (devices[0].id,), args, devices[0])
    assert executables.save(name, exe) == tmp_path / f"{name}.exe"
    assert [p.name for p in tmp_path.iterdir()] == [f"{name}.exe"]  # no temporary file left

    # A fresh process's view: nothing in memory, and tracing forbidden.
    monkeypatch.setattr(cp, "_COMPILED", {})
    monkeypatch.setattr(cp, "_SOURCE", {})
    monkeypatch.setattr(cp, "program", lambda *a: pytest.fail("traced a stored program"))
    (loaded,) = cp.compile_program(robot, settings, table, TILE, devices, "device")
    assert cp.program_source(robot, settings, TILE, devices, "device") == "store"
    a, b = jax.device_get(exe(*args)), jax.device_get(loaded(*args))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes()

    # A damaged entry: a warning and None, so that the caller compiles.
    (tmp_path / f"{name}.exe").write_bytes(b"not an executable")
    with pytest.warns(UserWarning, match="not loadable"):
        assert executables.load(name, devices) is None


def test_executable_store_key_names_the_program_and_its_environment(monkeypatch):
    device = jax.local_devices()[0]
    fields = dict(model="m", tile=2)
    base = executables.key(fields, device)
    assert executables.key(dict(fields), device) == base  # a pure function of its inputs
    assert executables.key(dict(fields, tile=4), device) != base
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", "") + " --xla_dump_to=/tmp/x")
    assert executables.key(fields, device) != base
    monkeypatch.setenv(executables.ENV, "off")
    assert executables.directory() is None and executables.path(base) is None
    monkeypatch.setenv(executables.ENV, "/some/dir")
    assert executables.path(base) == pathlib.Path("/some/dir") / f"{base}.exe"
    monkeypatch.delenv(executables.ENV)  # default: beside JAX's persistent cache, if any
    cache = jax.config.jax_compilation_cache_dir
    assert executables.directory() == (pathlib.Path(cache) / executables.SUBDIR if cache else None)


def test_record_size_formula_matches_the_record():
    robot, settings = robots.load_robot(4), STUDY.settings()
    table = tb.expand(STUDY, 4)
    shapes = jax.eval_shape(
        cp.program(robot, settings),
        *cp._args(table, np.arange(1)),
    )
    record = shapes[1]
    size = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(record))
    assert size == pl.record_bytes(4, settings)


@pytest.mark.slow
def test_xla_cpu_batch_sizes_2_3_5_give_identical_bits(reference, tmp_path):
    """Documents an XLA CPU property the engine does NOT rely on (it fixes the tile instead).

    Measured here (jax 0.11.2, 2-core CPU): batches 2..7 gave per-trial bits identical to each
    other; batches 1, 8, 9 and 10 each gave different ones (last-bit, ~1e-7 differences). If
    this test fails after an upgrade, only the tile-independence of results changed.
    """
    for tile in (3, 5):
        ds = store.load(run(tmp_path / str(tile), tile=tile))
        assert ds.attrs["tile"] == tile
        assert_same_results(ds, reference)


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
    spec.write_text(st.to_json(STUDY))
    return spec


@pytest.mark.slow
def test_device_count_invariance(reference, tmp_path, cache_env):
    """4 devices give the bits of 1; so does a second process that loads the 4 per-device
    executables from the executables store (each onto its own device)."""
    env = dict(cache_env, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    env[executables.ENV] = str(tmp_path / "executables")
    for name, program in (("out", "compiled"), ("again", "store")):
        out = _finish(_worker([_spec_file(tmp_path), tmp_path / name, "--tile", TILE], env))
        assert "devices 4" in out
        ds = store.load(store.result_path(tmp_path / name, "e2e", 4))
        assert ds.attrs["n_devices"] == 4 and ds.attrs["chunk_size"] == 4 * TILE
        assert ds.attrs["program"] == program
        assert_same_results(ds, reference)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_distributed_processes_equal_one(reference, tmp_path, cache_env):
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
    assert_same_results(ds, reference)


@pytest.mark.slow
def test_spmd_placement_runs_and_agrees_to_rounding(reference, tmp_path, cache_env):
    """placement="spmd" (jit over a NamedSharding "trials" mesh, the model closed over).

    Runs on 4 forced CPU devices; its bits differ from the single-device program in the last
    place (measured: up to ~1e-6 on speeds, 1e-5 on loads after 1 s), flags and classes agree.
    """
    env = dict(cache_env, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    args = [_spec_file(tmp_path), tmp_path / "out", "--tile", TILE, "--placement", "spmd"]
    assert "devices 4" in _finish(_worker(args, env))
    ds = store.load(store.result_path(tmp_path / "out", "e2e", 4), lazy=False)
    assert ds.attrs["placement"] == "spmd"
    for name, var in ds.data_vars.items():
        if var.dtype.kind == "f":
            np.testing.assert_allclose(var, reference[name], atol=1e-4, err_msg=name)
        else:
            np.testing.assert_array_equal(var, reference[name], err_msg=name)


def test_studies_run_together_give_each_study_its_separate_results(reference, tmp_path):
    """run_studies: two studies as one table per robot; each file as if it ran alone (on CPU
    the bits of a trial do not depend on its tile's other trials, module docstring)."""
    other = dataclasses.replace(STUDY, name="other", seed=7, save_series=2, groups=STUDY.groups[:2])
    alone = store.load(run(tmp_path / "alone", study=other))
    ran = []
    paths = runner.run_studies([STUDY, other], tmp_path / "together", tile=TILE,
                               progress=False, on_chunk=lambda n, c: ran.append(c))  # fmt: skip
    assert ran == list(range(6))  # one table of 6 + 5 trials: 6 tiles of 2, one chunk each
    first, second = store.load(paths["e2e"][4]), store.load(paths["other"][4])
    assert_same_results(first, reference)
    assert_same_results(second, alone)
    assert first.attrs["run_together"] == second.attrs["run_together"] == "e2e+other"
    assert first.attrs["run_key"] == second.attrs["run_key"] != alone.attrs["run_key"]
    assert not (tmp_path / "together" / "e2e+other-legs4.chunks").exists()


def test_studies_run_together_must_share_settings(monkeypatch):
    monkeypatch.setattr(cp, "compile_program", lambda *a: pytest.fail("compiled"))
    longer = dataclasses.replace(STUDY, name="longer", seconds=2.0)
    with pytest.raises(st.StudyError, match="settings"):
        runner.run_studies([STUDY, longer], "/nonexistent/never-written")
    with pytest.raises(st.StudyError, match="distinct names"):
        runner.run_studies([STUDY, STUDY], "/nonexistent/never-written")


def test_paper_driver_runs_every_kind_on_one_program(reference, tmp_path):
    """sweeps/paper.py: intact, amputation, baselines in one process, one tile, one program."""
    from sweeps import paper

    before = len(cp._COMPILED)
    argv = ["--preset", "quick", "--robots", "4", "--seconds", str(STUDY.seconds)]
    argv += ["--tile", str(TILE), "--out", str(tmp_path), "--no-progress"]
    assert paper.main(argv) == 0
    # The shared Settings and tile are the reference study's: nothing new was compiled.
    assert len(cp._COMPILED) == before
    timing = json.loads((tmp_path / "paper-timing.json").read_text())
    assert list(timing["kinds"]) == ["intact+amputation", "baselines"]
    assert timing["tiles"] == {"4": TILE}
    both = presets.QUICK_TRIALS["intact"] + presets.QUICK_TRIALS["amputation"]
    assert timing["kinds"]["intact+amputation"]["trials"] == {"4": both}
    # (compiled here, or loaded from a store that an earlier test session filled)
    assert timing["kinds"]["baselines"]["robots"]["4"]["program"] in ("compiled", "store")
    intact = store.load(tmp_path / "intact-legs4.nc", lazy=False)
    base = store.load(tmp_path / "baselines-legs4.nc", lazy=False)
    fixed = base.alpha_fixed.values[base.group.values == "fixed"]
    mean_alpha = summary.mean_converged_alpha(intact)
    np.testing.assert_allclose(fixed, mean_alpha, rtol=1e-6)
    amp = store.load(tmp_path / "amputation-legs4.nc", lazy=False)
    assert (amp.amputation_time.values == STUDY.seconds / 2).all()


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--kinds", "intact,walk"], "'walk' is not a study kind"),
        (["--kinds", "baselines"], "baselines need intact"),
        (["--kinds", "baselines,intact"], "intact must run before baselines"),
        (["--robots", "5"], "5"),
        (["--tile", "0"], "--tile = 0"),
    ],
)
def test_paper_driver_rejects_bad_input_before_compiling(argv, says, monkeypatch, capsys):
    from sweeps import paper

    monkeypatch.setattr(cp, "compile_program", lambda *a: pytest.fail("compiled"))
    assert paper.main(argv + ["--out", "/nonexistent/never-written"]) == 2
    assert says in capsys.readouterr().err
