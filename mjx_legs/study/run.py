"""Running a study: one compiled program per robot, chunked, spread over devices, resumable.

``run_study(spec, out_dir)`` runs every trial of a :class:`mjx_legs.study.spec.Study` on each of
its robots and writes ``<out_dir>/<study>-legs<n>.nc`` (see :mod:`mjx_legs.study.store`).

Execution model
---------------
- **One program per robot.** ``jax.jit(jax.vmap(trial))`` where ``trial`` = rollout + every
  metric of :func:`mjx_legs.core.metrics.trial_metrics` (:func:`mjx_legs.core.trial.make_trial`,
  :func:`mjx_legs.study.compile.program`), all in one XLA program. Learner modes,
  rates, noise, amputation patterns and friction are traced, so one program runs every group.
- **Engines.** The study's ``engine`` (:mod:`mjx_legs.core.engines`): MJX runs that program;
  an engine without study executables (``Engine.study_program`` false: the C engine) runs each
  chunk's rows through its own ``run_trials``, the metrics on the host
  (:func:`mjx_legs.study.compile.run_trials_engine`). Chunks, keys and files are the same.
- **Tiles.** The program is compiled for ONE batch shape, ``tile`` trials on one device. Tiles
  are a fixed partition of the global trial indices (tile k = trials k*tile .. k*tile+tile-1;
  the study's last tile padded by repeating its last trial, the padding dropped), so which
  trials share a batch never depends on the chunk size or the device count.
- **Calls and devices.** A call runs up to one tile per local device. The same single-device
  executable runs on every device ("device" placement, the default), dispatched
  asynchronously so that all devices run at once. ``placement="spmd"`` instead compiles one
  program over a 1-D ``"trials"`` mesh with ``NamedSharding`` inputs; see bit-identity below.
- **Chunks.** ``chunk_size`` trials (a whole number of tiles; default one call, tile x local
  devices) are one resumable unit, written atomically to
  ``<study>-legs<n>.chunks/chunk-00012-<key>.npz``. Chunks only group tiles on the host.
- **Hosts.** Under ``jax.distributed`` chunk i belongs to process ``i % process_count``; each
  process writes its own chunk files into the shared output directory (a file system all
  hosts see), process 0 waits for all of them and assembles the final file, the others wait
  for that file. Each process builds the MJX model on its own first local device (the default of
  ``rollout.make_rollout``).
- **Resume.** Finished chunk files are skipped; a killed sweep loses at most the chunks in
  flight. The key in each chunk's name hashes everything that can change a bit of its results
  (:func:`mjx_legs.study.provenance.run_key`): the study as seen by this robot, the model, the
  code of the result-producing modules, chunk size, tile, placement, platform, device kind and
  versions. A changed spec therefore never reuses stale chunks.
- **Compile ahead.** All robots' programs start compiling at once on background threads
  (tracing takes turns on the GIL, XLA compilations overlap), and each robot runs as soon as
  its own program is ready, while the others still compile: a cold study costs about the
  slowest compilation plus the run, not the sum of the compilations. Under MuJoCo Warp
  (``physics = "warp"``) the robots run only once every program is ready
  (``_Run.compiled_ahead``).
- **Stored programs.** Each executable is also kept by :mod:`mjx_legs.study.executables` (when a
  store directory is set: by default beside JAX's persistent compilation cache), so a later
  process loads it instead of tracing, lowering and compiling it again.
- **Keys.** Trial i's JAX key is ``fold_in(key(study seed), i)`` (i = global trial index;
  :func:`mjx_legs.study.provenance.trial_key`).
- **Studies together.** ``run_studies`` runs several studies with the same robots and
  settings as one table per robot (rows study by study), so they share tiles, calls and
  chunks (``<a>+<b>-legs<n>.chunks``), and splits the results into one file per study. Each
  trial keeps its study's seed and index, hence its key; only the tiles' composition differs
  from a separate run.

Bit-identity rules (the measurements behind them: BENCHMARKS.md, "Bit identity of the engine";
tests/study/test_run.py checks the CPU ones the engine relies on)
- On CPU, per-trial bits depend on the compiled batch size (batch 1 differs from 2 and more):
  hence one compiled tile, ``MIN_TILE = 2``, the tile in the chunk key, and a tile chosen
  without regard to the device count. The same single-device executable on several (forced
  host) devices or in several jax.distributed processes gives identical bits, and so do other
  chunk sizes and resumed runs.
- An SPMD program (NamedSharding over several devices) differs in the last bits from the
  single-device program: hence "device" placement by default.
- On GPU, scatter-adds with atomics make a repeated run of the same executable differ, and
  per-trial bits depend on the batch composition: hence aligned tiles, and run_study asks for
  deterministic kernels (DETERMINISTIC_FLAG) unless told not to.
- The rollout closes over the MJX model (``mjx.put_model``, committed to device 0). Under jit
  the closed-over arrays become program constants, so a sharded call needs no explicit
  replication; across processes a process cannot close over another's device: hence
  make_rollout's local-device default.
- A trial that produces NaN (e.g. NaN friction or noise) is flagged by ``diverged`` in its own
  row; the other trials of its tile are bit-identical to a clean run (vmapped trials never mix).

Memory and tiles: :mod:`mjx_legs.study.plan`; the program and its compilation:
:mod:`mjx_legs.study.compile`; keys and metadata: :mod:`mjx_legs.study.provenance`.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import os
import pathlib
import shutil
import time
import warnings
from collections.abc import Callable, Mapping, Sequence

import jax
import numpy as np
from tqdm import tqdm

from mjx_legs.core import engines, robots
from mjx_legs.core import loop as lp
from mjx_legs.study import compile as cp
from mjx_legs.study import plan as pl
from mjx_legs.study import presets, provenance, schema, store, studyfile, validation
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb
from mjx_legs.study.presets import REFERENCE_TRIALS

POLL_S = 2.0  # [s] how often process 0 looks for other processes' chunk files


# --- Running studies --------------------------------------------------------------------------


def run_study(
    spec: st.Study | str | os.PathLike,
    out_dir: str | os.PathLike,
    chunk_size: int | None = None,
    progress: bool = True,
    **options,
) -> dict[int, pathlib.Path]:
    """Run every trial of ``spec`` on each robot; returns {n_legs: path of the results file}.

    spec: a Study or a study file. Options as for :func:`run_studies`.
    """
    study = spec if isinstance(spec, st.Study) else studyfile.load(spec)
    return run_studies([study], out_dir, chunk_size, progress, **options)[study.name]


def run_studies(
    specs: Sequence[st.Study | str | os.PathLike],
    out_dir: str | os.PathLike,
    chunk_size: int | None = None,
    progress: bool = True,
    *,
    tile: int | Mapping[int, int] | None = None,
    memory_budget: int | None = None,
    devices: Sequence | None = None,
    placement: str = "device",
    keep_chunks: bool = False,
    on_chunk: Callable[[int, int], None] | None = None,
    wait_timeout: float | None = None,
    deterministic: bool = True,
) -> dict[str, dict[int, pathlib.Path]]:
    """Run several studies together: on each robot their trials form one table, so they share
    tiles, calls and chunks (fewer, fuller calls: on a GPU a small call costs about as much as
    a full one). Returns {study name: {n_legs: path of its results file}}.

    The studies must share robots, settings and ``series_every``. Each trial keeps its own
    study's seed and index, hence its key and parameters; each study still gets its own
    results file. What changes is only which trials share a tile, as with a different tile
    size (the module docstring says when that changes bits); the run key covers it.

    chunk_size: trials per chunk file (default: one call), rounded up to whole tiles. tile:
    trials per device per call, one number or {n_legs: tile} (default, and for robots a
    mapping leaves out: from the memory budget [bytes per device]). devices: local devices to
    use (default all). placement: "device" or "spmd" (module doc). keep_chunks: keep the
    chunk files after assembling. on_chunk(n_legs, chunk index): called after each chunk file
    is written (progress hooks). wait_timeout: [s] how long processes wait for each other's
    files (None: forever). deterministic: ask XLA for deterministic GPU kernels
    (DETERMINISTIC_FLAG; only possible before the first device is touched). Without them GPU
    results are not reproducible, so such a run never reuses chunks.

    Everything is validated before anything is compiled; finished results files with the
    same run key are returned as they are. Under jax.distributed every process returns once
    process 0 has written the files.
    """
    studies = tuple(s if isinstance(s, st.Study) else studyfile.load(s) for s in specs)
    for study in studies:
        validation.validate(study)
        st.check_resolved(study)
    _check_together(studies)
    if placement not in cp.PLACEMENTS:
        raise schema.StudyError(f"placement = {placement!r}: one of {', '.join(cp.PLACEMENTS)}")
    tiles = {f"tile[{n}]": v for n, v in tile.items()} if isinstance(tile, Mapping) else {}
    options = {"chunk_size": chunk_size, "memory_budget": memory_budget}
    for name, v in (options | (tiles or {"tile": tile})).items():
        pl.check_option(name, v)
    robot_list = studies[0].robots
    parts = {n: [tb.expand(s, n) for s in studies] for n in robot_list}  # host-side, no JAX
    deterministic = deterministic and cp.request_deterministic_gpu()
    run = _Run(
        studies=studies,
        out_dir=pathlib.Path(out_dir),
        devices=list(devices or jax.local_devices()),
        placement=placement,
        deterministic=deterministic,
        plan_options=dict(chunk_size=chunk_size, tile=tile, memory_budget=memory_budget),
        progress=progress,
        keep_chunks=keep_chunks,
        on_chunk=on_chunk,
        wait_timeout=wait_timeout,
    )
    if run.devices[0].platform != "cpu" and not deterministic:
        warnings.warn(
            f"XLA_FLAGS lacks {cp.DETERMINISTIC_FLAG} (set it before jax starts): GPU results "
            "are not reproducible bit for bit, and chunks will not be reused",
            stacklevel=2,
        )
    jobs = {n: _Job.of(studies, parts[n]) for n in robot_list}
    with concurrent.futures.ThreadPoolExecutor(max(1, len(jobs))) as pool:
        run.pending = {n: pool.submit(run.compile, jobs[n]) for n in robot_list}
        paths = {n: run.robot(jobs[n]) for n in robot_list}
    return {s.name: {n: paths[n][i] for n in robot_list} for i, s in enumerate(studies)}


def _check_together(studies: tuple[st.Study, ...]) -> None:
    """Studies run together share robots, settings and series_every, and differ in name."""
    if not studies:
        raise schema.StudyError("no study to run")
    first = studies[0]
    names = [s.name for s in studies]
    if len(set(names)) != len(names):
        raise schema.StudyError(f"studies run together need distinct names, got {names}")
    for s in studies[1:]:
        for field, a, b in (
            ("robots", first.robots, s.robots),
            ("settings", first.settings(), s.settings()),
            ("engine", first.engine, s.engine),
            ("series_every", first.series_every, s.series_every),
        ):
            if a != b:
                raise schema.StudyError(
                    f"studies {first.name!r} and {s.name!r} cannot run together: {field} "
                    f"{a!r} against {b!r} (run them one at a time)"
                )


@dataclasses.dataclass(frozen=True)
class _Job:
    """The trials of one or more studies on one robot, as one table (rows study by study)."""

    studies: tuple[st.Study, ...]
    table: tb.TrialTable  # the studies' tables, one after another (tb.concat_tables)
    offsets: tuple[int, ...]  # first row of each study
    sizes: tuple[int, ...]  # rows of each study

    @classmethod
    def of(cls, studies, tables) -> _Job:
        sizes = tuple(len(t) for t in tables)
        offsets = tuple(int(o) for o in np.cumsum((0,) + sizes[:-1]))
        return cls(tuple(studies), tb.concat_tables(tables), offsets, sizes)

    @property
    def name(self) -> str:
        """``intact+amputation``: names the chunk directory and the results' ``run_together``."""
        return "+".join(s.name for s in self.studies)

    @property
    def n_legs(self) -> int:
        return self.table.n_legs

    def series(self) -> np.ndarray:
        """Rows whose time series are saved (each study's tb.series_trials)."""
        rows = [
            o + tb.series_trials(s, self.table.take(np.arange(o, o + n)))
            for s, o, n in zip(self.studies, self.offsets, self.sizes, strict=True)
        ]
        return np.concatenate(rows).astype(np.int64)

    def split(self, results: dict[str, np.ndarray], i: int) -> tuple[tb.TrialTable, dict]:
        """Study i's table and results, rows and series renumbered from 0."""
        o, n = self.offsets[i], self.sizes[i]
        rows = slice(o, o + n)
        out = {k: v[rows] for k, v in results.items() if k == "trial" or k.startswith("m.")}
        out["trial"] = out["trial"] - o
        series = results["series_trial"]
        keep = (series >= o) & (series < o + n)
        out["series_trial"] = series[keep] - o
        out |= {k: v[keep] for k, v in results.items() if k.startswith("s.")}
        return self.table.take(np.arange(o, o + n)), out


@dataclasses.dataclass
class _Run:
    """One run_studies call: its options, and running one robot's job."""

    studies: tuple[st.Study, ...]
    out_dir: pathlib.Path
    devices: list
    placement: str
    deterministic: bool
    plan_options: dict
    progress: bool
    keep_chunks: bool
    on_chunk: Callable[[int, int], None] | None
    wait_timeout: float | None
    # {n_legs: Future of compile()}: set by run_studies, which starts every robot's compilation.
    pending: dict = dataclasses.field(default_factory=dict)
    # {n_legs: {"compile_wait_s", "run_s", "chunks_run", "program"}} of this process: the
    # seconds its turn waited for the program (less than the compile time when it compiled
    # ahead) and ran chunks, and where the program came from (program_source). Written to the
    # results files' attributes, so wall times stay with the results.
    timing: dict = dataclasses.field(default_factory=dict)

    @property
    def settings(self) -> lp.Settings:
        return self.studies[0].settings()

    @property
    def engine(self) -> engines.Engine:
        return engines.get(self.studies[0].engine)

    def _state(self, job: _Job):
        """(robot, plan, run key, results paths, chunk dir, chunks this process must run)."""
        robot = robots.load_set(job.n_legs, job.table.variants)
        opts = dict(self.plan_options)
        if isinstance(opts["tile"], Mapping):
            opts["tile"] = opts["tile"].get(robot.n_legs)
        plan = pl.make_plan(robot, self.settings, len(job.table), self.devices, **opts)
        key = provenance.run_key(
            job.studies, robot, plan, self.devices, self.placement, self.deterministic
        )
        finals = [store.result_path(self.out_dir, s.name, robot.n_legs) for s in job.studies]
        if all(store.read_attr(f, "run_key") == key for f in finals):
            return robot, plan, key, finals, None, []
        cdir = store.chunk_dir(self.out_dir, job.name, robot.n_legs)
        pid, n_proc = jax.process_index(), jax.process_count()
        todo = [
            c
            for c in range(plan.n_chunks)
            if c % n_proc == pid and not store.chunk_path(cdir, c, key).exists()
        ]
        return robot, plan, key, finals, cdir, todo

    def compile(self, job: _Job) -> list | None:
        """The executables of this robot's program, or None when no chunk is left to run."""
        robot, plan, _, _, _, todo = self._state(job)
        if not self.engine.study_program:  # no compiled program: e.g. the C engine's physics
            return None
        return self._executables(robot, plan, job) if todo else None

    def _executables(self, robot, plan, job: _Job) -> list:
        return cp.compile_program(
            robot, self.settings, job.table, plan.tile, self.devices, self.placement
        )

    def compiled_ahead(self, n_legs: int) -> list | None:
        """The robot's executables compiled ahead (None: none), once they are ready. Under
        MuJoCo Warp, only once every robot's program is ready: Warp captures a CUDA graph at a
        program's first launch, and a compilation on another thread meanwhile (XLA allocates
        and autotunes on the GPU) can break the capture."""
        pending = self.pending.get(n_legs)
        if self.settings.physics == "warp":
            concurrent.futures.wait(self.pending.values())
        return pending.result() if pending is not None else None

    def robot(self, job: _Job) -> list[pathlib.Path]:
        """Run (or resume, or reuse) one robot's trials; returns its results files."""
        robot, plan, key, finals, cdir, todo = self._state(job)
        if cdir is None:
            return finals
        pid = jax.process_index()
        if todo:
            self.chunks(robot, job, plan, key, cdir, todo)
        if pid == 0:
            self.assemble(robot, job, plan, key, cdir, finals)
        else:
            # Wait for process 0's files: processes then leave together, and none sits in
            # jax.distributed's shutdown barrier (which times out after 5 min, killing all).
            left = lambda: [f for f in finals if store.read_attr(f, "run_key") != key]  # noqa: E731
            _wait_for(left, self.wait_timeout)
        return finals

    def chunks(self, robot, job: _Job, plan, key, cdir, todo) -> None:
        """Compile, then run and write the chunks ``todo``, with a progress bar."""
        series, every = job.series(), job.studies[0].series_every
        label = f"{job.name} legs{robot.n_legs}"
        with tqdm(total=len(todo), desc=label, unit="chunk", disable=not self.progress) as bar:
            bar.set_postfix_str(f"compiling {plan.tile} trials/device x {plan.n_devices} device(s)")
            t0 = time.perf_counter()
            exe = self.compiled_ahead(robot.n_legs)
            if self.engine.study_program:
                exe = exe or self._executables(robot, plan, job)
            waited = time.perf_counter() - t0
            bar.set_postfix_str(f"compiled (waited {waited:.0f} s)")
            done, t0 = 0, time.perf_counter()
            for c in todo:
                index = plan.chunk(c)
                if self.engine.study_program:
                    chunk = cp.run_trials(exe, job.table, index, plan, self.devices,
                                          self.placement, series, every)  # fmt: skip
                else:
                    chunk = cp.run_trials_engine(self.engine, robot, self.settings, job.table,
                                                 index, series, every)  # fmt: skip
                store.write_chunk(store.chunk_path(cdir, c, key), chunk, key)
                done += len(index)
                bar.update(1)
                bar.set_postfix_str(f"{done / (time.perf_counter() - t0):.2f} trials/s")
                if self.on_chunk is not None:
                    self.on_chunk(robot.n_legs, c)
        self.timing[robot.n_legs] = dict(
            compile_wait_s=waited,
            run_s=time.perf_counter() - t0,
            chunks_run=len(todo),
            program=cp.program_source(robot, self.settings, plan.tile, self.devices, self.placement)
            if self.engine.study_program
            else f"{self.engine.name} engine",
        )

    def assemble(self, robot, job: _Job, plan, key, cdir, finals) -> None:
        """Wait for every chunk file, then write each study's results file (process 0)."""
        paths = [store.chunk_path(cdir, c, key) for c in range(plan.n_chunks)]
        _wait_for(lambda: [p for p in paths if not p.exists()], self.wait_timeout)
        results = store.concat_chunks([store.read_chunk(p) for p in paths])
        results.setdefault("series_trial", np.zeros(0, np.int64))
        t = self.timing.get(robot.n_legs)  # absent when every chunk was on disk already
        for i, (study, final) in enumerate(zip(job.studies, finals, strict=True)):
            table, part = job.split(results, i)
            times = study.settings().record_times()[:: study.series_every]
            attrs = provenance.metadata(
                study, robot, plan, self.devices, key, self.placement, self.deterministic
            )
            attrs["run_together"] = job.name
            if t:  # this process's share: a resumed run reports only the chunks it ran
                attrs |= t | {"wall_s": t["compile_wait_s"] + t["run_s"]}
            store.write_dataset(
                store.build_dataset(table, part, robot.leg_names, times, attrs), final
            )
        if not self.keep_chunks:
            shutil.rmtree(cdir, ignore_errors=True)


def _wait_for(missing: Callable[[], list], timeout: float | None) -> None:
    """Block until ``missing()`` (files other processes write) is empty."""
    start = time.monotonic()
    while left := missing():
        if timeout is not None and time.monotonic() - start > timeout:
            raise TimeoutError(f"{len(left)} files still missing after {timeout} s: {left[0]}")
        time.sleep(POLL_S)


# --- The baselines' reference alpha -----------------------------------------------------------


def fixed_alpha_reference(
    study: st.Study,
    out_dir,
    intact: str | os.PathLike | None = None,
    reference_trials: int | None = None,
    preset: str = "quick",
    **run_opts,
) -> dict[int, float]:
    """{n_legs: mean converged alpha of intact adaptive runs} for the baselines' fixed group.

    Read from ``intact`` (a results file, or a directory holding ``*-legs<n>.nc``); otherwise
    an intact study with the same robots, horizon and randomization is run first
    (``reference_trials`` trials, default the preset's REFERENCE_TRIALS).
    """
    validation.validate(study)  # every error shows before the reference run compiles
    if intact is not None:
        paths = {n: _intact_file(pathlib.Path(intact), n) for n in study.robots}
    else:
        trials = reference_trials or REFERENCE_TRIALS[preset]
        ref = dataclasses.replace(
            study,
            name=f"{study.name}-intact-reference",
            groups=(st.Group(name="intact", trials=trials),),
        )
        paths = run_study(ref, out_dir, **run_opts)
    return {n: presets.mean_converged_alpha(store.load(p, lazy=False)) for n, p in paths.items()}


def _intact_file(path: pathlib.Path, n_legs: int) -> pathlib.Path:
    if path.is_file():
        if store.read_attr(path, "n_legs") not in (n_legs, None):
            raise FileNotFoundError(f"--intact {path} holds another robot, not {n_legs} legs")
        return path
    found = sorted(path.glob(f"*-legs{n_legs}.nc"))
    preferred = [p for p in found if p.name.startswith("intact-")]
    if not (preferred or found):
        raise FileNotFoundError(f"--intact {path}: no results file *-legs{n_legs}.nc in it")
    return (preferred or found)[0]
