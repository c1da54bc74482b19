"""The guided filter and the decision replica of lab/studies/guided.py."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from glaredet.decision import DecisionConfig, decide
from lab import selection
from lab.studies import common
from lab.studies import guided as sg


def _reference(guide: np.ndarray, src: np.ndarray, r: int, eps: float) -> np.ndarray:
    """He et al.'s filter pixel by pixel: a, b per window by least squares, then averaged
    over the windows holding each pixel (borders mirrored without repeating the edge)."""
    g = np.pad(guide.astype(np.float64), r, mode="reflect")
    p = np.pad(src.astype(np.float64), r, mode="reflect")
    h, w = guide.shape
    a = np.zeros((h + 2 * r, w + 2 * r))
    b = np.zeros_like(a)
    for y in range(r, h + r):  # a window centred on every image pixel
        for x in range(r, w + r):
            gw = g[y - r : y + r + 1, x - r : x + r + 1]
            pw = p[y - r : y + r + 1, x - r : x + r + 1]
            a[y, x] = ((gw * pw).mean() - gw.mean() * pw.mean()) / (gw.var() + eps)
            b[y, x] = pw.mean() - a[y, x] * gw.mean()
    # the mean of a and b over the windows covering a pixel: mirror the centres as well
    a = np.pad(a[r : h + r, r : w + r], r, mode="reflect")
    b = np.pad(b[r : h + r, r : w + r], r, mode="reflect")
    out = np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            ma = a[y : y + 2 * r + 1, x : x + 2 * r + 1].mean()
            mb = b[y : y + 2 * r + 1, x : x + 2 * r + 1].mean()
            out[y, x] = ma * guide[y, x] + mb
    return out


@settings(max_examples=25, deadline=None)
@given(
    st.integers(4, 12),
    st.integers(4, 12),
    st.integers(1, 3),
    st.sampled_from([1e-4, 1e-2, 1.0]),
    st.integers(0, 2**31 - 1),
)
def test_guided_filter_matches_a_pixel_by_pixel_reference(h, w, r, eps, seed):
    rng = np.random.default_rng(seed)
    guide = rng.random((h, w)).astype(np.float32)
    src = rng.random((h, w)).astype(np.float32)
    r = min(r, h - 1, w - 1)
    got = sg.guided_filter(guide, src, r, eps)
    assert got.shape == (h, w) and got.dtype == np.float32
    np.testing.assert_allclose(got, _reference(guide, src, r, eps), atol=2e-4)


def test_guided_filter_moves_a_blurred_edge_onto_the_guides_edge():
    """A bright square in the guide, a blurred and shifted copy as the map: thresholded at
    0.5 the guided map is a third closer to the square than the map itself at least."""
    guide = np.zeros((64, 64), np.float32)
    guide[16:48, 16:48] = 1.0
    src = np.zeros((64, 64), np.float32)
    src[20:52, 20:52] = 1.0
    src = np.asarray(cv2.GaussianBlur(src, (0, 0), 4), np.float32)
    out = sg.guided_filter(guide, src, 6, 1e-3)
    truth = guide > 0.5

    def wrong(m: np.ndarray) -> int:
        return int(np.count_nonzero(m != truth))

    assert wrong(out > 0.5) < wrong(src > 0.5) * 2 / 3


def test_a_flat_guide_gives_the_mean_of_window_means():
    """No edges to follow: a = 0, b = the window mean, so the map is box-filtered twice."""
    src = np.random.default_rng(0).random((20, 20)).astype(np.float32)
    out = sg.guided_filter(np.full((20, 20), 0.3, np.float32), src, 2, 1e-3)

    def box(x: np.ndarray) -> np.ndarray:
        return np.asarray(cv2.boxFilter(x, cv2.CV_32F, (5, 5), borderType=cv2.BORDER_REFLECT_101))

    np.testing.assert_allclose(out, box(box(src)), atol=1e-5)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.3, 0.5, 0.7, 0.9]))
def test_floor_mask_on_the_bilinear_map_is_the_decision(seed, p_min):
    """The study's plain column must be what glaredet.decision.decide gives (no checks)."""
    rng = np.random.default_rng(seed)
    prob = cv2.GaussianBlur(rng.random((24, 32)).astype(np.float32), (0, 0), 2)
    prob = (prob - prob.min()) / (np.ptp(prob) + 1e-6)
    d = selection.with_gate(replace(DecisionConfig(), p_min=p_min), selection.FLOOR_ONLY)
    size = (80, 60)
    up = np.clip(cv2.resize(prob, size, interpolation=cv2.INTER_LINEAR), 0, 1)
    want = decide(prob, d, out_size=size, with_regions=False).mask
    np.testing.assert_array_equal(common.floor_mask(prob, up, d), want)
