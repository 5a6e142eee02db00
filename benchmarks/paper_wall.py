"""Wall time of the full paper study, cold and with a warm compilation cache.

    python -m benchmarks.paper_wall --out results/paper_wall                 # 4 robots, all kinds
    python -m benchmarks.paper_wall --out DIR --physics warp --per-robot     # Warp, robots at once
    python -m benchmarks.paper_wall --out DIR --robots 4 --seconds 1 --tile 2 --trials 2  # CPU

"The paper study" is model.md §5's intact (200 trials), amputation (500 trials) and baselines
(5 x 200 trials) studies on the 4-, 6-, 8- and 20-legged robots, 30 s each:
``sweeps/paper.py`` (``--kinds`` picks fewer: ``intact,amputation`` is the 4 x 700-trial core).
This script runs that command twice, each time in fresh processes (interpreter start, imports,
device start-up and writing the results files all count):

1. **cold**: an empty JAX persistent compilation cache (``<out>/jax_cache``, deleted first),
   and an empty executables store (``mjx_legs.study.executables``) inside it (``--no-store``: none,
   so that the warm run traces every program again and JAX's cache alone saves the rest);
2. **warm**: the same cache and store, now filled by the cold run, and a new output
   directory (so no finished chunk is reused: every trial runs again, only the compilation
   and tracing are saved).

``--per-robot`` runs one ``sweeps/paper.py`` process per robot, all at once, each into its own
directory ``<run>/legs<N>`` and, on a GPU, with an equal share of the card's memory
(``XLA_PYTHON_CLIENT_MEM_FRACTION``): a run's wall time is then the slowest process's. It is the
lever for a physics whose step is bound by latency rather than by the batch (BENCHMARKS.md,
MuJoCo Warp), where one process leaves the card mostly idle. Without more, processes on one GPU
take turns in time slices; ``--mps`` runs each timed run under the CUDA Multi-Process Service
(its control daemon started for the run and stopped after it, pipe and log directories under
``<out>/mps``, given to the processes in their environment), so that their kernels run side
by side.

It then checks that the warm run's results are bit-identical to the cold run's (the cached
executables are the same programs). ``--stage cold`` and then ``--stage warm`` run the two
halves as separate commands, for a machine that limits one command's time: the warm stage
reuses the cache and the cold results left in ``--out`` and completes the same JSON.
Prints a table last and writes ``<out>/paper_wall.json``:
both runs' wall times, each process's timing file (``paper-timing.json``: calls, tiles) and
what was timed: model, substeps, engine, physics and the card.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

from mjx_legs.study import executables

ROOT = pathlib.Path(__file__).resolve().parent.parent
ALL_KINDS = "intact,amputation,baselines"
# A GPU's memory shared by concurrent processes: each takes this fraction over their number
# (XLA preallocates 75 % by default, so a second process would find none left).
GPU_MEMORY_SHARE = 0.9


def run_paper(
    out: pathlib.Path,
    cache: pathlib.Path,
    extra: list[str],
    use_store: bool = True,
    robots: list[str] | None = None,
    env_extra: dict[str, str] | None = None,
) -> dict:
    """Run sweeps/paper.py in fresh processes, at once: one with ``extra``, or one per robot
    of ``robots`` (into ``out/legs<N>``), with ``env_extra`` added to their environment.
    Returns the wall time [s] of all of them, each process's own wall time and timing file
    (keyed by its robots)."""
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache), PYTHONUNBUFFERED="1")
    env |= env_extra or {}
    env[executables.ENV] = str(cache / executables.SUBDIR) if use_store else "off"
    jobs = {"all": (out, extra)}
    if robots:
        jobs = {n: (out / f"legs{n}", [*extra, "--robots", n]) for n in robots}
        env.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", f"{GPU_MEMORY_SHARE / len(jobs):.3f}")
    procs = {}
    t0 = time.perf_counter()
    for name, (where, flags) in jobs.items():
        cmd = [sys.executable, str(ROOT / "sweeps" / "paper.py"), "--out", str(where)]
        cmd += ["--no-progress", *flags]
        print("$ " + " ".join(cmd), flush=True)
        procs[name] = subprocess.Popen(cmd, env=env)
    walls = {}  # each process's own wall time, read as it ends (not in start order)
    while len(walls) < len(procs):
        for name, proc in procs.items():
            if name in walls or proc.poll() is None:
                continue
            if proc.returncode:
                for other in procs.values():
                    other.kill()
                raise subprocess.CalledProcessError(proc.returncode, proc.args)
            walls[name] = time.perf_counter() - t0
        time.sleep(0.1)
    wall = time.perf_counter() - t0
    processes = {
        name: dict(wall_s=walls[name], timing=json.loads((where / "paper-timing.json").read_text()))
        for name, (where, _) in jobs.items()
    }
    return dict(wall_s=wall, processes=processes, cache_files=_count_files(cache))


MPS_CONTROL = "nvidia-cuda-mps-control"  # the CUDA driver's Multi-Process Service control


def mps_control() -> str:
    """The path of the MPS control program; SystemExit saying so where it is missing."""
    control = shutil.which(MPS_CONTROL)
    if control is None:
        raise SystemExit(f"--mps: {MPS_CONTROL} is not on PATH (it comes with the CUDA driver)")
    return control


@contextlib.contextmanager
def mps_daemon(where: pathlib.Path):
    """The CUDA Multi-Process Service for the duration: its control daemon started with its
    pipe and log directories under ``where``, stopped after. Yields the environment variables
    through which the processes started meanwhile find it."""
    control = mps_control()
    where = where.resolve()
    dirs = {"CUDA_MPS_PIPE_DIRECTORY": where / "pipe", "CUDA_MPS_LOG_DIRECTORY": where / "log"}
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    env = {k: str(d) for k, d in dirs.items()}
    try:
        subprocess.run([control, "-d"], env=dict(os.environ, **env), check=True)
        yield env
    finally:
        subprocess.run([control], input="quit\n", text=True, env=dict(os.environ, **env))


def _count_files(path: pathlib.Path) -> int:
    return sum(1 for p in path.rglob("*") if p.is_file()) if path.exists() else 0


def identical_results(a: pathlib.Path, b: pathlib.Path) -> dict[str, bool]:
    """{file: every data variable bit-identical} for the .nc files under run ``a`` (relative
    paths) against the same files under ``b``."""
    import numpy as np

    from mjx_legs.study import store

    out = {}
    for path in sorted(a.rglob("*.nc")):
        name = str(path.relative_to(a))
        x, y = store.load(path, lazy=False), store.load(b / name, lazy=False)
        out[name] = all(
            np.array_equal(np.asarray(x[k].values), np.asarray(y[k].values), equal_nan=True)
            for k in x.data_vars
        )
    return out


def _cold_result(saved: pathlib.Path, result: dict) -> dict:
    """The JSON of an earlier ``--stage cold`` run at ``saved``, checked to be of the same
    command as ``result`` (a warm run times the programs of the same cold run)."""
    if not saved.exists():
        raise SystemExit(f"--stage warm: no cold run at {saved} (run --stage cold first)")
    cold = json.loads(saved.read_text())
    for k, v in result.items():
        if cold.get(k) != v:
            raise SystemExit(
                f"--stage warm: {k} = {v!r}, but the cold run at {saved} had {cold.get(k)!r}"
            )
    return cold


def timed(timings: list[dict]) -> dict:
    """What a run timed, from its processes' timing files: model, substeps, engine, physics and
    card (the first process's), and the robots of all of them."""
    first = timings[0]
    robots = sorted({n for t in timings for n in t.get("study", {}).get("robots", [])})
    return dict(first.get("study", {}), robots=robots, device=first["device"],
                platform=first.get("platform"))  # fmt: skip


def main(argv=None) -> dict:
    from mjx_legs.study import presets

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/paper_wall"))
    ap.add_argument("--preset", default="paper", help="study preset (quick: the CPU-sized one)")
    ap.add_argument("--kinds", default=ALL_KINDS, help=f"study kinds (default {ALL_KINDS})")
    ap.add_argument("--robots", help="leg counts (default: the preset's; paper: 4,6,8,20)")
    ap.add_argument("--seconds", type=float, help="simulated time per trial (default 30)")
    ap.add_argument("--tile", type=int, help="trials per device and call, every robot")
    ap.add_argument("--trials", type=int, help="trials of every group (default: the preset's)")
    ap.add_argument("--engine", help="the study engine (default: the preset's, mjx)")
    ap.add_argument("--physics", help="the mjx engine's physics: jax (default) or warp")
    ap.add_argument("--per-robot", action="store_true", help="one process per robot, at once")
    ap.add_argument("--no-store", action="store_true", help="JAX's cache only (no exe store)")
    ap.add_argument("--mps", action="store_true", help="under the CUDA Multi-Process Service")
    ap.add_argument(
        "--stage",
        choices=("both", "cold", "warm"),
        default="both",
        help="run both (default), or only the cold run, or only the warm run after a cold one",
    )
    args = ap.parse_args(argv)
    extra = ["--preset", args.preset, "--kinds", args.kinds]
    for flag, value in (
        ("--seconds", args.seconds),
        ("--tile", args.tile),
        ("--trials", args.trials),
        ("--engine", args.engine),
        ("--physics", args.physics),
    ):
        if value is not None:
            extra += [flag, str(value)]
    robots = args.robots or ",".join(map(str, presets.preset(args.preset, "intact").robots))
    per_robot = robots.split(",") if args.per_robot else None
    if not per_robot:
        extra += ["--robots", robots]
    cache, saved = args.out / "jax_cache", args.out / "paper_wall.json"

    def save():  # after every stage: a run cut short keeps what it measured
        saved.write_text(json.dumps(result, indent=1))

    use_store = not args.no_store
    result = dict(command_extra=extra, robots=robots, per_robot=bool(per_robot),
                  executables_store=use_store, mps=args.mps)  # fmt: skip
    if args.mps:
        mps_control()  # refused before anything runs
    service = (lambda: mps_daemon(args.out / "mps")) if args.mps else contextlib.nullcontext
    if args.stage == "warm":
        result = _cold_result(saved, result)
    else:
        for d in (cache, args.out / "cold"):
            shutil.rmtree(d, ignore_errors=True)
        args.out.mkdir(parents=True, exist_ok=True)
        with service() as env:
            result["cold"] = run_paper(args.out / "cold", cache, extra, use_store, per_robot, env)
        result["timed"] = timed([p["timing"] for p in result["cold"]["processes"].values()])
        save()
    if args.stage == "cold":
        print(f"\ncold run: {result['cold']['wall_s']:.1f} s (then --stage warm)")
        return result
    shutil.rmtree(args.out / "warm", ignore_errors=True)
    with service() as env:
        result["warm"] = run_paper(args.out / "warm", cache, extra, use_store, per_robot, env)
    result["identical"] = identical_results(args.out / "cold", args.out / "warm")
    save()

    t = result["timed"]
    print(f"\n== paper study ({args.kinds}; robots {robots}"
          f"{', one process each' if per_robot else ''}) on {t['device']}: model {t['model']}, "
          f"{t['substeps']} substeps, engine {t['engine']}, physics {t['physics']} ==")  # fmt: skip
    print("run    wall s  process: wall s, in-process s, per kind [s]")
    for name in ("cold", "warm"):
        r = result[name]
        for proc, pr in r["processes"].items():
            kinds = pr["timing"]["kinds"]
            cells = ", ".join(f"{k} {kinds[k]['wall_s']:.1f}" for k in kinds)
            print(f"{name:5s}  {r['wall_s']:6.1f}  {proc}: {pr['wall_s']:.1f}, "
                  f"{pr['timing']['total_s']:.1f}, {cells}")  # fmt: skip
    print("\nper robot: waited for its program / ran its chunks [s], and where the program came "
          "from (store: mjx_legs.study.executables; compiled: traced here, XLA's part possibly "
          "from JAX's cache)")  # fmt: skip
    for name in ("cold", "warm"):
        for pr in result[name]["processes"].values():
            for kind, k in pr["timing"]["kinds"].items():
                cells = [
                    f"{n} legs {r.get('compile_wait_s', 0):.1f} / {r.get('run_s', 0):.1f} "
                    f"({r.get('program', '-')})"
                    for n, r in k.get("robots", {}).items()
                ]
                print(f"{name:5s} {kind:10s} " + ", ".join(cells))
    same = all(result["identical"].values())
    print(f"warm results bit-identical to cold: {same} ({len(result['identical'])} files)")
    return result


if __name__ == "__main__":
    main()
