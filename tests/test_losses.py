"""The training losses against references written independently of their code."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from glaredet.losses import (
    LOSSES,
    dice_loss,
    edge_parts,
    lovasz_hinge,
    soft_bce,
    thin_parts,
    training_loss,
    weighted_bce,
)


def _jaccard_loss(truth: np.ndarray, wrong: np.ndarray) -> float:
    """Jaccard loss of a prediction whose mispredicted pixels are ``wrong``:
    ``|wrong| / |truth union wrong|`` (0 for an empty union)."""
    union = np.logical_or(truth, wrong).sum()
    return float(wrong.sum() / union) if union else 0.0


def _lovasz_by_levels(errors: np.ndarray, truth: np.ndarray) -> float:
    """The Lovasz extension as the integral over levels t > 0 of the Jaccard loss of the
    set {errors >= t}: a sum over the distinct positive error values, no sorting of pixels."""
    levels = np.unique(errors[errors > 0])[::-1]
    total = 0.0
    for k, level in enumerate(levels):
        below = levels[k + 1] if k + 1 < len(levels) else 0.0
        total += (level - below) * _jaccard_loss(truth, errors >= level)
    return total


def _as_batch(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.asarray(a, np.float64))[None, None]


masks = arrays(np.bool_, st.tuples(st.integers(1, 6), st.integers(1, 6)))


@settings(max_examples=60, deadline=None)
@given(data=st.data(), truth=masks)
def test_lovasz_matches_the_level_integral(data, truth):
    logits = data.draw(arrays(np.float64, truth.shape, elements=st.floats(-3, 3, allow_nan=False)))
    signs = np.where(truth, 1.0, -1.0)
    errors = 1.0 - logits * signs
    got = float(lovasz_hinge(_as_batch(logits), _as_batch(truth)))
    assert got == pytest.approx(_lovasz_by_levels(errors, truth), abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(data=st.data(), truth=masks, t=st.floats(0.05, 4.0))
def test_lovasz_of_one_error_level_is_that_level_times_the_jaccard_loss(data, truth, t):
    wrong = data.draw(arrays(np.bool_, truth.shape))
    signs = np.where(truth, 1.0, -1.0)
    # error t on the wrong pixels, a margin of 1 (error 0) on the others
    logits = np.where(wrong, signs * (1.0 - t), signs * 2.0)
    got = float(lovasz_hinge(_as_batch(logits), _as_batch(truth)))
    assert got == pytest.approx(t * _jaccard_loss(truth, wrong), abs=1e-9)


def test_lovasz_on_a_crop_without_glare_is_the_worst_pixels_hinge():
    logits = torch.tensor([[[[-3.0, -0.2], [-1.5, 0.4]]]])
    got = float(lovasz_hinge(logits, torch.zeros_like(logits)))
    assert got == pytest.approx(1.0 + 0.4)


def test_lovasz_is_per_crop_and_gives_gradients():
    truth = torch.zeros(2, 1, 4, 4)
    truth[0, 0, :2] = 1  # a large region in one crop
    truth[1, 0, 0, 0] = 1  # one pixel in the other
    logits = torch.where(truth > 0, -0.5, 0.5).requires_grad_(True)  # everything wrong
    loss = lovasz_hinge(logits, truth)
    # each crop is entirely wrong with error 1.5: its Jaccard loss is 1, whatever its size
    assert float(loss.detach()) == pytest.approx(1.5)
    loss.backward()
    assert logits.grad is not None and bool((logits.grad[truth > 0] < 0).all())


def test_combined_losses_add_their_terms():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(3, 1, 8, 8, generator=g)
    truth = (torch.rand(3, 1, 8, 8, generator=g) > 0.7).float()
    wce = weighted_bce(logits, truth, 3.0)
    assert set(LOSSES) == {"wce", "wce+dice", "wce+lovasz"}
    assert float(training_loss(logits, truth, "wce", 3.0, 0.5)) == pytest.approx(float(wce))
    dice = float(dice_loss(logits, truth))
    lov = float(lovasz_hinge(logits, truth))
    assert float(training_loss(logits, truth, "wce+dice", 3.0, 0.5)) == pytest.approx(
        float(wce) + 0.5 * dice
    )
    assert float(training_loss(logits, truth, "wce+lovasz", 3.0, 0.5)) == pytest.approx(
        float(wce) + 0.5 * lov
    )
    # the weighted cross-entropy by hand
    p = torch.sigmoid(logits)
    by_hand = -(3.0 * truth * torch.log(p) + (1 - truth) * torch.log(1 - p)).mean()
    assert float(wce) == pytest.approx(float(by_hand), rel=1e-5)


def _thin_by_hand(mask: np.ndarray, radius: int) -> np.ndarray:
    """Glare pixels that no all-glare (2 radius + 1)-square covers, the squares free to
    reach beyond the frame (whose outside counts as glare)."""
    r = radius
    padded = np.pad(mask, r, constant_values=True)
    covered = np.zeros_like(padded)
    k = 2 * r + 1
    for y in range(padded.shape[0] - k + 1):
        for x in range(padded.shape[1] - k + 1):
            if padded[y : y + k, x : x + k].all():
                covered[y : y + k, x : x + k] = True
    return mask & ~covered[r:-r, r:-r]


@settings(max_examples=60, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(1, 12), st.integers(1, 12))), st.integers(1, 2))
def test_thin_parts_are_the_pixels_no_square_of_glare_covers(mask, radius):
    got = thin_parts(_as_batch(mask), radius)[0, 0].numpy() > 0.5
    np.testing.assert_array_equal(got, _thin_by_hand(mask, radius))


def test_thin_weight_weighs_a_ray_and_leaves_a_disc_alone():
    truth = np.zeros((24, 24), bool)
    truth[4:14, 4:14] = True  # a thick core
    truth[18, 2:22] = True  # a one-pixel ray
    t = _as_batch(truth).float()
    thin = thin_parts(t)[0, 0].numpy() > 0.5
    assert thin[18, 2:22].all() and not thin[4:14, 4:14].any()
    logits = torch.zeros_like(t)
    plain = float(weighted_bce(logits, t, 3.0))
    assert float(weighted_bce(logits, t, 3.0, 0.0)) == plain
    # every pixel's loss is log 2 at logit 0: the weights' mean by hand
    weights = np.where(truth, 3.0, 1.0) * np.where(thin, 5.0, 1.0)
    assert float(weighted_bce(logits, t, 3.0, 4.0)) == pytest.approx(np.log(2) * weights.mean())
    assert float(training_loss(logits, t, "wce+dice", 3.0, 1.0, 4.0)) == pytest.approx(
        float(weighted_bce(logits, t, 3.0, 4.0)) + float(dice_loss(logits, t))
    )


def _edge_by_hand(mask: np.ndarray, radius: int) -> np.ndarray:
    """Pixels with both a glare and a background pixel within ``radius`` (chessboard
    distance), looking only inside the frame."""
    h, w = mask.shape
    out = np.zeros_like(mask)
    for y in range(h):
        for x in range(w):
            win = mask[max(0, y - radius) : y + radius + 1, max(0, x - radius) : x + radius + 1]
            out[y, x] = win.any() and not win.all()
    return out


@settings(max_examples=60, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(1, 12), st.integers(1, 12))), st.integers(1, 2))
def test_edge_parts_are_the_pixels_near_both_classes(mask, radius):
    got = edge_parts(_as_batch(mask).float(), radius)[0, 0].numpy()
    assert set(np.unique(got)) <= {0.0, 1.0}
    np.testing.assert_array_equal(got > 0.5, _edge_by_hand(mask, radius))


def test_edge_weight_weighs_the_ring_round_a_region_and_multiplies_with_thin():
    truth = np.zeros((20, 20), bool)
    truth[5:15, 5:15] = True
    t = _as_batch(truth).float()
    edge = edge_parts(t)[0, 0].numpy() > 0.5
    # a 2-px ring: the region's outermost pixels and the background touching them
    ring = np.zeros_like(truth)
    ring[4:16, 4:16] = True
    ring[6:14, 6:14] = False
    np.testing.assert_array_equal(edge, ring)
    logits = torch.zeros_like(t)
    assert float(weighted_bce(logits, t, 3.0, 0.0, 0.0)) == float(weighted_bce(logits, t, 3.0))
    weights = np.where(truth, 3.0, 1.0) * np.where(edge, 5.0, 1.0)
    got = float(weighted_bce(logits, t, 3.0, 0.0, 4.0))
    assert got == pytest.approx(np.log(2) * weights.mean())
    # a frame-filling mask has no edge, the frame's border included
    full = torch.ones(1, 1, 6, 6)
    assert float(edge_parts(full).sum()) == 0.0
    # with a ray, the thin and edge factors multiply
    truth[18, 2:18] = True
    t = _as_batch(truth).float()
    thin = thin_parts(t)[0, 0].numpy() > 0.5
    edge = edge_parts(t)[0, 0].numpy() > 0.5
    weights = np.where(truth, 3.0, 1.0) * np.where(thin, 3.0, 1.0) * np.where(edge, 5.0, 1.0)
    got = float(weighted_bce(logits, t, 3.0, 2.0, 4.0))
    assert got == pytest.approx(np.log(2) * weights.mean())
    assert float(training_loss(logits, t, "wce+dice", 3.0, 1.0, 2.0, 4.0)) == pytest.approx(
        got + float(dice_loss(logits, t))
    )


def test_soft_bce_by_hand_and_smallest_at_the_targets():
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(2, 1, 6, 6, generator=g)
    q = torch.rand(2, 1, 6, 6, generator=g)
    p = torch.sigmoid(logits)
    by_hand = -(q * torch.log(p) + (1 - q) * torch.log(1 - p)).mean()
    assert float(soft_bce(logits, q)) == pytest.approx(float(by_hand), rel=1e-5)
    # at p == q it is the targets' mean entropy, and any other map scores more
    at_q = torch.logit(q.clamp(1e-4, 1 - 1e-4))
    entropy = -(q * torch.log(q) + (1 - q) * torch.log(1 - q)).mean()
    assert float(soft_bce(at_q, q)) == pytest.approx(float(entropy), abs=1e-3)
    assert float(soft_bce(logits, q)) > float(soft_bce(at_q, q))
    # on a mask it is the plain (unweighted) cross-entropy
    mask = (q > 0.5).float()
    assert float(soft_bce(logits, mask)) == pytest.approx(float(weighted_bce(logits, mask, 1.0)))
