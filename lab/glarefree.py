"""Glare-free checks: crops without glare from real images, and the false-alarm rate.

A sensor-check unit must stay quiet when there is no glare: a bright sky, sunlit asphalt
or a white car is not glare. The released dataset has no glare-free image, so glare-free
samples are cut from its images (crops with no glare pixel and a margin around them) and
made synthetically (:mod:`glaredet.synthetic`).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Iterator

import cv2
import numpy as np

from glaredet.detector import GlareDetector

__all__ = ["false_alarm_rate", "glare_free_crops", "held_out_crops", "held_out_pairs"]


def glare_free_crops(
    image: np.ndarray,
    mask: np.ndarray,
    fraction: float = 0.35,
    margin: float = 0.04,
    max_crops: int = 2,
    min_side: int = 48,
) -> Iterator[np.ndarray]:
    """Up to ``max_crops`` crops of ``image`` that hold no glare pixel of ``mask`` within a
    margin of ``margin * max(H, W)`` pixels; crop side ``fraction`` of the image's sides.

    ``image (H, W, 3) uint8``, ``mask (H, W) bool`` -> crops ``(h, w, 3) uint8``, found on a
    regular grid of positions (deterministic).
    """
    h, w = mask.shape
    ch, cw = max(1, int(h * fraction)), max(1, int(w * fraction))
    if min(ch, cw) < min_side:
        return
    r = max(1, int(margin * max(h, w)))
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0
    integral = cv2.integral(grown.astype(np.uint8))
    found = 0
    for y in np.linspace(0, h - ch, 6).astype(int):
        for x in np.linspace(0, w - cw, 6).astype(int):
            s = (
                integral[y + ch, x + cw]
                - integral[y, x + cw]
                - integral[y + ch, x]
                + integral[y, x]
            )
            if s == 0:
                yield image[y : y + ch, x : x + cw]
                found += 1
                grown[max(0, y - ch) : y + 2 * ch, max(0, x - cw) : x + 2 * cw] = True
                integral = cv2.integral(grown.astype(np.uint8))
                if found >= max_crops:
                    return


def false_alarm_rate(
    detector: GlareDetector, images: Iterable[np.ndarray]
) -> tuple[float, int, int]:
    """Share of glare-free images for which ``has_glare`` is True: ``(rate, alarms, n)``."""
    alarms = n = 0
    for img in images:
        n += 1
        alarms += int(detector.detect(img, with_regions=False).has_glare)
    return (alarms / n if n else 0.0), alarms, n


def held_out_pairs(
    data_dir: str | os.PathLike[str], ids: Iterable[str]
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(image (H, W, 3) uint8, mask (H, W) bool)`` of the complete dataset samples ``ids``,
    e.g. the ``val_ids`` a model held out from training (``detector.info["val_ids"]``)."""
    from glaredet.dataset import find_samples, load_sample

    wanted = set(ids)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the dataset's known quirks (a mis-sized mask)
        return [load_sample(s) for s in find_samples(data_dir) if s.id in wanted and s.complete]


def held_out_crops(data_dir: str | os.PathLike[str], ids: Iterable[str]) -> list[np.ndarray]:
    """The glare-free crops (:func:`glare_free_crops`) of the dataset images ``ids`` (see
    :func:`held_out_pairs`)."""
    return [
        c for image, mask in held_out_pairs(data_dir, ids) for c in glare_free_crops(image, mask)
    ]
