"""Mask colour groups and per-group summaries of benchmarks/study_annotations.py."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
import study_annotations as sa


def _mask(white: int, red: int, pink: int = 0) -> np.ndarray:
    """A 10x10 mask with ``white`` white, ``red`` pure red and ``pink`` (255, 160, 160)
    pixels, JPEG-like noise on the background (never above 127)."""
    m = np.random.default_rng(0).integers(0, 60, (10, 10, 3)).astype(np.uint8)
    flat = m.reshape(-1, 3)
    flat[:white] = (250, 252, 248)
    flat[white : white + red] = (255, 3, 1)
    flat[white + red : white + red + pink] = (255, 160, 160)
    return m


def test_white_share_counts_white_among_glare_pixels():
    assert sa.white_share(_mask(30, 0)) == 1.0
    assert sa.white_share(_mask(0, 40)) == 0.0
    assert sa.white_share(_mask(10, 30)) == pytest.approx(0.25)
    assert sa.white_share(_mask(0, 10, pink=10)) == pytest.approx(0.5)  # pink: all > 127
    assert sa.white_share(np.zeros((4, 4, 3), np.uint8)) == 0.0


def test_groups_by_white_share():
    assert sa.group_of(0.0) == "red" and sa.group_of(0.049) == "red"
    assert sa.group_of(0.05) == "mixed" and sa.group_of(0.94) == "mixed"
    assert sa.group_of(0.95) == "white" and sa.group_of(1.0) == "white"


def test_summary_means_and_area_ratio_per_group():
    def rec(i: str, f1: float, tp: int, fp: int, fn: int) -> dict:
        r = {"precision": f1, "recall": f1, "f1": f1, "tp": tp, "fp": fp, "fn": fn}
        return {"id": i, "k": r}

    records = [rec("a", 0.2, 10, 20, 0), rec("b", 0.4, 10, 30, 0), rec("c", 0.9, 5, 0, 5)]
    out = sa.summary(records, {"a": "red", "b": "red", "c": "white"}, "k")
    assert out["red"]["images"] == 2 and out["red"]["f1"] == pytest.approx(0.3)
    assert out["red"]["median_predicted_to_true_area"] == pytest.approx(3.5)  # 3 and 4
    assert out["white"]["median_predicted_to_true_area"] == pytest.approx(0.5)
    assert out["all"]["images"] == 3 and "mixed" not in out
    assert out["red"]["mean_f1_lost_against_white"] == pytest.approx(2 * (0.9 - 0.3) / 3)
