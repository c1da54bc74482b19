"""The per-region thresholds of lab/studies/region.py on a hand-made probability map."""

from __future__ import annotations

import numpy as np

from lab.studies import common
from lab.studies import region as sr


def _map() -> np.ndarray:
    """100x100: a large region (peak 1.0, shoulder 0.75) and a small one (peak 0.8, 9 px)."""
    p = np.zeros((100, 100), np.float32)
    p[10:60, 10:60] = 0.75
    p[20:40, 20:40] = 1.0
    p[80:83, 80:83] = 0.8
    return p


def test_plain_is_one_threshold():
    thr, t_otsu = sr.thresholds(_map(), ("plain", 0.6, 0.0, 0.0))
    assert np.all(thr == max(0.6, t_otsu))


def test_peak_keeps_each_regions_top():
    p = _map()
    thr, t_otsu = sr.thresholds(p, ("peak", 0.6, 0.9, 0.0))
    kept = (p >= thr) & (p > t_otsu)
    assert kept[20:40, 20:40].all() and not kept[10:20, 10:60].any()  # the shoulder goes
    assert kept[80:83, 80:83].all()  # the small region's own peak is 0.8: it stays


def test_small_regions_get_a_higher_floor():
    p = _map()
    thr, t_otsu = sr.thresholds(p, ("small", 0.6, 0.01, 0.3))  # under 1% of the frame: 0.9
    kept = (p >= thr) & (p > t_otsu)
    assert not kept[80:83, 80:83].any()  # 9 px of 10,000, peak 0.8 < 0.9
    assert kept[10:60, 10:60].all()  # the large region keeps the floor 0.6


def test_nested_never_chooses_on_the_test_fold():
    # variant 1 is best on fold 0 only, variant 0 on the others: fold 0 must get variant 0
    table = np.array([[0.5, 0.9], [0.5, 0.9], [0.6, 0.1], [0.6, 0.1], [0.6, 0.1]])
    folds = np.array([0, 0, 1, 1, 2])
    got, chosen = common.nested(table, folds, np.array([True, True]))
    assert chosen[0] == 0 and got[0] == 0.5
    assert chosen[1] == 1  # fold 1 judged on folds 0 and 2: means 0.533 / 0.633
