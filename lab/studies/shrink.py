"""Can a large frame be shrunk to network scale in two steps without changing the masks?

``glaredet.preprocess.resize_long_side`` shrinks with cv2's ``INTER_AREA`` in one step; at
a non-integer ratio (1920x1080 to 256x144: 7.5) cv2 takes its slow general path. A
candidate: halve the frame first with ``INTER_AREA`` (an exact 2x2 mean, cv2's fast
integer path) while both sides are even and at least 3x the shrink is left, then shrink
the rest in one step. The result differs from the one-step shrink only at the block edges
and by the rounding of the halves.

This study runs a model both ways on the release's images (both sides of each: the same
model, the same decision) and reports, over the images that the candidate changes, the
masks' IoU, the frames whose ``has_glare`` differs, the per-image pixel F1 of each way
against the release's masks, and the time of each shrink on every image and on a
1920x1080 frame (interleaved, as ratios; one run on a shared host).

Run: ``python -m lab.studies.shrink --model default`` (about two minutes). Writes
``results/study_shrink.json``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

import glaredet.detector as detector_module
from glaredet.cli.common import model_location
from glaredet.dataset import find_samples, load_sample
from glaredet.detector import GlareDetector
from glaredet.io import write_json
from glaredet.metrics import counts, scores
from glaredet.preprocess import resize_long_side, scaled_size

ROOT = Path(__file__).resolve().parents[2]


def two_step(image: np.ndarray, long_side: int) -> np.ndarray:
    """``(H, W, 3) uint8 -> (h, w, 3) uint8`` with ``max(h, w) == long_side``: exact 2x
    area halvings while both sides are even and at least 3x the shrink is left after one,
    then :func:`resize_long_side` (the same size as it gives)."""
    h, w = image.shape[:2]
    while h % 2 == 0 and w % 2 == 0 and max(h, w) / 2 >= 3 * long_side:
        image = cv2.resize(image, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        h, w = image.shape[:2]
    return resize_long_side(image, long_side)


def _f1(mask: np.ndarray, truth: np.ndarray) -> float:
    return float(scores(counts(mask, truth))["f1"])


def _timed(fn: Any, image: np.ndarray, size: int, rounds: int) -> float:
    t0 = time.perf_counter()
    for _ in range(rounds):
        fn(image, size)
    return (time.perf_counter() - t0) / rounds


def compare(det: GlareDetector, data: Path) -> dict[str, Any]:
    """Both shrinks on every complete image of ``data``: the changed images' numbers."""
    size = det.config.input_size
    rows = []
    for s in tqdm(find_samples(data), desc="images", unit="image"):
        if not s.complete:
            continue
        image, truth = load_sample(s)
        h, w = image.shape[:2]
        two_small, one_small = two_step(image, size), resize_long_side(image, size)
        if two_small.shape != one_small.shape:
            raise AssertionError(f"{s.id}: the shrinks give different sizes")
        if np.array_equal(two_small, one_small):
            continue
        one = det.detect(image, with_regions=False)
        detector_module.resize_long_side = two_step
        try:
            two = det.detect(image, with_regions=False)
        finally:
            detector_module.resize_long_side = resize_long_side
        union = (one.mask | two.mask).sum()
        rows.append(
            {
                "id": s.id,
                "size": [w, h],
                "iou": float((one.mask & two.mask).sum() / union) if union else 1.0,
                "has_glare_same": bool(one.has_glare == two.has_glare),
                "f1_one_step": _f1(one.mask, truth),
                "f1_two_step": _f1(two.mask, truth),
                "seconds_one_step": _timed(resize_long_side, image, size, 3),
                "seconds_two_step": _timed(two_step, image, size, 3),
            }
        )
    return {"images": rows, **_summary(rows)}


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    if not rows:
        return {"changed": 0}
    iou = np.array([r["iou"] for r in rows])
    d = np.array([r["f1_two_step"] - r["f1_one_step"] for r in rows])
    t1 = sum(r["seconds_one_step"] for r in rows)
    t2 = sum(r["seconds_two_step"] for r in rows)
    return {
        "changed": len(rows),
        "iou_mean": float(iou.mean()),
        "iou_min": float(iou.min()),
        "has_glare_differs": sum(not r["has_glare_same"] for r in rows),
        "f1_one_step": float(np.mean([r["f1_one_step"] for r in rows])),
        "f1_two_step": float(np.mean([r["f1_two_step"] for r in rows])),
        "f1_difference": float(d.mean()),
        "f1_difference_se": float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0,
        "shrink_time_ratio": t1 / t2,
    }


def frame_timing(size: int, frame: tuple[int, int], rounds: int = 20) -> dict[str, Any]:
    """The two shrinks of a smooth random ``frame`` (width, height), interleaved."""
    rng = np.random.default_rng(0)
    w, h = frame
    image = cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), np.uint8), (0, 0), 3)
    one = two = 0.0
    for _ in range(rounds):
        one += _timed(resize_long_side, image, size, 1)
        two += _timed(two_step, image, size, 1)
    diff = np.abs(two_step(image, size).astype(int) - resize_long_side(image, size).astype(int))
    return {
        "frame": [w, h],
        "to": list(scaled_size(w, h, size)),
        "ms_one_step": 1000 * one / rounds,
        "ms_two_step": 1000 * two / rounds,
        "ratio": one / two,
        "max_grey_difference": int(diff.max()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "glare-dataset"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "study_shrink.json"))
    args = ap.parse_args(argv)
    cv2.setNumThreads(args.threads)
    det = GlareDetector.load(model_location(args.model), threads=args.threads)
    doc = {
        "model": args.model,
        "release": compare(det, Path(args.data)),
        "frames": [frame_timing(det.config.input_size, f) for f in ((1920, 1080), (1280, 720))],
    }
    write_json(Path(args.out), doc)
    print({k: v for k, v in doc["release"].items() if k != "images"})
    print(doc["frames"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
