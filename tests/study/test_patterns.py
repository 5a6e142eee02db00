"""mjx_legs.study.patterns: amputation patterns, exhaustive, random and parsed (the one parser
of study files and the command line)."""

import dataclasses
import math

import numpy as np
import pytest

from mjx_legs.study import options, patterns, schema, validation
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb
from tests.helpers import option_args, small_study


@pytest.mark.parametrize("n, k, count", [(4, 1, 4), (4, 2, 10), (6, 2, 21), (6, 3, 41)])
def test_exhaustive_pattern_counts(n, k, count):
    pats = patterns.all_patterns(n, k)
    assert len(pats) == count == sum(math.comb(n, i) for i in range(1, k + 1))
    assert len(set(pats)) == count


def test_one_pattern_parser_for_files_lists_and_the_command_line():
    """Patterns "L1,R3;L2" read the same in a study file (string or list) and on the CLI."""
    assert patterns.parse("L1,R3;L2") == patterns.parse(["L1,R3", "L2"]) == ("L1,R3", "L2")
    assert patterns.parse("L1;;L2;") == ("L1", "L2")  # empty patterns between separators
    assert patterns.parse("random") == "random" and patterns.parse("none") == "none"
    assert patterns.legs("L1,R3;L2", 6) == [(0, 5), (1,)]

    def one_group(amputation):
        return dataclasses.replace(
            small_study(), groups=(st.Group("g", amputation=amputation, amputation_time=1.0),)
        )

    as_text = tb.expand(one_group("L1,R2;L2"), 4)
    as_list = tb.expand(one_group(("L1,R2", "L2")), 4)
    cli_args = option_args("amputation", "--amputation", "L1,R2;L2", "--robots", "4")
    from_cli = tb.expand(options.from_args("amputation", cli_args), 4)
    for t in (as_text, as_list, from_cli):
        assert list(t.pattern) == ["L1,R2", "L2"]
    with pytest.raises(schema.StudyError, match="'L9' on 4 legs"):
        validation.validate(one_group("L1;L9"))


def test_random_patterns_follow_the_study_and_are_reproducible():
    draw = lambda: patterns.random_patterns(np.random.default_rng(3), 8, 2000, 4)  # noqa: E731
    a = draw()
    assert a == draw()
    sizes = np.array([len(p) for p in a])
    assert set(sizes) == {1, 2, 3, 4}
    np.testing.assert_allclose(np.bincount(sizes)[1:] / len(a), 0.25, atol=0.04)
    assert all(len(set(p)) == len(p) and max(p) < 8 for p in a)
    legs = np.bincount(np.concatenate(a), minlength=8) / sizes.sum()
    np.testing.assert_allclose(legs, 1 / 8, atol=0.02)
