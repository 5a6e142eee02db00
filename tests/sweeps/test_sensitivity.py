"""sweeps/sensitivity.py: the sensitivity study's presets and its spec file round trip."""

from mjx_legs.study import studyfile
from tests.helpers import sensitivity_sweep as sensitivity  # the module under test


def test_sensitivity_presets():
    quick = sensitivity.sensitivity_study("quick")
    assert len(quick.groups) == (9 + 9 + 3 + 3) * 2 and quick.robots == (6,)
    assert {g.trials for g in quick.groups} == {2} and quick.save_series == 0
    paper = sensitivity.sensitivity_study("paper")
    assert len(paper.groups) == (4 * 5 + 5 * 5 + 5 + 6) * 2
    assert paper.robots == (4, 6, 8, 20) and paper.seconds == 30.0
    assert {g.trials for g in paper.groups} == {16}
    bs = sorted({g.b_slow for g in paper.groups if g.name.startswith("slow")})
    assert bs == [1e-4, 2e-4, 4e-4, 8e-4, 1.6e-3]
    for study in (quick, paper):
        names = [g.name for g in study.groups]
        assert len(set(names)) == len(names)
        amp = [g for g in study.groups if "-amputation-" in g.name]
        assert len(amp) == len(study.groups) / 2
        assert {g.amputation_time for g in amp} == {study.seconds / 2}
        assert all(g.amputation == "random" for g in amp)
        assert all(g.mode == "fixed" for g in study.groups if g.name.startswith("fixed"))
        # every plane passes through the study's own learner values
        for plane, fields in (("slow", ("a_slow", "b_slow")), ("fast", ("a_fast", "b_fast"))):
            points = {
                tuple(getattr(g, f) for f in fields)
                for g in study.groups
                if g.name.startswith(plane)
            }
            assert tuple(sensitivity.STUDY_RATES[f] for f in fields) in points
        # one robot = one program: every group shares the study's static settings
        assert len({study.settings()}) == 1


def test_sensitivity_write_spec_round_trips(tmp_path):
    path = tmp_path / "s.json"
    assert (
        sensitivity.main(["--preset", "quick", "--seconds", "12", "--write-spec", str(path)]) == 0
    )
    back = studyfile.load(path)
    assert back == sensitivity.sensitivity_study("quick", seconds=12.0)
    assert {g.amputation_time for g in back.groups if g.amputates} == {6.0}
