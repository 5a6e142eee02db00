"""The reproduction report: find stored results, draw every figure, tabulate the claims.

``mjx-legs report RESULTS_DIR [--out DIR]`` (default DIR: RESULTS_DIR/report) writes one PNG per
figure (:mod:`mjx_legs.presentation.figures`, :mod:`mjx_legs.presentation.sensitivity_figures`),
``claims.md`` and ``claims.json`` (:mod:`mjx_legs.analysis.claims`), ``sensitivity.csv`` when a
sensitivity study is present (:mod:`mjx_legs.analysis.sensitivity`), and ``report.md``: an index
with the run metadata (device, versions, trials, wall time where the files record it), the
per-group summary tables, the claims and the figures. Missing studies only remove the figures
that need them; ``report.md`` lists what was skipped and why. Each verdict comes with plain
sentences (:func:`mjx_legs.analysis.explain.explain`, also in ``claims.json`` as the claim
rows' ``explanation``): what was measured, the numbers, and why a verdict that rests on an edge
of a rule (a re-adaptation time of 0 s, a gait formed at once, too few trials) came out so.

Finding the files (:func:`find_results`): every ``*.nc`` in RESULTS_DIR is classified
(:func:`classify`) by the study kind it records (``study_kind``, the Study's ``kind`` field, set by
the presets and sweeps): one of KINDS is used; any other recorded kind ("fidelity") is not a
study the report reads. A file that records no kind is classified by its ``study_name`` when
that is one of KINDS. Only files written before the kind was recorded need more: their study
JSON is read as before (a name starting with "sensitivity", or groups named like grid points
(``<plane>-intact-...``), make a sensitivity study; several learner modes make a baselines study;
adaptive groups only make an amputation study if some group amputates, else an intact one), and
the note says so. Per kind and robot a file that records its kind wins, then one named after the
kind, then the one with the most trials; the others are listed as ignored. A file written before
the walking speed was stored (no ``walk_speed_end``) is read with its net speed in its place
(:func:`mjx_legs.study.store.metric`), and a note says so.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import pathlib
import re
from collections.abc import Mapping

import matplotlib.pyplot as plt
import xarray as xr

from mjx_legs.analysis import claims, explain, sensitivity, summary
from mjx_legs.analysis.claims import Results
from mjx_legs.presentation import figures, sensitivity_figures
from mjx_legs.study import patterns, store

KINDS = ("intact", "amputation", "baselines", "sensitivity")
DPI = 110

# A sensitivity grid point's group name: <plane>-<condition>-... (sweeps/sensitivity.py).
SENSITIVITY_GROUP = re.compile(r"^[A-Za-z0-9_.]+-(intact|amputation)(-|$)")
# How a file's kind was found, strongest first (find_results prefers the stronger).
BY_RECORDED_KIND, BY_NAME = "by its recorded kind", "by its name"
BY_GROUPS = "by its groups: an older file that records no kind"


# --- Finding and loading results --------------------------------------------------------------


@dataclasses.dataclass
class Found:
    """Results files by kind and robot, and what happened to every other file."""

    files: dict[str, dict[int, pathlib.Path]]
    notes: list[str]

    def kinds(self) -> list[str]:
        return [k for k in KINDS if self.files.get(k)]


def kind_of(attrs: Mapping) -> tuple[str | None, str]:
    """(kind, how it was found: BY_RECORDED_KIND, BY_NAME or BY_GROUPS) of a results file from
    its attributes (module docstring); kind None: not a study the report reads."""
    recorded = str(attrs.get("study_kind", ""))
    if recorded:
        return (recorded if recorded in KINDS else None), BY_RECORDED_KIND
    name = str(attrs.get("study_name", ""))
    if name in KINDS:
        return name, BY_NAME
    # Files written before studies recorded their kind: read from the study they hold.
    if name.startswith("sensitivity"):
        return "sensitivity", BY_GROUPS
    try:
        groups = json.loads(attrs["study"])["group"]
    except (KeyError, TypeError, ValueError):
        return None, BY_GROUPS
    if any(SENSITIVITY_GROUP.match(str(g.get("name", ""))) for g in groups):
        return "sensitivity", BY_GROUPS
    modes = {g.get("mode", "adaptive") for g in groups}
    if len(modes) > 1:
        return "baselines", BY_GROUPS
    if modes == {"adaptive"}:
        amputates = any(patterns.amputates(g.get("amputation", "none")) for g in groups)
        return ("amputation" if amputates else "intact"), BY_GROUPS
    return None, BY_GROUPS


def classify(attrs: Mapping) -> tuple[str | None, bool]:
    """(kind, by name) of a results file from its attributes; kind None: not a study of ours."""
    kind, how = kind_of(attrs)
    return kind, how == BY_NAME


def find_results(results_dir: str | pathlib.Path) -> Found:
    """Classify every ``*.nc`` of ``results_dir`` (module docstring) and choose one per kind and
    robot."""
    root = pathlib.Path(results_dir)
    notes, candidates = [], {}
    if not root.is_dir():
        return Found({}, [f"{root}: no such directory"])
    rank = (BY_RECORDED_KIND, BY_NAME, BY_GROUPS)
    for path in sorted(root.glob("*.nc")):
        try:
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                attrs, n_trials = dict(ds.attrs), ds.sizes.get("trial", 0)
                n_legs = int(attrs.get("n_legs", ds.sizes.get("leg", 0)))
                older = store.older_version_note(ds)
        except (OSError, ValueError) as e:
            notes.append(f"{path.name}: unreadable ({e})")
            continue
        kind, how = kind_of(attrs)
        if kind is None:
            notes.append(
                f"{path.name}: not a study the report reads (study_name "
                f"{attrs.get('study_name')!r}, study_kind {attrs.get('study_kind', '')!r})"
            )
            continue
        if older:
            notes.append(f"{path.name}: {older}")
        candidates.setdefault((kind, n_legs), []).append((rank.index(how), -n_trials, path))
    files: dict[str, dict[int, pathlib.Path]] = {}
    for (kind, n), items in sorted(candidates.items()):
        items.sort()
        chosen = items[0][2]
        files.setdefault(kind, {})[n] = chosen
        notes.append(f"{chosen.name}: {kind}, {n} legs ({rank[items[0][0]]})")
        for _, _, other in items[1:]:
            notes.append(f"{other.name}: ignored, {chosen.name} is the {kind} study of {n} legs")
    return Found(files, notes)


def load_results(found: Found) -> dict[int, dict[str, xr.Dataset]]:
    """{n_legs: {kind: Dataset}} of the chosen files, read into memory."""
    out: dict[int, dict[str, xr.Dataset]] = {}
    for kind, by_robot in found.files.items():
        for n, path in by_robot.items():
            out.setdefault(n, {})[kind] = store.load(path, lazy=False)
    return dict(sorted(out.items()))


def load(results_dir: str | pathlib.Path) -> tuple[dict[int, dict[str, xr.Dataset]], Found]:
    """``find_results`` then ``load_results``: (results, found)."""
    found = find_results(results_dir)
    return load_results(found), found


# --- The report -------------------------------------------------------------------------------


def _wall_text(attrs: Mapping, wall) -> str:
    if wall is None:
        return "not recorded"
    if "run_s" in attrs:  # written by the engine (this process's share of a resumed run)
        return (f"{float(wall):.0f} s (compile wait {float(attrs['compile_wait_s']):.0f} s, "
                f"run {float(attrs['run_s']):.0f} s)")  # fmt: skip
    return f"{float(wall):.0f} s"


def run_metadata(found: Found) -> list[dict]:
    """One row per results file used: study, robot, trials, device, versions, wall time."""
    rows = []
    for kind in found.kinds():
        for n, path in sorted(found.files[kind].items()):
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                a, trials = dict(ds.attrs), ds.sizes["trial"]
                groups = list(dict.fromkeys(ds.group.values.tolist()))
            try:
                seconds = json.loads(a["study"])["seconds"]
            except (KeyError, ValueError):
                seconds = math.nan
            wall = next((a[k] for k in ("wall_s", "wall_time_s", "elapsed_s") if k in a), None)
            rows.append(
                {
                    "kind": kind,
                    "file": path.name,
                    "study": a.get("study_name", ""),
                    "robot": n,
                    "trials": int(trials),
                    "groups": len(groups),
                    "seconds": seconds,
                    "device": f"{a.get('device_kind', '?')} ({a.get('platform', '?')}) x "
                    f"{a.get('n_devices', '?')}, {a.get('n_processes', 1)} process(es)",
                    "wall": _wall_text(a, wall),
                    "tile": a.get("tile", ""),
                    "git_commit": a.get("git_commit", ""),
                    "versions": f"jax {a.get('jax_version', '?')}, mujoco-mjx "
                    f"{a.get('mujoco_mjx_version', '?')}",
                }
            )
    return rows


def markdown_table(rows: list[dict], keys: list[str]) -> list[str]:
    """Lines of a Markdown table of ``rows`` (dicts) with columns ``keys``."""
    out = ["| " + " | ".join(keys) + " |", "| " + " | ".join("---" for _ in keys) + " |"]
    for r in rows:
        out.append("| " + " | ".join(str(r[k]).replace("|", "\\|") for k in keys) + " |")
    return out


def write_sensitivity_csv(results: Results, path: pathlib.Path) -> pathlib.Path | None:
    """Every robot's sensitivity table in one CSV (None if there is no sensitivity study)."""
    rows = sensitivity.sensitivity_rows(results)
    if not rows:
        return None
    rows = [dict(r, axes=" ".join(r["axes"])) for r in rows]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def build(
    results_dir: str | pathlib.Path, out_dir: str | pathlib.Path | None = None
) -> dict[str, pathlib.Path]:
    """Write every figure, claims.md, sensitivity.csv and report.md; returns {name: path}."""
    results_dir = pathlib.Path(results_dir)
    out = pathlib.Path(out_dir) if out_dir is not None else results_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    results, found = load(results_dir)
    written: dict[str, pathlib.Path] = {}
    drawn, skipped = [], []
    for name, (fn, caption) in figures.FIGURES.items():
        try:
            fig = fn(results)
        except figures.Skip as e:
            skipped.append((name, str(e)))
            continue
        written[name] = _save(fig, out / f"{name}.png")
        drawn.append((name, caption))
    try:
        for name, fig in sensitivity_figures.sensitivity_figures(results).items():
            written[name] = _save(fig, out / f"{name}.png")
            drawn.append((name, f"sensitivity: {name.removeprefix('sensitivity-')}"))
    except figures.Skip as e:
        skipped.append(("sensitivity", str(e)))
    csv_path = write_sensitivity_csv(results, out / "sensitivity.csv")
    if csv_path:
        written["sensitivity.csv"] = csv_path

    rows = claims.evaluate(results)
    reasons = explain.explain(rows, results)
    claims_md = claims.to_markdown(rows)
    written["claims.md"] = out / "claims.md"
    written["claims.md"].write_text(claims_md)
    for r in rows:
        if r["kind"] == "claim":
            r["explanation"] = " ".join(reasons.get(r["claim"], []))
    (out / "claims.json").write_text(json.dumps(rows, indent=1, default=str))
    written["claims.json"] = out / "claims.json"

    lines = [f"# mjx_legs reproduction report: {results_dir}", ""]
    meta = run_metadata(found)
    lines += ["## Runs", ""]
    if meta:
        keys = ["kind", "study", "robot", "trials", "groups", "seconds", "device", "wall", "tile"]
        lines += markdown_table(meta, keys)
        commits = sorted({m["git_commit"] for m in meta})
        versions = sorted({m["versions"] for m in meta})
        lines += ["", f"Code: {', '.join(commits)}; {'; '.join(versions)}."]
    else:
        lines.append("No results files found.")
    lines += ["", "Files:", ""] + [f"- {note}" for note in found.notes]
    lines += ["", "## Summary per group", ""]
    for kind in found.kinds():
        if kind == "sensitivity":
            continue
        table = summary.format_table(summary.summarize_files(found.files[kind]))
        lines += [f"### {kind}", "", "```", table, "```", ""]
    lines += ["## Claims", "", "Full table with every measurement: [claims.md](claims.md).", ""]
    lines += ["| claim | verdict | robots measured |", "| --- | --- | --- |"]
    for r in rows:
        if r["kind"] == "claim":
            lines.append(
                f"| {r['claim']}. {r['measure']} | **{r['verdict']}** | "
                f"{r['note'].removeprefix('robots measured: ')} |"
            )
    lines += ["", "### What the verdicts rest on", ""]
    lines += [
        "Each verdict below is computed from the data by the rules at the end of "
        "[claims.md](claims.md); these sentences give its numbers and, where a rule's edge "
        "decides it, why it came out that way.",
        "",
    ]
    for r in rows:
        if r["kind"] == "claim":
            topic = explain.CLAIM_TOPICS.get(r["claim"], f"Claim {r['claim']}")
            lines.append(f"{r['claim']}. **{topic}: {r['verdict']}.**")
            lines += [f"   - {sentence}" for sentence in reasons.get(r["claim"], [])]
    lines += ["", "## Figures", ""]
    for name, caption in drawn:
        lines += [f"### {caption}", "", f"![{caption}]({name}.png)", ""]
    if csv_path:
        lines += [
            "Sensitivity grid points with their spread: [sensitivity.csv](sensitivity.csv).",
            "",
        ]
    if skipped:
        lines += ["## Skipped", ""] + [f"- {name}: {why}" for name, why in skipped]
    written["report.md"] = out / "report.md"
    written["report.md"].write_text("\n".join(lines) + "\n")
    return written


def _save(fig: plt.Figure, path: pathlib.Path) -> pathlib.Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


# --- Command line -----------------------------------------------------------------------------


def add_cli(sub) -> None:
    """``mjx-legs report RESULTS_DIR [--out DIR]`` (hooked into mjx_legs.cli)."""
    p = sub.add_parser(
        "report", help="figures, claims table and report index from stored study results"
    )
    p.add_argument("results_dir", type=pathlib.Path, help="directory of <study>-legs<n>.nc files")
    p.add_argument("--out", type=pathlib.Path, help="output directory (default RESULTS_DIR/report)")
    p.set_defaults(func=_report_command)


def _report_command(args: argparse.Namespace) -> int:
    if not args.results_dir.is_dir():
        raise ValueError(f"{args.results_dir}: not a directory")
    written = build(args.results_dir, args.out)
    out = written["report.md"].parent
    print(f"wrote {len(written)} files to {out}:")
    for path in written.values():
        print(f"  {path.name}")
    print((out / "claims.md").read_text().split("\n## Measurements")[0])
    return 0
