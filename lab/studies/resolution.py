"""How much F1 does the network scale cost, and how much does a pixel of extent cost?

The networks see each image with its long side at ``input_size`` pixels, learn the mask
brought to that scale (``glaredet.training.prepare``: area-averaged, then > 0.5), and their
map is brought back to the photo bilinearly (``glaredet.decision.upsample``) and cut. This
study feeds that path with the mask itself instead of a network's map: the F1 of a
network that reproduced its training target exactly, per input size — the ceiling that
the scale alone sets. At one size it also grows and shrinks that target by 1-3 px at
network scale (a 3x3 cross per pixel) before the upsampling: how much per-image F1 an
error of extent of that many network pixels costs, which is what the masks'
conventions (a light's core alone, or its bloom too) and the networks' blur amount to.

Needs only the dataset (no models). Run: ``python -m lab.studies.resolution``
(about a minute). Writes ``results/study_resolution.json``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from glaredet.dataset import find_samples, load_sample
from glaredet.decision import upsample
from glaredet.io import write_json
from glaredet.metrics import counts, scores
from glaredet.preprocess import scaled_size
from glaredet.training import network_mask

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"

SIZES = (128, 160, 192, 256, 320, 512)
EXTENT_SIZE = 256
EXTENT_STEPS = (-3, -2, -1, 1, 2, 3)


def network_target(mask: np.ndarray, long_side: int) -> np.ndarray:
    """``mask (H, W) bool`` at network scale as training sees it
    (:func:`glaredet.training.network_mask`): ``(h, w) bool``."""
    return network_mask(mask, scaled_size(mask.shape[1], mask.shape[0], long_side))


def changed_extent(small: np.ndarray, step: int) -> np.ndarray:
    """``small (h, w) bool`` grown (``step`` > 0) or shrunk (< 0) by ``|step|`` pixels."""
    if step == 0:
        return small
    kernel = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    op = cv2.dilate if step > 0 else cv2.erode
    return np.asarray(op(small.astype(np.uint8), kernel, iterations=abs(step)) > 0)


def back_to_photo_f1(small: np.ndarray, mask: np.ndarray) -> float:
    """F1 against ``mask (H, W) bool`` of ``small`` upsampled as a map and cut at 0.5."""
    up = upsample(small.astype(np.float32), (mask.shape[1], mask.shape[0])) >= 0.5
    return float(scores(counts(up, mask))["f1"])


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA), help="the released dataset")
    ap.add_argument("--out", default=str(ROOT / "results" / "study_resolution.json"))
    args = ap.parse_args(argv)

    samples = [s for s in find_samples(args.data) if s.complete]
    by_size: dict[int, list[float]] = {s: [] for s in SIZES}
    by_step: dict[int, list[float]] = {k: [] for k in EXTENT_STEPS}
    shares: list[float] = []
    for s in tqdm(samples, desc="masks", unit="img"):
        mask = load_sample(s)[1]
        shares.append(float(mask.mean()))
        for size in SIZES:
            by_size[size].append(back_to_photo_f1(network_target(mask, size), mask))
        base = network_target(mask, EXTENT_SIZE)
        for k in EXTENT_STEPS:
            by_step[k].append(back_to_photo_f1(changed_extent(base, k), mask))

    small_glare = np.asarray(shares) < 0.01

    def row(v: list[float]) -> dict[str, float]:
        a = np.asarray(v)
        return {
            "mean_f1": round(float(a.mean()), 4),
            "min_f1": round(float(a.min()), 4),
            "mean_f1_glare_under_1pct": round(float(a[small_glare].mean()), 4),
        }

    res = {
        "images": len(samples),
        "images_glare_under_1pct": int(small_glare.sum()),
        "by_input_size": {str(k): row(v) for k, v in by_size.items()},
        "extent_at": EXTENT_SIZE,
        "by_extent_change_px": {f"{k:+d}": row(v) for k, v in by_step.items()},
    }
    write_json(Path(args.out), res)
    print(json.dumps(res, indent=1))
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main()
