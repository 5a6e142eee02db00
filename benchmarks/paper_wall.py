"""Wall time of the full paper study, cold and with a warm compilation cache.

    python -m benchmarks.paper_wall --out results/paper_wall                 # 4 robots x 700
    python -m benchmarks.paper_wall --out DIR --robots 4 --seconds 1 --tile 2  # a CPU check
    python -m benchmarks.paper_wall --out DIR --baselines                    # then the baselines

"The paper study" is model.md §5's intact (200 trials) and amputation (500 trials) studies on the
4-, 6-, 8- and 20-legged robots, 30 s each: ``sweeps/paper.py --kinds intact,amputation``.
This script runs that command twice, each time as a fresh process (interpreter start, imports,
device start-up and writing the results files all count):

1. **cold**: an empty JAX persistent compilation cache (``<out>/jax_cache``, deleted first),
   and an empty executables store (``mjx_legs.study.executables``) inside it (``--no-store``: none,
   so that the warm run traces every program again and JAX's cache alone saves the rest);
2. **warm**: the same cache and store, now filled by the cold run, and a new output
   directory (so no finished chunk is reused: every trial runs again, only the compilation
   and tracing are saved).

It then checks that the warm run's results are bit-identical to the cold run's (the cached
executables are the same programs), and with ``--baselines`` runs the baselines study into the
cold run's directory (its fixed alpha from those intact results; intact and amputation are
found finished and reused). Prints a table last and writes ``<out>/paper_wall.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

from mjx_legs.study import executables

ROOT = pathlib.Path(__file__).resolve().parent.parent
CORE_KINDS = "intact,amputation"


def run_paper(
    out: pathlib.Path, cache: pathlib.Path, kinds: str, extra: list[str], use_store: bool = True
) -> dict:
    """Run sweeps/paper.py in a fresh process; returns its wall time [s] and its timing file."""
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache), PYTHONUNBUFFERED="1")
    env[executables.ENV] = str(cache / executables.SUBDIR) if use_store else "off"
    cmd = [sys.executable, str(ROOT / "sweeps" / "paper.py"), "--kinds", kinds, "--out", str(out)]
    cmd += ["--no-progress", *extra]
    print("$ " + " ".join(cmd), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True)
    wall = time.perf_counter() - t0
    timing = json.loads((out / "paper-timing.json").read_text())
    return dict(wall_s=wall, timing=timing, cache_files=_count_files(cache))


def _count_files(path: pathlib.Path) -> int:
    return sum(1 for p in path.rglob("*") if p.is_file()) if path.exists() else 0


def identical_results(a: pathlib.Path, b: pathlib.Path) -> dict[str, bool]:
    """{file name: every data variable bit-identical} for the .nc files of run ``a`` in ``b``."""
    import numpy as np

    from mjx_legs.study import store

    out = {}
    for path in sorted(a.glob("*.nc")):
        x, y = store.load(path, lazy=False), store.load(b / path.name, lazy=False)
        out[path.name] = all(
            np.array_equal(np.asarray(x[k].values), np.asarray(y[k].values), equal_nan=True)
            for k in x.data_vars
        )
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/paper_wall"))
    ap.add_argument("--preset", default="paper", help="study preset (quick: the CPU-sized one)")
    ap.add_argument("--robots", help="leg counts (default: the preset's; paper: 4,6,8,20)")
    ap.add_argument("--seconds", type=float, help="simulated time per trial (default 30)")
    ap.add_argument("--tile", type=int, help="trials per device and call, every robot")
    ap.add_argument("--baselines", action="store_true", help="then run the baselines study")
    ap.add_argument("--no-store", action="store_true", help="JAX's cache only (no exe store)")
    args = ap.parse_args(argv)
    extra = ["--preset", args.preset]
    for flag, value in (("--robots", args.robots), ("--seconds", args.seconds)):
        if value is not None:
            extra += [flag, str(value)]
    if args.tile:
        extra += ["--tile", str(args.tile)]
    cache = args.out / "jax_cache"
    for d in (cache, args.out / "cold", args.out / "warm"):
        shutil.rmtree(d, ignore_errors=True)
    args.out.mkdir(parents=True, exist_ok=True)

    def save():  # after every stage: a run cut short keeps what it measured
        (args.out / "paper_wall.json").write_text(json.dumps(result, indent=1))

    use_store = not args.no_store
    result = dict(command_extra=extra, executables_store=use_store)
    result["cold"] = run_paper(args.out / "cold", cache, CORE_KINDS, extra, use_store)
    save()
    result["warm"] = run_paper(args.out / "warm", cache, CORE_KINDS, extra, use_store)
    result["identical"] = identical_results(args.out / "cold", args.out / "warm")
    save()
    if args.baselines:
        result["baselines"] = run_paper(args.out / "cold", cache, "intact,amputation,baselines",
                                        extra, use_store)  # fmt: skip
        save()

    t = result["cold"]["timing"]
    print(f"\n== paper study ({CORE_KINDS}) on {t['device']}; tiles {t['tiles']} ==")
    print("run        process wall s  in-process s  per kind [s]")
    for name in ("cold", "warm") + (("baselines",) if args.baselines else ()):
        r = result[name]
        kinds = r["timing"]["kinds"]
        cells = ", ".join(f"{k} {kinds[k]['wall_s']:.1f}" for k in kinds)
        print(f"{name:9s}  {r['wall_s']:14.1f}  {r['timing']['total_s']:12.1f}  {cells}")
    print("\nper robot: waited for its program / ran its chunks [s], and where the program came "
          "from (store: mjx_legs.study.executables; compiled: traced here, XLA's part possibly "
          "from JAX's cache)")  # fmt: skip
    for name in ("cold", "warm"):
        for kind, k in result[name]["timing"]["kinds"].items():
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
