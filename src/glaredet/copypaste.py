"""Copy-paste augmentation for glare: one glare region of a donor image, lit onto a
training crop.

The release holds 199 photos, so each training image shows its glare over one background
only. Pasting a donor's glare region onto other crops shows the network the same kind of
light over other scenes (sky, road, walls, glare-free windows), and more glare of every
size per crop. Glare adds light, so the paste is a *screen* blend, ``out = 1 - (1 - B)(1 -
alpha A)`` (values in [0, 1]): it never darkens the recipient, a clipped donor pixel stays
clipped, and a dark donor pixel leaves the recipient as it was. ``alpha`` is the donor's
mask softened at its edge, so the donor's own bloom, where it drew one, comes along
partly; the recipient's mask becomes the union of its own and the pasted mask.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["PASTE_SCALE", "paste_glare", "screen_blend"]

# range of the factor a donor region is scaled by before the paste (after it is made to fit
# into 60% of the crop)
PASTE_SCALE = (0.5, 1.3)
# the largest share of the crop's side that a pasted region may span
_MAX_SPAN = 0.6


def screen_blend(base: np.ndarray, light: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """``base (h, w, 3) uint8`` lit by ``light (h, w, 3) uint8`` with weight ``alpha (h, w)``
    in [0, 1]: ``255 - (255 - base) * (1 - alpha * light / 255)``, rounded, ``uint8``.
    Never below ``base``; equal to it where ``alpha`` or ``light`` is 0, and at least
    ``light`` where ``alpha`` is 1."""
    b = base.astype(np.float32)
    a = alpha.astype(np.float32)[..., None] * (light.astype(np.float32) / 255.0)
    out = 255.0 - (255.0 - b) * (1.0 - a)
    return np.asarray(np.clip(out, 0, 255).round(), np.uint8)


def _donor_region(
    image: np.ndarray, mask: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray] | None:
    """One glare region of the donor, cut with a margin of a quarter of its size (at least
    3 px) on each side: ``(patch (h, w, 3) uint8, patch_mask (h, w) bool)``, the mask being
    all of the donor's glare within the cut; None if the donor has no glare."""
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n < 2:
        return None
    k = int(rng.integers(1, n))
    x, y, w, h = (int(v) for v in stats[k, :4])
    mx, my = max(3, w // 4), max(3, h // 4)
    y0, y1 = max(0, y - my), min(mask.shape[0], y + h + my)
    x0, x1 = max(0, x - mx), min(mask.shape[1], x + w + mx)
    return image[y0:y1, x0:x1], mask[y0:y1, x0:x1]


def paste_glare(
    image: np.ndarray,
    mask: np.ndarray,
    donor_image: np.ndarray,
    donor_mask: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """``image (h, w, 3) uint8`` and its glare ``mask (h, w) bool`` with one glare region
    of ``donor_image (H, W, 3) uint8`` / ``donor_mask (H, W) bool`` pasted at a random
    place: the region scaled to fit within 60% of the crop's shorter side, then by a factor
    drawn from :data:`PASTE_SCALE`, mirrored at random, screen-blended
    (:func:`screen_blend`) with its mask softened by a blur of 1-3 px as weight. Returns a
    new image and the union of ``mask`` and the pasted glare. Unchanged (copies) if the
    donor has no glare or the region would shrink below 2 px."""
    region = _donor_region(donor_image, donor_mask, rng)
    if region is None:
        return image.copy(), mask.copy()
    patch, pmask = region
    h, w = mask.shape
    ph, pw = pmask.shape
    fit = min(1.0, _MAX_SPAN * min(h, w) / max(ph, pw))
    scale = fit * float(rng.uniform(*PASTE_SCALE))
    nh, nw = round(ph * scale), round(pw * scale)
    flip = bool(rng.random() < 0.5)
    if min(nh, nw) < 2 or nh > h or nw > w:
        return image.copy(), mask.copy()
    patch = cv2.resize(patch, (nw, nh), interpolation=cv2.INTER_AREA)
    soft = cv2.resize(pmask.astype(np.float32), (nw, nh), interpolation=cv2.INTER_AREA)
    if flip:
        patch, soft = patch[:, ::-1], soft[:, ::-1]
    hard = soft > 0.5
    sigma = float(rng.uniform(1.0, 3.0))
    alpha = np.maximum(cv2.GaussianBlur(np.ascontiguousarray(soft), (0, 0), sigma), soft)
    y = int(rng.integers(0, h - nh + 1))
    x = int(rng.integers(0, w - nw + 1))
    out_image, out_mask = image.copy(), mask.copy()
    out_image[y : y + nh, x : x + nw] = screen_blend(
        image[y : y + nh, x : x + nw], np.ascontiguousarray(patch), alpha
    )
    out_mask[y : y + nh, x : x + nw] |= hard
    return out_image, out_mask
