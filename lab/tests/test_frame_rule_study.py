"""lab.studies.frame_rule: region features, the group merit and the fitted score."""

from __future__ import annotations

import numpy as np
import pytest

from glaredet.decision import DecisionConfig
from lab.studies import frame_rule as fr


def _frame(kind: str, group: str, prob: np.ndarray, image: np.ndarray) -> fr.Frame:
    return fr.Frame("s", f"{group}/{kind}", group, kind, prob, image)


def test_group_merit_counts_each_camera_once():
    flags = np.array([True, False, True, True, False, False, False, True])
    labels = np.array([True, True, False, True, True, True, False, False])
    groups = np.array(["a", "a", "a", "b", "b", "b", "c", "c"])
    # a: recall 1/2 - false alarms 1/1; b: recall 1/3; c: 1 - false alarms 1/2
    assert fr.group_merit(flags, labels, groups) == pytest.approx((-0.5 + 1 / 3 + 0.5) / 3)


def test_region_features_read_the_region_and_its_ring():
    image = np.full((40, 40, 3), 60, np.uint8)
    image[10:20, 10:20] = (250, 240, 200)  # a yellowish bright square, its surround dark
    prob = np.zeros((40, 40), np.float32)
    prob[10:20, 10:20] = 0.9
    got = fr.region_features(_frame("sun", "g", prob, image), DecisionConfig())
    assert got.shape == (1, len(fr.FEATURES))
    row = dict(zip(fr.FEATURES, got[0], strict=True))
    assert row["peak"] == pytest.approx(0.9, abs=1e-6)
    assert row["mass"] == pytest.approx(np.sqrt(100 / 1600))
    assert row["white"] == pytest.approx(200 / 255) and row["value"] == pytest.approx(250 / 255)
    assert row["ring_white"] == pytest.approx(60 / 255)
    luma = 0.299 * 250 + 0.587 * 240 + 0.114 * 200
    assert row["standout"] == pytest.approx((luma - 60) / 255, abs=2 / 255)


def test_a_frame_without_a_region_has_one_row_of_zeros_and_its_frame_features():
    image = np.full((16, 16, 3), 255, np.uint8)
    got = fr.region_features(_frame("clear", "g", np.zeros((16, 16), np.float32), image),
                             DecisionConfig())  # fmt: skip
    assert got.shape == (1, len(fr.FEATURES))
    assert got[0, : len(fr.FEATURES) - 2].tolist() == [0.0] * (len(fr.FEATURES) - 2)
    assert got[0, -2] == pytest.approx(1.0) and got[0, -1] == pytest.approx(0.0)


def test_the_score_learns_the_feature_that_separates_and_carries_to_a_new_group():
    rng = np.random.default_rng(0)
    feats, labels, groups = [], [], []
    for g in ("a", "b", "c"):
        for i in range(30):
            glare = i % 2 == 0
            # two regions a frame; a glare frame's strongest one is white, a clear one's not
            rows = rng.uniform(0.2, 0.6, (2, 4))
            if glare:
                rows[1, 2] = rng.uniform(0.9, 1.0)
            feats.append(rows)
            labels.append(glare)
            groups.append(g)
    y, gr = np.array(labels), np.array(groups)
    train = gr != "c"
    score = fr.fit_score([f for f, t in zip(feats, train, strict=True) if t], y[train], gr[train])
    held = [f for f, t in zip(feats, train, strict=True) if not t]
    flags = score.frame_scores(held) >= score.threshold
    assert flags.tolist() == y[~train].tolist()
    s = score.frame_scores(held)
    assert ((0 <= s) & (s <= 1)).all()
