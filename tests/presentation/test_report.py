"""mjx_legs.presentation.report: finding results files, and the report built from synthetic
results (figures, claims, index, run table)."""

import dataclasses
import json

import pytest

from mjx_legs.presentation import figures, report
from mjx_legs.study import store, studyfile
from tests.helpers import (
    amputation_study,
    baselines_study,
    fake_dataset,
    intact_study,
    older_file,
    small_sensitivity_study,
    write_results,
)


def test_find_results_by_name_then_by_groups(tmp_path):
    write_results(tmp_path, with_sensitivity=False)
    # an intact adaptive study under another name: used only where no "intact" file exists
    ref = dataclasses.replace(
        intact_study(trials=16, robots=(4, 6)), name="baselines-intact-reference"
    )
    store.write_dataset(fake_dataset(ref), tmp_path / "baselines-intact-reference-legs4.nc")
    store.write_dataset(fake_dataset(ref, 6), tmp_path / "baselines-intact-reference-legs6.nc")
    (tmp_path / "junk.nc").write_text("not netCDF")
    found = report.find_results(tmp_path)
    assert found.files["intact"] == {
        4: tmp_path / "intact-legs4.nc",
        6: tmp_path / "baselines-intact-reference-legs6.nc",
    }
    assert found.files["baselines"][4].name == "baselines-legs4.nc"
    assert any("junk.nc: unreadable" in n for n in found.notes)
    assert any("ignored" in n and "reference-legs4" in n for n in found.notes)
    assert "sensitivity" not in found.files
    assert report.classify({"study_name": "sensitivity-x"})[0] == "sensitivity"
    renamed = dataclasses.replace(small_sensitivity_study(), name="grid6")
    assert report.classify({"study_name": "grid6", "study": studyfile.to_json(renamed)}) == (
        "sensitivity",
        False,
    )
    assert report.classify({"study_name": "x", "study": studyfile.to_json(baselines_study())}) == (
        "baselines",
        False,
    )


def test_report_writes_figures_claims_and_index(tmp_path):
    written = report.build(write_results(tmp_path / "res"), tmp_path / "out")
    for name in figures.FIGURES:
        assert (tmp_path / "out" / f"{name}.png").stat().st_size > 1000, name
    assert (tmp_path / "out" / "sensitivity-slow-legs4.png").exists()
    assert (tmp_path / "out" / "sensitivity-noise-legs4.png").exists()
    csv_text = (tmp_path / "out" / "sensitivity.csv").read_text().splitlines()
    assert len(csv_text) == 1 + 2 * (4 + 2)  # header + (4 + 2 points) x 2 conditions
    claims_md = (tmp_path / "out" / "claims.md").read_text()
    assert "| 1a | 4 |" in claims_md
    index = (tmp_path / "out" / "report.md").read_text()
    assert "## Runs" in index and "not recorded" in index and "(cpu) x 1" in index
    assert "![" in index and "## Skipped" not in index
    assert set(written) >= {"claims.md", "report.md", "alpha", "sensitivity.csv"}


def test_report_skips_what_is_missing(tmp_path):
    res = tmp_path / "res"
    res.mkdir()
    store.write_dataset(fake_dataset(intact_study()), res / "intact-legs4.nc")
    report.build(res, tmp_path / "out")
    out = tmp_path / "out"
    assert (out / "alpha.png").exists() and not (out / "readapt.png").exists()
    index = (out / "report.md").read_text()
    assert "- readapt: no amputation results" in index and "- sensitivity:" in index
    assert "not measured" in (out / "claims.md").read_text()
    empty = tmp_path / "empty"
    empty.mkdir()
    report.build(empty, tmp_path / "out2")
    assert "No results files found." in (tmp_path / "out2" / "report.md").read_text()


def test_run_table_shows_the_engine_wall_time():
    assert report._wall_text({}, None) == "not recorded"
    assert report._wall_text({}, 12.4) == "12 s"
    engine_attrs = {"compile_wait_s": 80.2, "run_s": 19.6, "wall_s": 99.8}
    assert report._wall_text(engine_attrs, 99.8) == "100 s (compile wait 80 s, run 20 s)"


def test_report_index_explains_every_verdict(tmp_path):
    res = tmp_path / "res"
    res.mkdir()
    store.write_dataset(fake_dataset(intact_study()), res / "intact-legs4.nc")
    report.build(res, tmp_path / "out")
    index = (tmp_path / "out" / "report.md").read_text()
    assert "### What the verdicts rest on" in index
    for claim in range(1, 7):
        assert f"\n{claim}. **" in index
    assert "Intact trials in which a gait formed" in index and "40/40" in index
    saved = json.loads((tmp_path / "out" / "claims.json").read_text())
    assert all(r["explanation"] for r in saved if r["kind"] == "claim")


def test_a_recorded_kind_comes_before_the_name_and_the_groups():
    """Files record their study's kind (Study.kind, set by every preset and sweep); a kind the
    report does not read (the fidelity ablation's) keeps the file out of the report."""
    from mjx_legs.study import fidelity, presets

    got = report.kind_of({"study_kind": "amputation", "study_name": "intact"})
    assert got == ("amputation", report.BY_RECORDED_KIND)
    assert report.kind_of({"study_kind": "fidelity", "study_name": "x"})[0] is None
    assert report.kind_of({"study_name": "intact"}) == ("intact", report.BY_NAME)
    for kind in presets.KINDS:
        assert presets.preset("quick", kind).kind == kind
    assert {s.kind for s in fidelity.studies("quick")} == {"fidelity"}


def test_report_of_older_files_reads_the_net_speed_and_says_so(tmp_path):
    """Files written before the walking speed was stored: the report is built with the net
    speed in its place, and the file notes, the summary, the claims and the explanations say
    so."""
    res = tmp_path / "res"
    res.mkdir()
    store.write_dataset(older_file(fake_dataset(intact_study())), res / "intact-legs4.nc")
    store.write_dataset(older_file(fake_dataset(amputation_study())), res / "amputation-legs4.nc")
    with pytest.warns(store.OlderFileWarning, match="older version"):
        report.build(res, tmp_path / "out")
    index = (tmp_path / "out" / "report.md").read_text()
    assert "- intact-legs4.nc: intact: a results file of an older version" in index
    assert "* amputation: a results file of an older version" in index  # under the summary
    assert (
        "Results files of an older version, without the walking speed: amputation (4 legs) and "
        "intact (4 legs); their net speed" in index
    )
    claims_md = (tmp_path / "out" / "claims.md").read_text()
    (row_4d,) = [line for line in claims_md.splitlines() if line.startswith("| 4d | 4 |")]
    assert "older version" in row_4d and "reads speed_*" in row_4d
    assert (tmp_path / "out" / "speed.png").stat().st_size > 1000
