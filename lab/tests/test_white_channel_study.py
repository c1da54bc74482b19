"""lab.studies.white_channel on hand-made flags and scores."""

from dataclasses import replace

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


def test_each_check_study_takes_out_one_check_at_a_time():
    from lab.studies.each_check import REFERENCE
    from lab.studies.each_check import RULES as CHECKS

    own = DecisionConfig(
        p_min=0.6, max_surround=240, grow_to=0.3, saturation_channel="max", saturation_level=254
    )
    got = decisions(own, CHECKS)
    assert got[0] == own and CHECKS[0][0] == REFERENCE
    named = dict(zip([r for r, _ in CHECKS], got, strict=True))
    assert named["no white clipping"] == replace(own, min_saturated=0.0)
    assert named["no surround"] == replace(own, max_surround=256)
    assert named["no growth"] == replace(own, grow_to=1.0)
    none = named["none"]
    assert (none.min_saturated, none.max_surround, none.min_area, none.grow_to) == (0, 256, 0, 1)
    assert (none.p_min, none.saturation_level) == (own.p_min, own.saturation_level)


def test_each_check_decides_a_frame_as_its_rule_says():
    # a bright, unclipped blob of 2% of the map: the white check removes it, the others not
    from glaredet.decision import decide
    from lab.studies.each_check import RULES as CHECKS

    prob = np.zeros((50, 50), np.float32)
    prob[10:17, 10:17] = 0.95
    image = np.full((50, 50, 3), 40, np.uint8)
    image[10:17, 10:17] = 230
    own = DecisionConfig(
        p_min=0.6, max_surround=240, saturation_channel="max", saturation_level=254
    )

    def found() -> dict[str, bool]:
        return {
            r: decide(prob, d, image=image).has_glare
            for (r, _), d in zip(CHECKS, decisions(own, CHECKS), strict=True)
        }

    assert found() == {
        "own": False,
        "no white clipping": True,
        "no surround": False,
        "minimum area 0.5%": False,
        "no minimum area": False,
        "no growth": False,
        "none": True,
    }
    # a clipped blob of 0.64% of the map: only the rules under the 1% minimum area keep it
    prob[:] = 0.0
    prob[30:34, 30:34] = 0.95
    image[30:34, 30:34] = 255
    assert [r for r, kept in found().items() if kept] == [
        "minimum area 0.5%",
        "no minimum area",
        "none",
    ]


def test_paired_f1_and_table_against_another_reference():
    from lab.studies.each_check import REFERENCE
    from lab.studies.each_check import RULES as CHECKS

    f1 = np.zeros((2, len(CHECKS)))
    f1[:, 0] = [0.4, 0.6]
    f1[:, -1] = [0.5, 0.5]
    got = paired_f1(f1, CHECKS, REFERENCE)
    assert got["own"] == {"f1": 0.5, "minus_own": 0.0, "se": 0.0}
    assert got["none"]["minus_own"] == 0.0 and got["none"]["se"] == pytest.approx(0.1)
    groups = rates_by_group(np.ones((1, len(CHECKS)), bool), np.array([True]), ["c:sun"], CHECKS)
    res = {
        "groups": groups,
        "rules": dict(CHECKS),
        "reference": REFERENCE,
        "release_pixel_f1": got,
        "release_images": 2,
    }
    table = markdown(res)
    assert "| group | frames | own | no white clipping |" in table
    assert "| release: pixel F1 (against own) | 2 | 0.5000 (+0.0000 ± 0.0000)" in table
