"""The analysis notebook and ``mjx-legs report`` on a small real study.

One module fixture runs the four studies the report reads — intact, amputation, baselines (the
fixed alpha measured from the intact results, as sweeps/baselines.py does) and the quick
sensitivity grid through sweeps/sensitivity.py — on the 4-legged robot for 1 s, all through
the engine with the session's robot, horizon and tile, so they reuse the session's engine
program (tests/programs.py). The notebook is then executed top to bottom with nbclient against
those files, and ``mjx-legs report`` is run on them.
"""

import dataclasses
import importlib.util
import os
import pathlib
import subprocess
import sys

import jupytext
import nbformat
import pytest

from mjx_legs import cli
from mjx_legs.presentation import figures, report
from mjx_legs.study import presets
from mjx_legs.study import run as runner
from mjx_legs.study import spec as st
from tests.programs import ENGINE_STUDY, ENGINE_TILE

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "analysis.ipynb"
TWIN = ROOT / "notebooks" / "analysis.py"
SECONDS = ENGINE_STUDY.seconds  # the session engine program's robot, horizon and tile
TILE = ENGINE_TILE


def _sensitivity_sweep():
    spec = importlib.util.spec_from_file_location(
        "sensitivity_sweep", ROOT / "sweeps/sensitivity.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def small_studies() -> tuple[st.Study, st.Study, st.Study]:
    common = dict(robots=(4,), seconds=SECONDS)
    intact = presets.preset("quick", "intact", **common)
    amputation = presets.preset("quick", "amputation", **common)
    baselines = presets.preset("quick", "baselines", **common)
    amputation = dataclasses.replace(
        amputation,
        groups=tuple(
            dataclasses.replace(g, trials=4, amputation_time=SECONDS / 2) for g in amputation.groups
        ),
    )
    return presets.with_trials(intact, 3), amputation, presets.with_trials(baselines, 2)


@pytest.fixture(scope="module")
def small_results(tmp_path_factory, engine_reference) -> pathlib.Path:
    # engine_reference: the session's engine program, compiled in this test process (and these
    # tests on its xdist worker) before the studies reuse it.
    out = tmp_path_factory.mktemp("small-study")
    intact, amputation, baselines = small_studies()
    run = dict(tile=TILE, progress=False)
    intact_path = runner.run_study(intact, out, **run)[4]
    runner.run_study(amputation, out, **run)
    alpha = runner.fixed_alpha_reference(baselines, out, intact=intact_path)
    runner.run_study(presets.with_fixed_alpha(baselines, alpha), out, **run)
    argv = ["--preset", "quick", "--robots", "4", "--seconds", str(SECONDS), "--trials", "1"]
    argv += ["--tile", str(TILE), "--out", str(out), "--no-progress"]
    assert _sensitivity_sweep().main(argv) == 0
    return out


def test_notebook_matches_its_text_twin():
    twin = jupytext.read(TWIN)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    cells = lambda book: [(c.cell_type, c.source) for c in book.cells]  # noqa: E731
    assert cells(nb) == cells(twin), (
        "notebooks/analysis.ipynb is out of date: jupytext --to ipynb notebooks/analysis.py"
    )
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code")


@pytest.mark.slow
def test_small_study_files(small_results):
    found = report.find_results(small_results)
    assert {k: sorted(v) for k, v in found.files.items()} == {
        "intact": [4],
        "amputation": [4],
        "baselines": [4],
        "sensitivity": [4],
    }


def _ensure_kernel() -> str:
    """The python3 kernel spec (this interpreter), installed into the venv if missing."""
    from jupyter_client.kernelspec import KernelSpecManager

    if "python3" not in KernelSpecManager().find_kernel_specs():
        subprocess.run(
            [sys.executable, "-m", "ipykernel", "install", "--sys-prefix"],
            check=True,
            capture_output=True,
        )
    return "python3"


@pytest.mark.slow
def test_notebook_runs_on_the_small_study(small_results, monkeypatch):
    from nbclient import NotebookClient

    monkeypatch.setenv("MJX_LEGS_RESULTS", str(small_results))
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    # the kernel resolves "python" in its spec to this interpreter (jupyter_client)
    monkeypatch.setenv("PATH", os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"])
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = NotebookClient(
        nb,
        timeout=600,
        kernel_name=_ensure_kernel(),
        resources={"metadata": {"path": str(NOTEBOOK.parent)}},
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    markdown = [o.data["text/markdown"] for o in outputs if "text/markdown" in o.get("data", {})]
    assert any(m.startswith("# The study's claims") and "| 1a | 4 |" in m for m in markdown)
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= len(figures.FIGURES) + 4  # + one per sensitivity plane
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "skipped" not in text, text


@pytest.mark.slow
def test_report_command_on_the_small_study(small_results, tmp_path, capsys):
    assert cli.main(["report", str(small_results), "--out", str(tmp_path)]) == 0
    for name in figures.FIGURES:
        assert (tmp_path / f"{name}.png").stat().st_size > 1000, name
    for plane in ("slow", "fast", "noise", "fixed"):
        assert (tmp_path / f"sensitivity-{plane}-legs4.png").exists(), plane
    claims_md = (tmp_path / "claims.md").read_text()
    for claim in range(1, 7):
        assert f"\n| {claim} | " in claims_md
    index = (tmp_path / "report.md").read_text()
    assert "cpu (cpu)" in index and "## Skipped" not in index
    assert "The study's claims" in capsys.readouterr().out
