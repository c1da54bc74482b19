"""Copy-paste augmentation (glaredet.copypaste): a screen blend that only adds light, and
a paste whose mask is the union of the crop's glare and the donor's."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from glaredet.copypaste import paste_glare, screen_blend


def test_screen_blend_by_hand():
    base = np.array([[[0, 100, 255], [200, 50, 10]]], np.uint8)
    light = np.array([[[255, 100, 0], [255, 255, 255]]], np.uint8)
    alpha = np.array([[1.0, 0.5]], np.float32)
    out = screen_blend(base, light, alpha)
    # 255 - (255 - b) * (1 - a * l / 255)
    want = [[[255, 100 + 155 * 100 / 255, 255], [200 + 55 * 0.5, 50 + 205 * 0.5, 10 + 245 * 0.5]]]
    assert np.array_equal(out, np.round(np.array(want)).astype(np.uint8))


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.uint8, (4, 5, 3)),
    arrays(np.uint8, (4, 5, 3)),
    arrays(np.float32, (4, 5), elements=st.floats(0, 1, width=32)),
)
def test_screen_blend_only_adds_light(base, light, alpha):
    out = screen_blend(base, light, alpha)
    assert out.dtype == np.uint8 and out.shape == base.shape
    assert (out >= base).all()  # never darker
    full = screen_blend(base, light, np.ones_like(alpha))
    assert (full >= light).all()  # at full weight at least the light itself
    assert np.array_equal(screen_blend(base, light, np.zeros_like(alpha)), base)


def _scene(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 120, (60, 80, 3), dtype=np.uint8)
    mask = np.zeros((60, 80), bool)
    mask[10:20, 50:65] = True
    image[mask] = 255
    return image, mask


def test_paste_adds_the_donor_glare_and_keeps_the_crop_glare():
    image, mask = _scene(0)
    donor = np.zeros((90, 120, 3), np.uint8)
    dmask = np.zeros((90, 120), bool)
    dmask[40:60, 30:50] = True  # one white square of glare on black
    donor[dmask] = 255
    rng = np.random.default_rng(1)
    for _ in range(20):
        out, omask = paste_glare(image, mask, donor, dmask, rng)
        assert out.shape == image.shape and out.dtype == np.uint8 and omask.dtype == bool
        assert omask[mask].all()  # the crop's own glare stays glare
        added = omask & ~mask
        assert added.any()  # a region was pasted
        core = cv2.erode(added.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        assert (out[core] >= 250).all()  # pasted glare is as bright as the donor's
        assert (out[added].astype(int) > image[added] + 40).all()  # its edge brighter too
        assert (out >= image).all()  # the paste only adds light
        # the donor's black background leaves the crop as it was away from the glare
        far = ~np.asarray(cv2.dilate(omask.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0)
        assert np.array_equal(out[far], image[far])
    # the inputs are not changed
    assert np.array_equal(mask, _scene(0)[1]) and np.array_equal(image, _scene(0)[0])


def test_paste_without_donor_glare_changes_nothing():
    image, mask = _scene(2)
    out, omask = paste_glare(
        image,
        mask,
        np.zeros((30, 30, 3), np.uint8),
        np.zeros((30, 30), bool),
        np.random.default_rng(0),
    )
    assert np.array_equal(out, image) and np.array_equal(omask, mask)
    assert out is not image and omask is not mask


def test_large_donor_regions_are_shrunk_to_fit():
    image, mask = _scene(3)
    donor = np.full((400, 400, 3), 255, np.uint8)
    dmask = np.ones((400, 400), bool)  # glare over the whole donor: larger than the crop
    rng = np.random.default_rng(4)
    for _ in range(10):
        _, omask = paste_glare(image, mask, donor, dmask, rng)
        added = omask & ~mask
        ys, xs = np.nonzero(added)
        assert ys.size and max(np.ptp(ys), np.ptp(xs)) + 1 <= 0.6 * 1.3 * 60 + 1
