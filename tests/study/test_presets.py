"""mjx_legs.study.presets: the quick and paper studies, and filling in the baselines' alpha."""

import numpy as np
import pytest

from mjx_legs.study import presets, schema, validation
from mjx_legs.study import spec as st
from mjx_legs.study import table as tb


@pytest.mark.parametrize("kind", presets.KINDS)
def test_presets(kind):
    quick, paper = presets.preset("quick", kind), presets.preset("paper", kind)
    validation.validate(quick), validation.validate(paper)
    assert quick.robots == (6,) and paper.robots == (4, 6, 8, 20)
    assert paper.seconds == 30.0
    n = {"intact": 200, "amputation": 500, "baselines": 200}[kind]
    assert all(g.trials == n for g in paper.groups)
    if kind == "amputation":
        assert paper.groups[0].amputation == "random" and paper.groups[0].amputation_time == 15
    if kind == "baselines":
        assert [g.mode for g in paper.groups] == list(presets.BASELINE_MODES)
        assert st.unresolved(paper) == ["fixed"]
    with pytest.raises(schema.StudyError, match="name = 'fast'"):
        presets.preset("fast", kind)


def test_with_fixed_alpha_fills_placeholders_only():
    s = presets.preset("quick", "baselines")
    r = presets.with_fixed_alpha(s, {6: 0.08})
    assert st.unresolved(r) == [] and r.for_robot(6).groups[1].alpha_fixed == 0.08
    assert tb.expand(r, 6).alpha_fixed[np.flatnonzero(tb.expand(r, 6).mode == "fixed")[0]] == (
        np.float32(0.08)
    )
