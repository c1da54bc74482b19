"""The crop augmentation of a training batch: zoom, flip, photometric changes, glare-free
crops, pasted glare, painted look-alikes and over-exposure (what each recipe field asks)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import cv2
import numpy as np

from glaredet.copypaste import paste_glare
from glaredet.decision import washed_out_map
from glaredet.errors import GlareDetError
from glaredet.model import ModelConfig
from glaredet.preprocess import network_input
from glaredet.synthetic import overexposed, veiling_glare
from glaredet.training.config import HARD_NEGATIVE_LEVEL, OVEREXPOSE_GAIN, TrainConfig
from glaredet.training.data import Prepared

__all__ = ["Batch", "augmenter", "make_batch", "negative_crop", "with_lookalike"]


def augmenter(train: TrainConfig) -> Any:
    """The crop augmentation of ``train``: a random zoom in ``scale_min..scale_max`` with a
    small rotation, a flip, padding and a ``crop`` x ``crop`` window, then photometric
    changes (``color_jitter`` times the base ranges) and noise and compression."""
    import albumentations as A

    j = train.color_jitter
    photometric = []
    if j > 0:
        photometric = [
            A.ColorJitter(
                brightness=0.15 * j, contrast=0.15 * j, saturation=0.2 * j, hue=0.02 * j, p=0.6
            ),
            A.RandomGamma(gamma_limit=(100 - 15 * j, 100 + 15 * j), p=0.3),
        ]
    return A.Compose(
        [
            A.Affine(
                scale=(train.scale_min, train.scale_max),
                rotate=(-10, 10),
                border_mode=cv2.BORDER_REFLECT_101,
                p=0.7,
            ),
            A.HorizontalFlip(p=0.5),
            A.PadIfNeeded(train.crop, train.crop, border_mode=cv2.BORDER_REFLECT_101),
            A.RandomCrop(train.crop, train.crop),
            *photometric,
            A.GaussNoise(std_range=(0.01, 0.04), p=0.3),
            A.ImageCompression(quality_range=(50, 95), p=0.3),
        ],
        seed=0,
    )


def _near_glare(mask: np.ndarray) -> np.ndarray:
    """``(h, w) bool`` glare mask grown by 4 px: where a glare-free crop or a painted
    look-alike must not reach."""
    return np.asarray(cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0)


def negative_crop(
    s: Prepared, crop: int, rng: np.random.Generator, hard: bool = False
) -> tuple[np.ndarray, np.ndarray] | None:
    """A glare-free window of ``s`` (no glare pixel within 4 px), zoomed to ``crop x crop``.

    The window side is 35-100% of ``crop`` (so bright sky, clouds or walls are also seen
    enlarged, as in a close-up frame); None if no such window is found in a few tries.
    ``hard``: of the glare-free windows among the tries, the one with the most washed-out
    pixels (min(R, G, B) >= ``HARD_NEGATIVE_LEVEL``), the look-alikes a detector must learn
    to refuse.
    """
    h, w = s.mask.shape
    side = int(min(h, w, crop) * rng.uniform(0.35, 1.0))
    if side < 16:
        return None
    grown = _near_glare(s.labelled_glare)
    best, best_white = None, -1
    for _ in range(10):
        y = int(rng.integers(0, h - side + 1))
        x = int(rng.integers(0, w - side + 1))
        if grown[y : y + side, x : x + side].any():
            continue
        win = s.image[y : y + side, x : x + side]
        if not hard:
            best = win
            break
        white = int(np.count_nonzero(washed_out_map(win, "min") >= HARD_NEGATIVE_LEVEL))
        if white > best_white:
            best, best_white = win, white
    if best is None:
        return None
    zoomed = cv2.resize(best, (crop, crop), interpolation=cv2.INTER_LINEAR)
    return zoomed, np.zeros((crop, crop), bool)


def with_lookalike(image: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``image (h, w, 3) uint8`` with one clipped white shape painted where ``mask (h, w)
    bool`` (the glare) is not, within 4 px: a blob of overlapping ellipses (a clipped
    cloud), a plane from the bottom edge (a snow field, a white floor) or a
    rectangle (a panel, a wall); edges softened by a blur of 0.5-3 px."""
    h, w = mask.shape
    shape = np.zeros((h, w), np.uint8)
    kind = int(rng.integers(0, 3))
    if kind == 0:
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        for _ in range(int(rng.integers(3, 8))):
            c = (int(cx + rng.normal(0, w * 0.12)), int(cy + rng.normal(0, h * 0.06)))
            ax = (
                max(1, int(rng.uniform(0.08, 0.25) * w)),
                max(1, int(rng.uniform(0.05, 0.15) * h)),
            )
            cv2.ellipse(shape, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    elif kind == 1:
        top = rng.uniform(0.4, 0.85) * h
        xs = np.linspace(0, w, 6)
        ys = top + rng.normal(0, h * 0.04, xs.size)
        poly = np.array([*zip(xs, ys, strict=True), (w, h), (0, h)], np.int32)
        cv2.fillPoly(shape, [poly], 1)
    else:
        x0, y0 = rng.uniform(0, 0.8) * w, rng.uniform(0, 0.8) * h
        x1, y1 = x0 + rng.uniform(0.1, 0.5) * w, y0 + rng.uniform(0.05, 0.3) * h
        cv2.rectangle(shape, (int(x0), int(y0)), (int(x1), int(y1)), 1, -1)
    grown = _near_glare(mask)
    sigma = float(rng.uniform(0.5, 3.0))
    alpha = np.asarray(cv2.GaussianBlur(shape.astype(np.float32), (0, 0), sigma), np.float32)
    alpha[grown] = 0.0
    level = float(rng.uniform(250, 255))
    out = image.astype(np.float32) * (1 - alpha[..., None]) + level * alpha[..., None]
    return np.asarray(np.clip(out, 0, 255).round(), np.uint8)


class Batch(NamedTuple):
    """One training batch: inputs ``x (B, C, crop, crop) float32``, masks ``y (B, 1, crop,
    crop) float32`` in {0, 1}; ``soft`` (same shape, in [0, 1]) the distillation targets or
    None; and, when a crop of the batch comes from a box frame, ``known (B, 1, crop, crop)
    float32`` in {0, 1} (0 where a box's surround is left out of the per-pixel loss),
    ``box_ids (B, crop, crop) int64`` (0 outside every box, ``k`` in the crop's ``k``-th)
    and ``dense (B,) bool`` (the crops with a full mask), else None."""

    x: np.ndarray
    y: np.ndarray
    soft: np.ndarray | None = None
    known: np.ndarray | None = None
    box_ids: np.ndarray | None = None
    dense: np.ndarray | None = None


def _crop_of(
    s: Prepared,
    train: TrainConfig,
    aug: Any,
    rng: np.random.Generator,
    soft: Mapping[str, np.ndarray] | None,
) -> tuple[dict[str, Any], bool, bool]:
    """``(augmented crop, own, boxed)``: the crop of ``s`` (a glare-free window of it
    ``negative_crops`` of the time), whether it is the image as the teachers saw it, and
    whether it carries ``s``'s boxes. ``out["masks"]``: the box ids and the ignored
    surround of a boxed crop, then the teachers' map of a crop of the image itself."""
    image, mask = s.image, s.mask
    own = True
    if s.kind != "taught" and rng.random() < train.negative_crops:
        hard = train.hard_negatives > 0 and rng.random() < train.hard_negatives
        neg = negative_crop(s, train.crop, rng, hard)
        if neg is not None:
            image, mask = neg
            own = False
    extra: list[np.ndarray] = []
    if own and s.boxes is not None and s.ignore is not None:
        extra += [s.boxes, s.ignore.astype(np.uint8)]
    boxed = bool(extra)
    if soft is not None and own:
        extra.append(soft[s.id])
    if extra:
        return aug(image=image, mask=mask.astype(np.uint8), masks=extra), own, boxed
    return aug(image=image, mask=mask.astype(np.uint8)), own, boxed


def _add_taught(
    s: Prepared,
    model: ModelConfig,
    train: TrainConfig,
    aug: Any,
    rng: np.random.Generator,
    soft: Mapping[str, np.ndarray] | None,
    lists: tuple[list[Any], ...],
) -> None:
    """Append the crop of a ``"taught"`` frame (:attr:`TrainConfig.teacher_only`) to the
    batch's lists: the frame as the teachers saw it, their map as its only target (no
    known pixel, no box, no overlap term)."""
    if soft is None:
        raise GlareDetError(
            f"{s.id}: a frame taught by the teachers alone needs their maps (distillation)"
        )
    xs, ys, qs, known, ids, dense = lists
    out, _, _ = _crop_of(s, train, aug, rng, soft)
    crop = out["mask"].shape
    xs.append(network_input(out["image"], model, resize=False))
    ys.append(np.zeros((1, *crop), np.float32))
    qs.append(np.asarray(out["masks"][-1], np.float32)[None])
    ids.append(np.zeros(crop, np.int64))
    known.append(np.zeros((1, *crop), bool))
    dense.append(False)


def make_batch(
    items: Sequence[Prepared],
    model: ModelConfig,
    train: TrainConfig,
    aug: Any,
    rng: np.random.Generator,
    soft: Mapping[str, np.ndarray] | None = None,
) -> Batch:
    """The crops of ``items`` as one :class:`Batch`. With ``soft`` (the teachers' maps by
    image id, :mod:`glaredet.distill`) its soft targets are the teachers' map warped and
    cropped with the mask, or the mask itself on glare-free, pasted, painted, brightened and
    veiled crops (the teachers saw none of those). A box frame's crop always takes the
    teachers' map (its mask says nothing inside the boxes; painted shapes and brightening
    leave what is glare as it was). Box frames' crops carry their boxes; glare is pasted
    only from mask frames, onto crops of mask and clear frames. A ``"taught"`` frame's crop
    (:func:`_add_taught`) is the frame itself with the teachers' map as its only target."""
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    qs: list[np.ndarray] = []
    known: list[np.ndarray] = []
    ids: list[np.ndarray] = []
    dense: list[bool] = []
    for i, s in enumerate(items):
        if s.kind == "taught":
            _add_taught(s, model, train, aug, rng, soft, (xs, ys, qs, known, ids, dense))
            continue
        out, own, boxed = _crop_of(s, train, aug, rng, soft)
        box_ids = out["masks"][0].astype(np.int64) if boxed else None
        near = out["mask"] > 0 if box_ids is None else (out["masks"][1] > 0)
        if own and not boxed and train.paste_glare > 0 and rng.random() < train.paste_glare:
            others = [d for j, d in enumerate(items) if j != i and d.kind == "mask"] or [s]
            donor = others[int(rng.integers(len(others)))]
            pasted, pmask = paste_glare(out["image"], out["mask"] > 0, donor.image, donor.mask, rng)
            out["image"], out["mask"] = pasted, pmask.astype(np.uint8)
            own = False
        clear = not boxed and not out["mask"].any()
        if clear and train.veiling > 0 and rng.random() < train.veiling:
            out["image"], veil = veiling_glare(out["image"], rng)
            out["mask"] = veil.astype(np.uint8)
            own = False
        if train.lookalikes > 0 and rng.random() < train.lookalikes:
            out["image"] = with_lookalike(out["image"], near | (out["mask"] > 0), rng)
            own = False
        if train.overexpose > 0 and rng.random() < train.overexpose:
            out["image"] = overexposed(out["image"], float(rng.uniform(*OVEREXPOSE_GAIN)))
            own = False
        xs.append(network_input(out["image"], model, resize=False))
        ys.append(out["mask"][None].astype(np.float32))
        if soft is not None:
            q = out["masks"][-1] if own or boxed else out["mask"]
            qs.append(np.asarray(q, np.float32)[None])
        crop = out["mask"].shape
        ids.append(box_ids if box_ids is not None else np.zeros(crop, np.int64))
        known.append((~(out["masks"][1] > 0) if boxed else np.ones(crop, bool))[None])
        dense.append(not boxed)
    q_all = np.stack(qs) if soft is not None else None
    if all(dense):
        return Batch(np.stack(xs), np.stack(ys), q_all)
    return Batch(
        np.stack(xs),
        np.stack(ys),
        q_all,
        np.stack(known).astype(np.float32),
        np.stack(ids),
        np.asarray(dense, bool),
    )
