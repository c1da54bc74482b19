"""Training losses on logits ``(B, 1, H, W)`` against binary masks of the same shape.

- weighted cross-entropy (the paper's loss): per pixel, the glare class weighted by
  ``pos_weight``; optionally the glare pixels of thin structures (the rays and streaks of
  a flare, :func:`thin_parts`) weighted ``1 + thin_weight`` times more, and the pixels at
  the mask's edge (either side, :func:`edge_parts`) ``1 + edge_weight`` times more;
- soft Dice, per crop: ``1 - (2 sum(p y) + 1) / (sum(p) + sum(y) + 1)`` with
  ``p = sigmoid(logits)``;
- Lovasz hinge, per crop (Berman, Rannen Triki and Blaschko, CVPR 2018): the Lovasz
  extension of the Jaccard loss of the thresholded prediction (logit > 0), applied to the
  hinge errors ``max(0, 1 - logit * (2y - 1))``. Unlike Dice on probabilities it scores the
  crop's mask as the decision will cut it, so a crop with a large glare region and one with
  a small one weigh alike, whatever the share of pixels they hold. On a crop without glare
  it reduces to the hinge error of its most glare-like pixel.
- distillation (:func:`soft_bce`): the mean per-pixel cross-entropy against a teacher's
  probabilities ``q`` in [0, 1] instead of a mask, ``-(q log p + (1 - q) log(1 - p))``;
  it is smallest where ``p = q``.
- boxes (:func:`box_peak_loss`): where a frame is labelled with boxes, not a mask, each
  glare box must hold glare: the mean of the top ``share`` of its logits is pushed up,
  ``softplus(-mean)`` = ``-log sigmoid(mean)``, while its surround (the box grown by a
  margin) is left out of the per-pixel terms (``known`` = 0 there) and the rest of the
  frame is taught as no glare.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "BOX_MIN_PIXELS",
    "EDGE_RADIUS",
    "LOSSES",
    "THIN_RADIUS",
    "box_peak_loss",
    "dice_loss",
    "edge_parts",
    "lovasz_hinge",
    "overlap_loss",
    "soft_bce",
    "thin_parts",
    "training_loss",
    "weighted_bce",
]

# half-side (px) of the square that a glare structure must hold to be thick, not thin
THIN_RADIUS = 2

# how far (px, chessboard distance) from the mask's edge a pixel counts as an edge pixel
EDGE_RADIUS = 1

# a box of a crop with fewer visible pixels than this gives no box term (the crop cut it)
BOX_MIN_PIXELS = 4

# the loss names a recipe may give, and the terms each adds up
LOSSES: dict[str, tuple[str, ...]] = {
    "wce": ("wce",),
    "wce+dice": ("wce", "dice"),
    "wce+lovasz": ("wce", "lovasz"),
}


def thin_parts(target: Any, radius: int = THIN_RADIUS) -> Any:
    """The glare pixels of ``target`` ``(B, 1, H, W)`` in {0, 1} that no
    ``(2 radius + 1)``-px square of glare covers (the mask minus its morphological opening):
    rays, streaks, thin rims. The squares may reach beyond the frame (its outside counts
    as glare), so a thick region that the frame cuts is not thin at the edge. Same shape
    and dtype, in {0, 1}."""
    import torch.nn.functional as F

    k = 2 * radius + 1
    eroded = -F.max_pool2d(-target, k, stride=1, padding=radius)
    opened = F.max_pool2d(eroded, k, stride=1, padding=radius)
    return target * (1 - opened)


def edge_parts(target: Any, radius: int = EDGE_RADIUS) -> Any:
    """The pixels of ``target`` ``(B, 1, H, W)`` in {0, 1} within ``radius`` px (chessboard
    distance) of the mask's edge, on either side: the morphological gradient, dilation minus
    erosion by a ``(2 radius + 1)``-px square. The frame's border is no edge (the squares
    see only pixels inside the frame). Same shape and dtype, in {0, 1}; all 0 for a crop
    that is all glare or all background."""
    import torch.nn.functional as F

    k = 2 * radius + 1
    dilated = F.max_pool2d(target, k, stride=1, padding=radius)
    eroded = -F.max_pool2d(-target, k, stride=1, padding=radius)
    return dilated - eroded


def weighted_bce(
    logits: Any,
    target: Any,
    pos_weight: float,
    thin_weight: float = 0.0,
    edge_weight: float = 0.0,
    known: Any = None,
) -> Any:
    """Mean per-pixel binary cross-entropy, glare pixels weighted by ``pos_weight``, the
    glare pixels of thin structures (:func:`thin_parts`) ``1 + thin_weight`` times more, and
    the pixels at the mask's edge (:func:`edge_parts`) ``1 + edge_weight`` times more (the
    two factors multiply where both apply). ``known`` ``(B, 1, H, W)`` in {0, 1}, when
    given, leaves out the pixels where it is 0 (they count as 0 in the mean)."""
    import torch
    import torch.nn.functional as F

    pw = torch.tensor(pos_weight, dtype=logits.dtype)
    weight = None
    if thin_weight != 0:
        weight = 1 + thin_weight * thin_parts(target)
    if edge_weight != 0:
        edge = 1 + edge_weight * edge_parts(target)
        weight = edge if weight is None else weight * edge
    if known is not None:
        weight = known if weight is None else weight * known
    return F.binary_cross_entropy_with_logits(logits, target, weight=weight, pos_weight=pw)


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


def soft_bce(logits: Any, soft: Any) -> Any:
    """Mean per-pixel binary cross-entropy of ``logits`` ``(B, 1, H, W)`` against soft
    targets ``soft`` of the same shape in [0, 1] (a teacher's probabilities); >= 0, and at
    its minimum (the targets' own entropy) where ``sigmoid(logits) == soft``."""
    import torch.nn.functional as F

    return F.binary_cross_entropy_with_logits(logits, soft)


def box_peak_loss(logits: Any, box_ids: Any, share: float) -> Any:
    """The box term: mean over the boxes of a batch of ``softplus(-m)``, ``m`` the mean of
    the top ``ceil(share * n)`` logits among a box's ``n`` visible pixels.

    ``logits`` ``(B, 1, H, W)``; ``box_ids`` ``(B, H, W)`` int64, 0 outside every box and
    ``k`` inside the ``k``-th box of that crop; ``share`` in (0, 1]. Boxes with fewer than
    :data:`BOX_MIN_PIXELS` visible pixels are skipped. ``-> ()`` >= 0, smaller the more of
    each box is glare; 0 (keeping the graph) without boxes.
    """
    import math

    import torch
    import torch.nn.functional as F

    terms = []
    for b in range(logits.shape[0]):
        ids = box_ids[b]
        for k in torch.unique(ids).tolist():
            if k == 0:
                continue
            inside = logits[b, 0][ids == k]
            n = int(inside.numel())
            if n < BOX_MIN_PIXELS:
                continue
            top = torch.topk(inside, max(1, math.ceil(share * n))).values
            terms.append(F.softplus(-top.mean()))
    if not terms:
        return logits.sum() * 0.0
    return torch.stack(terms).mean()


def overlap_loss(logits: Any, target: Any, loss: str) -> Any:
    """The overlap term of ``loss`` (a key of :data:`LOSSES`): soft Dice, the Lovasz hinge,
    or 0 for the plain cross-entropy."""
    terms = LOSSES[loss]
    if "dice" in terms:
        return dice_loss(logits, target)
    if "lovasz" in terms:
        return lovasz_hinge(logits, target)
    return logits.sum() * 0.0


def training_loss(
    logits: Any,
    target: Any,
    loss: str,
    pos_weight: float,
    overlap_weight: float,
    thin_weight: float = 0.0,
    edge_weight: float = 0.0,
) -> Any:
    """The loss ``loss`` (a key of :data:`LOSSES`): weighted cross-entropy (thin structures
    weighted by ``thin_weight`` more, the mask's edge by ``edge_weight`` more) plus, for the
    combined losses, ``overlap_weight`` times the Dice or Lovasz term."""
    terms = LOSSES[loss]
    value = weighted_bce(logits, target, pos_weight, thin_weight, edge_weight)
    if "dice" in terms:
        value = value + overlap_weight * dice_loss(logits, target)
    if "lovasz" in terms:
        value = value + overlap_weight * lovasz_hinge(logits, target)
    return value
