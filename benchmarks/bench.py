"""Benchmark of the closed loop as users run it: MJX on CPU or GPU, and the C engine on the host.

One command (see BENCHMARKS.md for the CPU and GPU runs)::

    python -m benchmarks.bench --robots 4,6 --batches 1,32,256 --seconds 2 --c-engine --out b.json

For each robot and batch size it compiles ``jax.jit(jax.vmap(make_rollout(robot, settings)))``
of the default model with default :class:`mjx_legs.core.loop.Settings` (controller + learning +
sensing + physics substeps + recording; flags override the knobs), a flat batch of (params, key)
as sweeps run it, and reports:

- ``lower_s``, ``compile_s``: tracing + lowering, and XLA compilation, timed apart from running;
  ``cache_hits``: persistent-cache hits during that compilation (only with ``--cache DIR``);
- ``first_call_s``: the first call of the compiled program (not used for throughput);
- ``steps_per_s``: robot-steps per wall second, physics steps x trials / wall s of one call of
  the already-compiled program (median of repeated calls, ``block_until_ready``);
- ``sim_s_per_s``: simulated seconds per wall second, trials x seconds / wall s;
- ``speedup_vs_b1``: steps_per_s relative to batch 1 of the same robot;
  ``leg_steps_per_s``: steps_per_s x legs (compares robots of different size);
- ``program_mb``: XLA's peak memory estimate of this row's compiled program;
  ``peak_mb``: the device's ``peak_bytes_in_use`` (GPU), else the process's max RSS (CPU),
  a process-lifetime peak: a row can show an earlier, larger row's peak;
- ``cores_used``: process CPU s / wall s over the timed calls (on CPU, how many cores the
  run really got; on GPU, the host thread); ``load_1min``: the host's 1-minute load average
  after the row. CPU timings are only as good as the host is idle.

With ``--c-engine`` the same trials run on MuJoCo's C engine (:mod:`mjx_legs.core.cengine`, the
study's ``engine = "c"``) on 1 and on all host cores (``--c-workers``), ``--c-trials-per-worker``
trials per worker process; ``c_over_mjx`` is its throughput on the most workers over MJX's at
the robot's best batch; the agreement of the two (noise off, same start and key) is checked
over the first ``CHECK_TICKS`` ticks. The tables are printed last; ``--out`` gets JSON, and CSV
and Markdown tables beside it.

This module is the entry point (command line and the sweep over robots and batches); the MJX
rows are :mod:`benchmarks.harness`'s, the variants and stages :mod:`benchmarks.variants`'s, the
C-engine rows and the agreement check :mod:`benchmarks.c_engine`'s, the files and tables
:mod:`benchmarks.tables`'.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import math
import pathlib
import sys
import threading
import time

if __package__ in (None, ""):  # run as a script: python benchmarks/bench.py
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import jax

from benchmarks import c_engine, harness, tables
from benchmarks.variants import BASE, Variant, base_options, parse_variant
from mjx_legs.core import cengine
from mjx_legs.core import loop as lp

# --- Constants ------------------------------------------------------------------------------
# Default horizon of a trial [s]: throughput is steady state, so the horizon only has to make
# one call long enough to time (2 s = 54 ticks = 432 physics steps at the default substeps).
DEFAULT_SECONDS = 2.0
# Without --batches, batch sizes grow by --batch-factor from 1 up to --max-batch or the first
# out-of-memory error. Default ceilings: on GPU, one doubling past the largest batch at which
# throughput was still seen rising; on CPU, past the batches where throughput levels off, since
# larger ones only take longer (BENCHMARKS.md, "Figures formerly in the code").
DEFAULT_MAX_BATCH = {"gpu": 16384, "cpu": 64}


# ------------------------------------------------------------------------------------------
# Sweep
# ------------------------------------------------------------------------------------------


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def batch_plan(spec: list[str] | None, robots: list[int], max_batch: int, factor: int):
    """{legs: batch sizes}: ``--batches 1,32`` for every robot, ``--batches 20=1,64`` for one.

    Without a list for a robot: 1, factor, factor^2, ... up to ``max_batch``.
    """
    if factor < 2:
        raise ValueError(f"--batch-factor must be >= 2, got {factor}")
    auto = [factor**i for i in range(int(math.log(max_batch, factor) + 1e-9) + 1)]
    common = [_ints(s) for s in spec or [] if "=" not in s]
    plan = {n: common[-1] if common else auto for n in robots}
    for s in spec or []:
        if "=" in s:
            legs, sizes = s.split("=", 1)
            if int(legs) in plan:
                plan[int(legs)] = _ints(sizes)
    return {n: sorted(set(b)) for n, b in plan.items()}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="4,6,8,20", help="leg counts, e.g. 4,6,8,20")
    ap.add_argument(
        "--batches",
        action="append",
        help="batch sizes for all robots (1,32,256) or one robot (20=1,64,512); repeatable. "
        "Default: 1, x factor, ... up to --max-batch or the first out-of-memory error",
    )
    ap.add_argument("--max-batch", type=int, help="ceiling of the automatic batch sweep")
    ap.add_argument("--batch-factor", type=int, default=2, help="growth of the automatic sweep")
    ap.add_argument("--seconds", type=float, default=DEFAULT_SECONDS, help="simulated s per trial")
    d = lp.Settings()
    ap.add_argument("--substeps", type=int, default=d.substeps)
    ap.add_argument("--solver-iterations", type=int, default=d.solver_iterations)
    ap.add_argument("--ls-iterations", type=int, default=d.ls_iterations)
    ap.add_argument("--record-every", type=int, default=d.record_every)
    ap.add_argument("--min-time", type=float, default=harness.MIN_TIMED_S, help="timed s per row")
    ap.add_argument("--c-engine", action="store_true", help="also time the C engine")
    ap.add_argument("--c-workers", default="1,all", help="worker processes, 'all' = host cores")
    ap.add_argument(
        "--c-trials-per-worker",
        type=int,
        default=c_engine.TRIALS_PER_WORKER,
        help="C-engine trials per worker process",
    )
    ap.add_argument("--no-check", action="store_true", help="skip the C/MJX agreement check")
    ap.add_argument(
        "--check-physics",
        default="jax",
        help="MJX physics checked against the C engine, e.g. jax,warp (Settings.physics)",
    )
    ap.add_argument(
        "--budget-s",
        type=float,
        help="after this wall s, skip MJX rows whose program is not compiled yet (a compiled "
        "row costs only its timing, so it still runs)",
    )
    ap.add_argument("--cache", help="persistent compilation cache directory (off by default)")
    ap.add_argument(
        "--matmul-precision",
        help="jax_default_matmul_precision (e.g. highest: no TF32 on GPU); default: JAX's",
    )
    ap.add_argument(
        "--variant",
        action="append",
        type=parse_variant,
        default=[],
        help="an extra program to time, NAME:key=value,... (Settings fields, matmul_precision, "
        "deterministic=off, xla_* compile options), e.g. sub4:substeps=4; repeatable",
    )
    ap.add_argument(
        "--variant-batches",
        help="batch per robot for the variants, e.g. 6=4096,20=4096 (default: the robot's "
        "largest batch); robots not named get no variant rows when this is given",
    )
    ap.add_argument(
        "--fit",
        help="compile only, at --fit-seconds: does this batch fit in device memory? "
        "e.g. 20=16384 (XLA's peak estimate of the program against the device's limit)",
    )
    ap.add_argument("--fit-seconds", type=float, default=lp.Settings.seconds)
    ap.add_argument(
        "--compile-workers",
        type=int,
        default=1,
        help="compile every program ahead on this many threads, rows timed as their program "
        "is ready (1: compile row by row)",
    )
    ap.add_argument(
        "--compile-first",
        action="store_true",
        help="with --compile-workers: wait until every program has compiled before timing",
    )
    ap.add_argument(
        "--no-deterministic",
        action="store_true",
        help="GPU: compile without xla_gpu_deterministic_ops (studies run with it)",
    )
    ap.add_argument(
        "--out", default="results/bench.json", help="JSON path (CSV and Markdown tables beside it)"
    )
    args = ap.parse_args(argv)
    try:
        c_workers(args.c_workers, 1)
    except ValueError as e:
        ap.error(str(e))
    return args


def c_workers(spec: str, cores: int) -> list[int]:
    """``--c-workers``: "1,all" -> [1, cores] (sorted, distinct); ValueError naming a bad item."""
    out = set()
    for item in spec.split(","):
        item = item.strip()
        if item == "all":
            out.add(cores)
        elif item.isdigit() and int(item) >= 1:
            out.add(int(item))
        else:
            raise ValueError(f"--c-workers {spec!r}: {item!r} is neither a count >= 1 nor 'all'")
    return sorted(out)


def settings_of(args: argparse.Namespace) -> lp.Settings:
    return lp.Settings(
        seconds=args.seconds,
        substeps=args.substeps,
        record_every=args.record_every,
        solver_iterations=args.solver_iterations,
        ls_iterations=args.ls_iterations,
    )


def configure_cache(directory: str | None) -> None:
    """Persistent compilation cache at ``directory``, or none (also overriding the env var)."""
    if directory:
        jax.config.update("jax_compilation_cache_dir", directory)
        jax.config.update("jax_enable_compilation_cache", True)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    else:
        jax.config.update("jax_enable_compilation_cache", False)


def variant_plan(spec: str | None, plan: dict[int, list[int]]) -> dict[int, int]:
    """{legs: batch} of the variant rows: ``6=4096,20=4096``, or each robot's largest batch."""
    if not spec:
        return {n: max(b) for n, b in plan.items()}
    out = {}
    for item in spec.split(","):
        legs, eq, batch = item.partition("=")
        if not eq:
            raise ValueError(f"--variant-batches {spec!r}: expected LEGS=BATCH[,LEGS=BATCH]")
        out[int(legs)] = int(batch)
    return {n: b for n, b in out.items() if n in plan}


def run_benchmark(args: argparse.Namespace) -> dict:
    """Run the sweep described by ``args``; write JSON + CSV after every row; print the table."""
    t_start = time.perf_counter()
    settings = settings_of(args)
    robots = _ints(args.robots)
    env = harness.environment()
    gpu = env["platform"] != "cpu"
    max_batch = args.max_batch or DEFAULT_MAX_BATCH["gpu" if gpu else "cpu"]
    plan = batch_plan(args.batches, robots, max_batch, args.batch_factor)
    variants: list[Variant] = list(args.variant)
    vplan = variant_plan(args.variant_batches, plan) if variants else {}
    base_opts = base_options(env["platform"], not args.no_deterministic)
    env["base_options"] = dict(base_opts)
    env["compile_workers"] = args.compile_workers
    workers = c_workers(args.c_workers, cengine.host_cores())
    result = dict(
        env=env,
        settings=dataclasses.asdict(settings) | dict(n_ticks=settings.n_ticks),
        args=vars(args),
        variants=[dataclasses.asdict(v) for v in variants],
        mjx=[],
        c=[],
        ratio=[],
        agreement=[],
    )
    tables.print_header(env, settings, plan)
    out = pathlib.Path(args.out)

    fits = variant_plan(args.fit, {n: [0] for n in robots}) if args.fit else {}  # {legs: batch}
    fit_settings = dataclasses.replace(settings, seconds=args.fit_seconds)

    def fit_job(n_legs, batch):
        return (n_legs, fit_settings, batch, None, base_opts, "study")

    def job(n_legs, batch, v: Variant = BASE):
        return (n_legs, v.apply(settings), batch, v.precision, base_opts + v.options, v.stage)

    check_physics = [] if args.no_check or not args.c_engine else args.check_physics.split(",")

    def check_job(n_legs, physics):  # the batch-1 program of c_engine.agreement
        return (n_legs, dataclasses.replace(settings, physics=physics), 1, None, base_opts,
                BASE.stage)  # fmt: skip

    lock = threading.Lock()  # compile threads and the main thread both write the files

    def save():
        with lock:
            tables.write_result(out, result)

    futures: dict = {}
    if env["compile_workers"] > 1:
        labels = {job(n, b): ("base", n, b) for n in robots for b in plan[n]}
        for v in variants:
            labels |= {job(n, vplan[n], v): (v.name, n, vplan[n]) for n in robots if n in vplan}
        for ph in check_physics:  # the jax check may be the base program at batch 1
            for n in robots:
                labels.setdefault(check_job(n, ph), (f"check-{ph}", n, 1))
        labels |= {fit_job(n, b): ("fit", n, b) for n, b in fits.items()}
        result["compiled"] = []

        def compiled(j, c):
            name, n, b = labels[j]
            entry = dict(program=name, legs=n, batch=b, done_at_s=time.perf_counter() - t_start)
            if isinstance(c, Exception):
                entry.update(error=str(c).splitlines()[0][:200])
            else:
                entry.update(lower_s=c.lower_s, compile_s=c.compile_s, program_mb=c.program_mb)
            with lock:
                result["compiled"].append(entry)
            print(f"  compiled {name} {n} legs x {b} in {entry.get('compile_s', 0):.0f} s "
                  f"(at {entry['done_at_s']:.0f} s)")  # fmt: skip
            save()

        futures = harness.compile_ahead(list(labels), env["compile_workers"], compiled)
        if args.compile_first:
            concurrent.futures.wait(futures.values())

    def all_compiled() -> None:
        if futures:
            concurrent.futures.wait(futures.values())
            result["precompile_s"] = max(e["done_at_s"] for e in result["compiled"])
            print(f"compiled {len(futures)} programs on {env['compile_workers']} threads "
                  f"in {result['precompile_s']:.0f} s")  # fmt: skip

    def over_budget() -> bool:
        return bool(args.budget_s) and time.perf_counter() - t_start > args.budget_s

    def mjx_row(n_legs, batch, v: Variant = BASE) -> dict:
        j = job(n_legs, batch, v)
        if over_budget() and not (j in futures and futures[j].done()):
            return dict(engine="mjx", variant=v.name, legs=n_legs, batch=batch,
                        status="skipped (budget)")  # fmt: skip
        if j in futures:
            futures[j].result()  # its program, compiled ahead (an error is the row's own)
        _, s, b, precision, options, stage = j
        return harness.bench_mjx(n_legs, s, b, args.min_time, precision, options, v.name, stage)

    # MJX rows first (each as soon as its program is ready), then the C engine and the
    # agreement check once nothing compiles any more: the C engine uses every core of the host.
    for n_legs in robots:
        for batch in plan[n_legs]:
            row = mjx_row(n_legs, batch)
            result["mjx"].append(row)
            tables.print_row(row)
            save()
            if row["status"] == "oom":
                break  # larger batches will not fit either
        for v in variants:
            if n_legs in vplan:
                row = mjx_row(n_legs, vplan[n_legs], v)
                result["mjx"].append(row)
                tables.print_row(row)
                save()
    all_compiled()
    save()
    for n_legs in robots if args.c_engine else ():
        for w in workers:
            trials = w * args.c_trials_per_worker
            row = c_engine.bench_c(n_legs, settings, w, trials, args.min_time)
            result["c"].append(row)
            tables.print_row(row)
        result["ratio"].append(c_engine.ratio_row(n_legs, result))
        for ph in check_physics:
            if over_budget() and check_job(n_legs, ph) not in harness.compiled_keys():
                print(f"  agreement {n_legs} legs {ph}: skipped (budget; batch 1 not compiled)")
                continue
            s = dataclasses.replace(settings, physics=ph)
            for row in c_engine.agreement(n_legs, s, options=base_opts):
                row["physics"] = ph
                result["agreement"].append(row)
                tables.print_agreement(row)
        save()
    for n_legs, batch in fits.items():
        row = harness.fit_row(n_legs, batch, fit_settings, base_opts)
        result.setdefault("fit", []).append(row)
        print(f"  fit {n_legs} legs x {batch} trials x {fit_settings.seconds} s: {row}")
    result["total_s"] = time.perf_counter() - t_start
    tables.write_result(out, result)
    tables.print_table(result)
    print(f"wrote {out} (+ .csv, .md) in {result['total_s']:.0f} s")
    return result


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    configure_cache(args.cache)
    if args.matmul_precision:
        jax.config.update("jax_default_matmul_precision", args.matmul_precision)
    return run_benchmark(args)


if __name__ == "__main__":
    main()
