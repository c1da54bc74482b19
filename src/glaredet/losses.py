"""Training losses on logits ``(B, 1, H, W)`` against binary masks of the same shape.

- weighted cross-entropy (the paper's loss): per pixel, the glare class weighted by
  ``pos_weight``;
- soft Dice, per crop: ``1 - (2 sum(p y) + 1) / (sum(p) + sum(y) + 1)`` with
  ``p = sigmoid(logits)``;
- Lovasz hinge, per crop (Berman, Rannen Triki and Blaschko, CVPR 2018): the Lovasz
  extension of the Jaccard loss of the thresholded prediction (logit > 0), applied to the
  hinge errors ``max(0, 1 - logit * (2y - 1))``. Unlike Dice on probabilities it scores the
  crop's mask as the decision will cut it, so a crop with a large glare region and one with
  a small one weigh alike, whatever the share of pixels they hold. On a crop without glare
  it reduces to the hinge error of its most glare-like pixel.
"""

from __future__ import annotations

from typing import Any

__all__ = ["LOSSES", "dice_loss", "lovasz_hinge", "training_loss", "weighted_bce"]

# the loss names a recipe may give, and the terms each adds up
LOSSES: dict[str, tuple[str, ...]] = {
    "wce": ("wce",),
    "wce+dice": ("wce", "dice"),
    "wce+lovasz": ("wce", "lovasz"),
}


def weighted_bce(logits: Any, target: Any, pos_weight: float) -> Any:
    """Mean per-pixel binary cross-entropy, glare pixels weighted by ``pos_weight``."""
    import torch
    import torch.nn.functional as F

    pw = torch.tensor(pos_weight, dtype=logits.dtype)
    return F.binary_cross_entropy_with_logits(logits, target, pos_weight=pw)


def dice_loss(logits: Any, target: Any) -> Any:
    """Soft Dice loss per crop (smoothed by 1), mean over the batch; in [0, 1]."""
    import torch

    p = torch.sigmoid(logits)
    inter = (p * target).sum(dim=(1, 2, 3))
    denom = p.sum(dim=(1, 2, 3)) + target.sum(dim=(1, 2, 3))
    return (1 - (2 * inter + 1.0) / (denom + 1.0)).mean()


def lovasz_hinge(logits: Any, target: Any) -> Any:
    """Lovasz hinge per crop, mean over the batch; >= 0.

    For each crop, the hinge errors ``e = max(0, 1 - s * logit)`` (``s = 2y - 1``) sorted in
    decreasing order are weighted by the increments of the Jaccard loss of the growing set
    of the most wrong pixels: ``sum_i e_(i) (J(i) - J(i-1))`` with
    ``J(i) = 1 - |y minus first i| / |y union first i|``. Where the errors are 0 or one
    value ``t`` on a set ``M`` of pixels, this is ``t * |M| / |y union M|``.
    """
    import torch
    import torch.nn.functional as F

    n = logits.shape[0]
    lg = logits.reshape(n, -1)
    gt = target.reshape(n, -1).to(lg.dtype)
    errors = 1.0 - lg * (2.0 * gt - 1.0)
    errors_sorted, order = torch.sort(errors, dim=1, descending=True)
    with torch.no_grad():
        gt_sorted = torch.gather(gt, 1, order)
        total = gt_sorted.sum(dim=1, keepdim=True)
        intersection = total - gt_sorted.cumsum(dim=1)
        union = total + (1.0 - gt_sorted).cumsum(dim=1)  # >= 1 at every position
        jaccard = 1.0 - intersection / union
        weights = torch.cat([jaccard[:, :1], jaccard[:, 1:] - jaccard[:, :-1]], dim=1)
    return (F.relu(errors_sorted) * weights).sum(dim=1).mean()


def training_loss(
    logits: Any, target: Any, loss: str, pos_weight: float, overlap_weight: float
) -> Any:
    """The loss ``loss`` (a key of :data:`LOSSES`): weighted cross-entropy plus, for the
    combined losses, ``overlap_weight`` times the Dice or Lovasz term."""
    terms = LOSSES[loss]
    value = weighted_bce(logits, target, pos_weight)
    if "dice" in terms:
        value = value + overlap_weight * dice_loss(logits, target)
    if "lovasz" in terms:
        value = value + overlap_weight * lovasz_hinge(logits, target)
    return value
