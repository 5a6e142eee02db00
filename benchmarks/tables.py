"""The benchmark's output: the JSON, CSV and Markdown files, and the tables it prints.

:func:`write_result` writes the run's result (with the speed-ups of :func:`with_speedups`) as
JSON, its MJX and C-engine rows as CSV and :func:`markdown` beside it; :func:`print_table`
prints the same tables at the end of a run, :func:`print_header`, :func:`print_row` and
:func:`print_agreement` the lines printed while it runs.
"""

from __future__ import annotations

import csv
import json
import math
import pathlib
import sys

import numpy as np

from benchmarks.c_engine import AGREEMENT_ATOL, COMPARED
from mjx_legs.core import loop as lp


def with_speedups(result: dict) -> None:
    """Add ``speedup_vs_b1`` (base rows, against batch 1) and, for variant rows, the ratios to
    the base row of the same robot and batch: ``sim_vs_base`` (simulated s per wall s, which
    stays comparable when substeps change) and ``compile_vs_base``."""
    ok = [r for r in result["mjx"] if r["status"] == "ok"]
    base = {(r["legs"], r["batch"]): r for r in ok if r.get("variant", "base") == "base"}
    for r in ok:
        b1 = base.get((r["legs"], 1))
        if r.get("variant", "base") == "base" and b1:
            r["speedup_vs_b1"] = r["steps_per_s"] / b1["steps_per_s"]
        ref = base.get((r["legs"], r["batch"]))
        if r.get("variant", "base") != "base" and ref:
            r["sim_vs_base"] = r["sim_s_per_s"] / ref["sim_s_per_s"]
            r["compile_vs_base"] = r["compile_s"] / ref["compile_s"]


def write_result(out: pathlib.Path, result: dict) -> None:
    """``result`` as JSON at ``out``, its MJX and C-engine rows as CSV and its tables as Markdown
    beside it (same name, .csv and .md)."""
    with_speedups(result)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, default=_json_default))
    rows = result["mjx"] + result["c"]
    fields: list[str] = []
    for r in rows:
        fields += [k for k in r if k not in fields]
    with out.with_suffix(".csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    out.with_suffix(".md").write_text(markdown(result))


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


# --- Printing ---------------------------------------------------------------------------------


def print_header(env: dict, settings: lp.Settings, plan: dict) -> None:
    print(
        f"device: {env['device_kind']} ({env['platform']}, {env['n_devices']} device(s)) | "
        f"jax {env['jax']} jaxlib {env['jaxlib']} | mujoco {env['mujoco']} mjx "
        f"{env['mujoco_mjx']} | python {env['python']}"
    )
    print(
        f"host: {env['cpu_model']}, {env['cpu_count']} CPUs ({env['host_cores']} usable), "
        f"load {env['load_avg_1min']} | compilation cache: {env['compilation_cache'] or 'off'} "
        f"| matmul precision: {env['matmul_precision'] or 'default'}"
    )
    print(
        f"settings: {settings.seconds} s = {settings.n_ticks} ticks x {settings.substeps} "
        f"substeps (dt {settings.timestep * 1e3:.3f} ms), solver {settings.solver_iterations}/"
        f"{settings.ls_iterations} iterations, record every {settings.record_every} tick(s)"
    )
    print("batches:", "; ".join(f"{n} legs: {','.join(map(str, b))}" for n, b in plan.items()))
    sys.stdout.flush()


def print_row(r: dict) -> None:
    tag = f" [{r['variant']}]" if r.get("variant", "base") != "base" else ""
    if r["status"] != "ok":
        print(f"  {r['engine']:6s} {r['legs']:2d} legs batch {r['batch']:6d}{tag}: {r['status']}")
    elif r["engine"] == "mjx":
        print(
            f"  mjx    {r['legs']:2d} legs batch {r['batch']:6d}{tag}: compile {r['lower_s']:.1f}+"
            f"{r['compile_s']:.1f} s, {r['steps_per_s']:.3g} steps/s, "
            f"{r['sim_s_per_s']:.3g} sim-s/s"
        )
    else:
        print(
            f"  c      {r['legs']:2d} legs {r['workers']:3d} workers x {r['batch']} trials: "
            f"{r['steps_per_s']:.3g} steps/s, {r['sim_s_per_s']:.3g} sim-s/s "
            f"(first call {r['first_call_s']:.1f} s)"
        )
    sys.stdout.flush()


def print_agreement(r: dict) -> None:
    devs = ", ".join(f"{n} {r[f'{n}_dev']:.1e}" for n in COMPARED)
    print(
        f"  agreement {r['legs']} legs {r.get('physics', 'jax')} {r['mode']}: max |mjx - c| "
        f"over {r['ticks']} ticks: {devs}; within tolerance for {r['agree_ticks']}/"
        f"{r['horizon_ticks']} ticks"
    )


def _fmt(x, spec: str) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return format(x, spec)


MJX_COLUMNS = (
    ("variant", "variant", "s"),
    ("legs", "legs", "d"),
    ("batch", "batch", "d"),
    ("compile s", "compile_s", ".1f"),
    ("lower s", "lower_s", ".1f"),
    ("cache hit", "cache_hits", "d"),
    ("steps/s", "steps_per_s", ".3g"),
    ("sim-s/s", "sim_s_per_s", ".3g"),
    ("x batch 1", "speedup_vs_b1", ".2f"),
    ("sim vs base", "sim_vs_base", ".2f"),
    ("compile vs base", "compile_vs_base", ".2f"),
    ("leg-steps/s", "leg_steps_per_s", ".3g"),
    ("program MB", "program_mb", ".1f"),
    ("peak MB", "peak_mb", ".0f"),
    ("cores used", "cores_used", ".2f"),
    ("load", "load_1min", ".1f"),
    ("status", "status", "s"),
)
C_COLUMNS = (
    ("legs", "legs", "d"),
    ("workers", "workers", "d"),
    ("trials", "batch", "d"),
    ("first call s", "first_call_s", ".1f"),
    ("steps/s", "steps_per_s", ".3g"),
    ("sim-s/s", "sim_s_per_s", ".3g"),
    ("leg-steps/s", "leg_steps_per_s", ".3g"),
    ("load", "load_1min", ".1f"),
)
RATIO_COLUMNS = (
    ("legs", "legs", "d"),
    ("mjx best batch", "mjx_batch", "d"),
    ("mjx steps/s", "mjx_steps_per_s", ".3g"),
    ("c workers", "c_workers", "d"),
    ("c steps/s", "c_steps_per_s", ".3g"),
    ("c/mjx", "c_over_mjx", ".2f"),
    ("c 1 worker/mjx", "c_1_over_mjx", ".2f"),
    ("fastest variant", "fastest_variant", "s"),
    ("its batch", "fastest_batch", "d"),
    ("its steps/s", "fastest_steps_per_s", ".3g"),
    ("it/c", "fastest_over_c", ".2f"),
)
AGREEMENT_COLUMNS = (
    (("legs", "legs", "d"), ("physics", "physics", "s"), ("mode", "mode", "s"))
    + (("ticks", "ticks", "d"),)
    + tuple((n, f"{n}_dev", ".1e") for n in COMPARED)
    + (("agree ticks", "agree_ticks", "d"), ("of", "horizon_ticks", "d"))
)


def tables(result: dict) -> list[tuple[str, tuple, list[dict]]]:
    """(title, columns, rows) of every summary table of ``result``."""
    env = result["env"]
    out = [
        (f"MJX closed loop on {env['device_kind']} ({env['platform']})", MJX_COLUMNS, result["mjx"])
    ]
    if result["c"]:
        title = f"C engine on the host ({env['host_cores']} cores)"
        out.append((title, C_COLUMNS, result["c"]))
        out.append(
            ("C engine on all workers / MJX at its best batch", RATIO_COLUMNS, result["ratio"])
        )
    if result["agreement"]:
        tol = ", ".join(f"{k} {v:g}" for k, v in AGREEMENT_ATOL.items())
        title = f"max |MJX - C| over the first ticks, noise off (tolerance: {tol})"
        out.append((title, AGREEMENT_COLUMNS, result["agreement"]))
    return out


def print_table(result: dict) -> None:
    """The summary tables: MJX rows, C-engine rows, ratios, agreement."""
    for title, cols, rows in tables(result):
        print(f"\n== {title} ==")
        cells = [[h for h, _, _ in cols]] + [[_fmt(r.get(k), f) for _, k, f in cols] for r in rows]
        widths = [max(len(c[i]) for c in cells) for i in range(len(cols))]
        for j, line in enumerate(cells):
            print("  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)))
            if j == 0:
                print("  ".join("-" * w for w in widths))


def markdown(result: dict) -> str:
    """The summary tables as Markdown, with the run's environment: paste-ready."""
    env = result["env"]
    st = result["settings"]
    lines = [
        f"Device {env['device_kind']} ({env['platform']}); host {env['cpu_model']}, "
        f"{env['host_cores']} cores; jax {env['jax']}, mujoco {env['mujoco']}, mujoco-mjx "
        f"{env['mujoco_mjx']}, Python {env['python']}; {env['time']}. Settings: {st['seconds']} s "
        f"({st['n_ticks']} ticks) x {st['substeps']} substeps, solver {st['solver_iterations']}/"
        f"{st['ls_iterations']}, record every {st['record_every']}; matmul precision "
        f"{env['matmul_precision'] or 'default'}.",
    ]
    for title, cols, rows in tables(result):
        lines += ["", f"**{title}**", ""]
        lines.append("| " + " | ".join(h for h, _, _ in cols) + " |")
        lines.append("|" + "---:|" * len(cols))
        lines += ["| " + " | ".join(_fmt(r.get(k), f) for _, k, f in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"
