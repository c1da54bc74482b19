"""Training data at network scale: prepared samples, splits and shares of the images."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from glaredet.dataset import Sample, load_sample_and_style
from glaredet.errors import ModelFileError
from glaredet.modelio import read_model_files
from glaredet.preprocess import resize_long_side

__all__ = [
    "Prepared",
    "held_out_ids",
    "network_mask",
    "prepare",
    "share_of_ids",
    "split_grouped",
    "split_ids",
    "taught",
]


@dataclass
class Prepared:
    """A sample at network scale: ``image (h, w, 3) uint8`` and ``mask (h, w) bool``;
    ``white_share`` in [0, 1] is its mask file's :func:`glaredet.dataset.mask_white_share`
    (which :attr:`TrainConfig.drop_red_masks` reads).

    ``kind`` says what the labels are: ``"mask"`` (a drawn mask), ``"clear"`` (a frame
    without glare: the mask is all False), ``"taught"`` (labels set aside: only the
    teachers' maps teach it, :attr:`TrainConfig.teacher_only`, :func:`taught`) or
    ``"boxes"`` (glare boxes, no mask): then
    ``boxes (h, w) uint8`` numbers the boxes' pixels 1, 2, ... (0 outside every box; a
    smaller box drawn over a larger one), ``ignore (h, w) bool`` is where the boxes grown by
    their margin reach (left out of the per-pixel loss), and ``mask`` is all False.
    ``group``: the frames that must stay on one side of a split (versions of one original,
    frames of one clip; :mod:`glaredet.sources.groups`); empty: the sample alone.
    """

    id: str
    image: np.ndarray
    mask: np.ndarray
    white_share: float = 1.0
    kind: str = "mask"
    boxes: np.ndarray | None = None
    ignore: np.ndarray | None = None
    group: str = ""

    @property
    def labelled_glare(self) -> np.ndarray:
        """``(h, w) bool``: where the labels say or may say glare (the mask, the grown
        boxes): what a glare-free crop or a painted look-alike must keep away from."""
        return self.mask if self.ignore is None else self.mask | self.ignore


def taught(samples: Sequence[Prepared]) -> list[Prepared]:
    """``samples`` with every frame that has no drawn mask (boxes, clear) turned into a
    ``"taught"`` one: its boxes and their surround dropped, its mask all False and
    unused (:attr:`TrainConfig.teacher_only`); the masked frames as they are."""
    return [
        s if s.kind == "mask" else replace(s, kind="taught", boxes=None, ignore=None)
        for s in samples
    ]


def network_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``mask (H, W) bool`` brought to network scale ``size`` = ``(w, h)`` as training
    learns it: area-averaged, then > 0.5. ``-> (h, w) bool``."""
    m = cv2.resize(mask.astype(np.float32), tuple(size), interpolation=cv2.INTER_AREA)
    return np.asarray(m > 0.5)


def prepare(samples: Sequence[Sample], long_side: int, progress: bool = True) -> list[Prepared]:
    """Load complete samples and bring them to network scale (:func:`network_mask`), with
    the share of each mask's glare drawn white."""
    from tqdm import tqdm

    out = []
    for s in tqdm(samples, desc="loading", unit="img", disable=not progress, leave=False):
        image, mask, share = load_sample_and_style(s)
        small = resize_long_side(image, long_side)
        small_mask = network_mask(mask, (small.shape[1], small.shape[0]))
        out.append(Prepared(s.id, small, small_mask, share))
    return out


def share_of_ids(ids: Sequence[str], share: float, seed: int) -> list[str]:
    """The seeded ``share`` of ``ids`` that :attr:`TrainConfig.train_share` keeps, sorted.

    ``round(len(ids) * share)`` ids, at least 2 (training needs two images) and at most all
    of them: the first of one permutation of the sorted ids, seeded by ``seed`` alone, so
    that a smaller share's ids are always among a larger share's.
    """
    order = sorted(ids)
    n = min(len(order), max(2, round(len(order) * share)))
    perm = np.random.default_rng([seed, 11]).permutation(len(order))
    return sorted(order[i] for i in perm[:n])


def split_ids(ids: Sequence[str], fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """``(training ids, validation ids)``: a seeded ``fraction`` of ``ids`` held out (at
    least one and never all of them when ``fraction`` > 0), both sorted."""
    order = sorted(ids)
    n_val = round(len(order) * fraction) if fraction > 0 else 0
    if fraction > 0 and len(order) > 1:
        n_val = min(max(1, n_val), len(order) - 1)
    perm = np.random.default_rng([seed, 7]).permutation(len(order))
    val = sorted(order[i] for i in perm[:n_val])
    return [i for i in order if i not in set(val)], val


def split_grouped(
    data: Sequence[Prepared], fraction: float, seed: int
) -> tuple[list[str], list[str]]:
    """``(training ids, validation ids)`` of samples from several sources: for each kind of
    label (mask, boxes, clear) a seeded ``fraction`` of its groups held out whole
    (:func:`split_ids` over the group names), so no group is on both sides. A kind whose
    frames are all one group (a user's one folder of glare-free frames) holds out as many
    frames as one block, the last by id (consecutive frames meet only at its edge).
    Sorted."""
    held: set[str] = set()
    for kind in sorted({d.kind for d in data}):
        members = [d for d in data if d.kind == kind]
        groups = sorted({d.group or d.id for d in members})
        if len(groups) == 1 and len(members) > 1:  # one folder, one clip: a block at its end
            ids = sorted(d.id for d in members)
            _, val = split_ids(ids, fraction, seed)
            held |= set(ids[len(ids) - len(val) :])
            continue
        _, val_groups = split_ids(groups, fraction, seed)
        chosen = set(val_groups)
        held |= {d.id for d in members if (d.group or d.id) in chosen}
    ids = sorted(d.id for d in data)
    return [i for i in ids if i not in held], sorted(held)


def held_out_ids(model_dir: str | os.PathLike[str]) -> list[str]:
    """The validation images a trained model held out (``val_ids`` of its config.json)."""
    files = read_model_files(model_dir)
    ids = files.training.get("val_ids")
    if not ids:
        raise ModelFileError(
            model_dir,
            "its config.json records no held-out validation images (val_ids); "
            "give a model trained by glaredet train",
        )
    return [str(i) for i in ids]
