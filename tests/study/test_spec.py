"""Study files (mjx_legs.study.studyfile) and their round trips, and validation
(mjx_legs.study.validation) that names the field and value of every error before anything is
compiled."""

import numpy as np
import pytest

from mjx_legs.core import loop as lp
from mjx_legs.study import run as runner
from mjx_legs.study import schema, studyfile
from mjx_legs.study import table as tb
from tests.helpers import ROOT, small_study

SWEEPS = ROOT / "sweeps"


GOOD = """
name = "t"
robots = [4]
seconds = 2.0

[[group]]
name = "intact"
trials = 3

[[group]]
name = "amp"
trials = 2
amputation = "random"
amputation_time = 1.0
"""


@pytest.mark.parametrize("path", sorted(SWEEPS.glob("*.toml")), ids=lambda p: p.name)
def test_example_study_files_are_valid(path):
    study = studyfile.load(path)
    assert study.groups and study.robots


def test_round_trip_through_dict_and_json():
    s = small_study()
    assert studyfile.from_dict(studyfile.to_dict(s)) == s
    assert studyfile.loads(studyfile.to_json(s), fmt="json") == s
    t = studyfile.loads(GOOD)
    assert [g.name for g in t.groups] == ["intact", "amp"]
    assert t.settings() == lp.Settings(seconds=2.0)


def test_per_robot_alpha_table_and_for_robot():
    s = studyfile.loads(
        GOOD.replace(
            'name = "intact"\n', 'name = "f"\nmode = "fixed"\nalpha_fixed = { "4" = 0.07 }\n'
        )
    )
    assert s.groups[0].alpha_fixed == {4: 0.07}
    assert s.for_robot(4).groups[0].alpha_fixed == 0.07
    assert tb.expand(s, 4).alpha_fixed[0] == np.float32(0.07)


# --- Validation: every error names the field and value, before anything compiles ---------------


BAD = [
    # (description, change to GOOD's top-level or group[1] keys, words the message must hold)
    ("unknown robot (odd)", {"robots": [5]}, ["robots", "5", "even"]),
    ("unknown robot (< 4)", {"robots": [2]}, ["robots", "2", ">= 4"]),
    ("robot not a number", {"robots": ["six"]}, ["robots", "six"]),
    ("leg out of range", {"g.amputation": ["L4"]}, ["amputation", "L4", "L1..L2"]),
    ("too many legs", {"g.amputation": ["L1,L2,R1"]}, ["amputation", "at most 2"]),
    ("max legs > half", {"g.max_amputated": 3}, ["max_amputated", "3", "half"]),
    ("negative trials", {"g.trials": -1}, ["trials", "-1", ">= 1"]),
    ("zero trials", {"g.trials": 0}, ["trials", "0"]),
    ("trials missing", {"g.trials": None}, ["trials", "required"]),
    ("rate > 1", {"g.a_slow": 1.5}, ["a_slow = 1.5", "in [0, 1]"]),
    ("rate < 0", {"g.b_fast": -0.1}, ["b_fast = -0.1", "in [0, 1]"]),
    ("negative noise", {"g.noise_std": -0.1}, ["noise_std = -0.1", ">= 0"]),
    ("renamed key", {"g.noise": 0.1}, ["unknown key 'noise'", "now 'noise_std'"]),
    ("unknown mode", {"g.mode": "turbo"}, ["mode", "turbo", "adaptive", "slow_only"]),
    ("unknown top key", {"secnds": 3}, ["unknown key", "secnds", "did you mean 'seconds'"]),
    ("unknown group key", {"g.nosie": 0.1}, ["unknown key", "nosie", "noise_std"]),
    ("amputation after end", {"g.amputation_time": 2.0}, ["amputation_time", "2.0", "before"]),
    ("bad amputation mode", {"g.amputation_mode": "cut"}, ["amputation_mode", "cut", "lift"]),
    ("fixed without alpha", {"g.mode": "fixed"}, ["alpha_fixed", "required"]),
    ("alpha missing robot", {"g.mode": "fixed", "g.alpha_fixed": {"6": 0.1}}, ["missing 4"]),
    ("negative alpha", {"g.mode": "fixed", "g.alpha_fixed": -1.0}, ["alpha_fixed", "-1.0"]),
    ("negative seed", {"seed": -3}, ["seed", "-3"]),
    ("bad friction", {"friction": [1.2, 0.8]}, ["friction", "lo <= hi"]),
    ("bad name", {"name": "a/b"}, ["name = 'a/b'", "file-name"]),
    ("empty pattern", {"g.amputation": ["L1", ""]}, ["amputation = ''", "at least one leg"]),
    ("bad alpha table key", {"g.alpha_fixed": {"x": 0.1}}, ["alpha_fixed", "'x'", "leg count"]),
    ("zero seconds", {"seconds": 0.0}, ["seconds", "0.0", "> 0"]),
    ("no groups", {"group": []}, ["group", "at least one"]),
    ("duplicate group", {"g.name": "intact"}, ["name", "intact", "unique"]),
]


def _bad_dict(change: dict) -> dict:
    import tomllib

    data = tomllib.loads(GOOD)
    for key, value in change.items():
        target, key = (data["group"][1], key[2:]) if key.startswith("g.") else (data, key)
        if value is None:
            target.pop(key)
        else:
            target[key] = value
    return data


@pytest.mark.parametrize("what, change, words", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_fails_with_named_field_before_compiling(
    what, change, words, no_compile, tmp_path
):
    with pytest.raises(schema.StudyError) as info:
        study = studyfile.from_dict(_bad_dict(change), "bad.toml")
        runner.run_study(study, tmp_path)  # not reached: from_dict validates
    msg = str(info.value)
    for w in words:
        assert w in msg, f"{what}: {w!r} not in {msg!r}"
    assert not list(tmp_path.iterdir())


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(schema.StudyError, match="cannot read"):
        studyfile.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nrobots = [4\n')
    with pytest.raises(schema.StudyError, match=r"bad.toml: malformed TOML"):
        studyfile.load(bad)
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{")
    with pytest.raises(schema.StudyError, match="malformed JSON"):
        studyfile.load(bad_json)
    with pytest.raises(schema.StudyError, match="name is missing"):
        studyfile.loads("[[group]]\ntrials = 1\n")
