"""Does deciding at network scale keep the masks? (issue "Real time...", item 2)

``glaredet.decision.decide`` decides at the network's scale: the threshold, the
white-clipping checks, the minimum area, the growth and the regions all run on the
network's map (e.g. 256x192), and only the final mask is brought to the frame. Before, the
map was upsampled to the frame first and the cut, growth and regions ran there (a
connected labelling of every frame at full size). :func:`decide_at_output_size` is that
earlier path, kept here as the reference, built from the same pieces of
``glaredet.decision``.

For every frame of the shared sources (the release, headlights-sun, glare-free, and
every 10th frame of the glare-free video), at its own size, with each shipped model: does
``has_glare`` agree, the masks' IoU (frames where either mask holds glare), the pixels
that differ, and how many regions each path reports. Writes
``results/study_network_scale.json``. Run: ``python -m lab.studies.network_scale``
(about 5 minutes).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from glaredet.decision import (
    DecisionConfig,
    GlareResult,
    cut,
    grow_regions,
    regions,
    rescale_white,
    saturated_regions,
    standout_regions,
    threshold_for,
    upsample,
    washed_out_map,
)
from glaredet.detector import PRETRAINED, GlareDetector
from glaredet.io import read_image, write_json
from glaredet.preprocess import resize_long_side
from glaredet.sources.manifest import read_manifest, read_source

ROOT = Path(__file__).resolve().parents[2]
VIDEO_STRIDE = 10


def _checked_keep(
    p: np.ndarray, t: float, t_otsu: float, config: DecisionConfig, image: np.ndarray
) -> np.ndarray | None:
    """The earlier path's white-clipping checks at network scale: ``(h, w) uint8`` (the
    kept regions dilated by 2 px), or None where they removed nothing."""
    small = (p >= t) & (p > t_otsu)
    kept = small
    image = rescale_white(image, config.white_level)
    if config.min_saturated > 0:
        value = washed_out_map(image, config.saturation_channel)
        kept = saturated_regions(kept, value, config.saturation_level, config.min_saturated)
    if config.max_surround < 256:
        kept = standout_regions(kept, washed_out_map(image, "min"), config.max_surround)
    if np.array_equal(kept, small):
        return None
    return np.asarray(cv2.dilate(kept.astype(np.uint8), np.ones((5, 5), np.uint8)))


def decide_at_output_size(
    prob: np.ndarray,
    config: DecisionConfig,
    out_size: tuple[int, int],
    image: np.ndarray | None = None,
) -> GlareResult:
    """The decision as it ran before it moved to network scale (no frame score): the map
    ``prob (h, w)`` upsampled to ``out_size`` = ``(W, H)``, then cut, checked, grown and
    labelled there. ``-> GlareResult`` at ``(H, W)``."""
    p = np.asarray(prob, np.float32)
    t, t_otsu = threshold_for(p, config)
    keep = None
    checks = config.min_saturated > 0 or config.max_surround < 256
    if config.method == "otsu+floor" and image is not None and checks:
        keep = _checked_keep(p, t, t_otsu, config, image)
    if (p.shape[1], p.shape[0]) != tuple(out_size):
        p = upsample(p, out_size)
        if keep is not None:
            keep = cv2.resize(keep, tuple(out_size), interpolation=cv2.INTER_NEAREST)
    mask = cut(p, t, t_otsu, config.method)
    if keep is not None:
        mask &= keep > 0
    fraction = np.count_nonzero(mask) / mask.size if mask.size else 0.0
    has = fraction > 0 if config.method == "otsu" else fraction >= max(config.min_area, 1e-12)
    if not has and config.method != "otsu":
        mask[:] = False
        fraction = 0.0
    found = None
    if has and config.grow_to < t:
        found = fraction
        mask = grow_regions(mask, p, config.grow_to)
        fraction = np.count_nonzero(mask) / mask.size
    return GlareResult(
        mask=mask,
        network_probability=p,
        has_glare=bool(has),
        glare_fraction=fraction,
        threshold=float(t),
        otsu_threshold=float(t_otsu),
        regions=regions(mask),
        found_fraction=found,
    )


def compare(new: GlareResult, ref: GlareResult) -> dict[str, Any]:
    """One frame's two decisions side by side: agreement, IoU (None where neither mask
    holds glare), the share of pixels that differ, the regions each reports."""
    inter = np.count_nonzero(new.mask & ref.mask)
    union = np.count_nonzero(new.mask | ref.mask)
    return {
        "agree": new.has_glare == ref.has_glare,
        "iou": None if union == 0 else inter / union,
        "differ": float(np.count_nonzero(new.mask ^ ref.mask) / new.mask.size),
        "regions": (len(new.regions), len(ref.regions)),
    }


def frames(manifest: Path) -> Iterator[tuple[str, np.ndarray]]:
    """``(source, (H, W, 3) uint8)`` for every image of the manifest's sources, and every
    ``VIDEO_STRIDE``-th frame of its videos."""
    from glaredet.video import FrameReader, open_source

    for spec in read_manifest(manifest):
        if spec.kind == "video":
            cap = open_source(str(spec.path))
            try:
                for i, frame in enumerate(FrameReader(cap)):
                    if i % VIDEO_STRIDE == 0:
                        yield spec.name, frame
            finally:
                cap.release()
            continue
        for item in read_source(spec).frames:
            yield spec.name, read_image(item.path)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A source's rows: frames, has_glare agreement, IoU (mean, 5th percentile, min)."""
    ious = np.array([r["iou"] for r in rows if r["iou"] is not None], float)
    return {
        "frames": len(rows),
        "has_glare_agree": round(float(np.mean([r["agree"] for r in rows])), 4),
        "frames_with_glare_in_either": int(ious.size),
        "iou_mean": round(float(ious.mean()), 4) if ious.size else None,
        "iou_p5": round(float(np.percentile(ious, 5)), 4) if ious.size else None,
        "iou_min": round(float(ious.min()), 4) if ious.size else None,
        "pixels_differ_mean": round(float(np.mean([r["differ"] for r in rows])), 6),
        "same_region_count": round(float(np.mean([len(set(r["regions"])) == 1 for r in rows])), 4),
    }


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(ROOT / "data" / "shared.toml"), help="a manifest")
    ap.add_argument("--out", default=str(ROOT / "results" / "study_network_scale.json"))
    ap.add_argument("--limit", type=int, default=0, help="frames per source (0: all)")
    args = ap.parse_args(argv)
    dets = {n: GlareDetector.from_pretrained(n) for n in PRETRAINED}
    rows: dict[str, dict[str, list[dict[str, Any]]]] = {n: {} for n in dets}
    for source, image in tqdm(frames(Path(args.data)), desc="frames", unit="frame"):
        for name, det in dets.items():
            done = rows[name].setdefault(source, [])
            if args.limit and len(done) >= args.limit:
                continue
            small = resize_long_side(image, det.config.input_size)
            prob = det.probability(image)
            size = (image.shape[1], image.shape[0])
            ref = decide_at_output_size(prob, det.decision, size, small)
            done.append(compare(det.detect(image), ref))
    res: dict[str, Any] = {
        "reference": "the decision upsampled to the frame before the cut (until 2026-12-21)",
        "video_stride": VIDEO_STRIDE,
        "models": {n: {s: summarise(r) for s, r in by.items()} for n, by in rows.items()},
    }
    write_json(args.out, res)
    for name, by in res["models"].items():
        for source, s in by.items():
            print(f"{name:8s} {source:15s} {s}")
    return res


if __name__ == "__main__":
    main()
