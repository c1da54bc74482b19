"""lab.studies.shrink: the two-step shrink gives the one-step size and nearly its pixels."""

from __future__ import annotations

import cv2
import numpy as np

from glaredet.preprocess import resize_long_side
from lab.studies import shrink


def _smooth(h: int, w: int) -> np.ndarray:
    rng = np.random.default_rng(1)
    return cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), np.uint8), (0, 0), 4)


def test_the_two_step_shrink_halves_only_large_even_frames_and_keeps_the_size():
    big = _smooth(1080, 1920)
    two, one = shrink.two_step(big, 256), resize_long_side(big, 256)
    assert two.shape == one.shape == (144, 256, 3)
    assert np.abs(two.astype(int) - one.astype(int)).max() <= 2
    for h, w in ((720, 1280), (1081, 1920), (3, 1)):  # too small, odd, tiny: one step
        image = _smooth(h, w)
        assert np.array_equal(shrink.two_step(image, 256), resize_long_side(image, 256))


def test_the_frame_timing_reports_a_ratio_and_the_difference():
    row = shrink.frame_timing(64, (768, 432), rounds=2)
    assert row["to"] == [64, 36] and row["ratio"] > 0 and row["max_grey_difference"] <= 2
