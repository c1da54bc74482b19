"""lab.studies.white_channel on hand-made flags and scores."""

import numpy as np
import pytest

from glaredet.decision import DecisionConfig
from lab.studies.white_channel import RULES, decisions, markdown, paired_f1, rates_by_group


def test_each_rule_changes_the_white_check_alone():
    own = DecisionConfig(p_min=0.6, max_surround=240, grow_to=0.3, min_area=0.02)
    got = decisions(own)
    assert got[0] == own and len(got) == len(RULES)
    for d, (_, fields) in zip(got, RULES, strict=True):
        rest = {k: v for k, v in d.to_dict().items() if k not in fields}
        assert rest == {k: v for k, v in own.to_dict().items() if k not in fields}
        assert all(getattr(d, k) == v for k, v in fields.items())


def test_rates_per_group_and_rule():
    k = len(RULES)
    flags = np.zeros((5, k), bool)
    flags[:2, -1] = True  # the last rule finds both suns
    flags[4, -1] = True  # and flags one of the three clear frames
    glare = np.array([True, True, False, False, False])
    groups = ["cam:sun", "cam:sun", "cam:clear", "cam:clear", "cam:clear"]
    res = rates_by_group(flags, glare, groups)
    last = RULES[-1][0]
    assert res["cam:sun"]["frames"] == 2 and res["cam:sun"]["rules"][last]["recall"] == 1.0
    assert res["cam:sun"]["rules"]["own"]["recall"] == 0.0
    assert res["cam:clear"]["rules"][last]["false_alarms"] == pytest.approx(1 / 3)
    table = markdown({"groups": res})
    assert "| cam:sun | 2 |" in table and "100.0%" in table and "33.3%" in table


def test_paired_f1_against_the_cvs_own_rule():
    names = [r for r, _ in RULES]
    f1 = np.zeros((4, len(RULES)))
    f1[:, names.index("min@245")] = [0.5, 0.5, 0.5, 0.5]
    f1[:, names.index("max@254")] = [0.6, 0.5, 0.7, 0.4]
    got = paired_f1(f1)
    assert got["min@245"] == {"f1": 0.5, "minus_min245": 0.0, "se": 0.0}
    assert got["max@254"]["f1"] == 0.55 and got["max@254"]["minus_min245"] == 0.05
    # the differences 0.1, 0, 0.2, -0.1: std (n-1) 0.1291, over sqrt(4)
    assert got["max@254"]["se"] == pytest.approx(0.0645, abs=1e-4)
