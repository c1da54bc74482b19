"""The paper's use case in numbers: keep feature extraction off glare with the feature mask.

On the dataset images, ORB keypoints are detected twice: on the whole image, and with
``GlareDetector.detect(image).feature_mask(margin)`` as OpenCV's ``mask``. For each run it
counts the keypoints that fall on ground-truth glare, and on glare or within ``margin``
pixels of it (the boundary, where glare corrupts descriptors too). Printed side by side.

Images: the 20 images held out from the shipped model's training (its validation split,
``val_ids`` in its config.json; used only to pick the checkpoint and the floor), and, as
a second row, all 199 (the shipped model trained on the other 179, so that row flatters
it). Run: ``python benchmarks/bench_feature_mask.py --data ../shared/data/glare-dataset``.
Writes ``results/bench_feature_mask.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"

from glaredet import GlareDetector  # noqa: E402
from glaredet.dataset import find_samples, load_sample  # noqa: E402
from glaredet.decision import feature_mask  # noqa: E402
from glaredet.io import write_json  # noqa: E402


def count(keypoints: list[Any], zone: np.ndarray) -> int:
    h, w = zone.shape
    n = 0
    for k in keypoints:
        x, y = round(k.pt[0]), round(k.pt[1])
        n += bool(zone[min(max(y, 0), h - 1), min(max(x, 0), w - 1)])
    return n


def measure(det: GlareDetector, samples: list[Any], margin: int, progress: bool) -> dict[str, Any]:
    from tqdm import tqdm

    orb = cv2.ORB_create(nfeatures=2000)
    tot = {k: 0 for k in ("all", "all_glare", "all_zone", "masked", "masked_glare", "masked_zone")}
    for s in tqdm(samples, desc="ORB", unit="img", disable=not progress, leave=False):
        image, gt = load_sample(s)
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        zone = feature_mask(gt, margin) == 0  # glare plus its margin
        kp_all = orb.detect(gray, None)
        kp_masked = orb.detect(gray, det.detect(image).feature_mask(margin))
        for name, kps in (("all", kp_all), ("masked", kp_masked)):
            tot[name] += len(kps)
            tot[f"{name}_glare"] += count(kps, gt)
            tot[f"{name}_zone"] += count(kps, zone)
    share = {f"{k}_share": tot[k] / max(1, tot[k.split("_")[0]]) for k in tot if k.count("_") == 1}
    return {
        "images": len(samples),
        **tot,
        **share,
        "kept_share": tot["masked"] / max(1, tot["all"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--margin", type=int, default=10, help="feature-mask margin in pixels")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_feature_mask.json"))
    a = ap.parse_args()
    if not Path(a.data, "RGB").is_dir():
        print(f"bench_feature_mask: dataset not found at {a.data}; skipped", file=sys.stderr)
        return
    import warnings

    warnings.simplefilter("ignore")  # the dataset's one mis-sized mask (see ABOUT.md)
    det = GlareDetector.from_pretrained()
    samples = [s for s in find_samples(a.data) if s.complete]
    held = set(det.info.get("val_ids", []))
    rows = {
        "held-out (20)": measure(det, [s for s in samples if s.id in held], a.margin, True),
        "all 199 (seen in training)": measure(det, samples, a.margin, True),
    }
    res = {"margin_px": a.margin, "detector": "default", "orb_nfeatures": 2000, "rows": rows}
    write_json(a.out, res)
    print(f"ORB keypoints, feature-mask margin {a.margin} px (default model)")
    print(
        "| images | keypoints without / with mask | on glare: without | with | "
        "on glare + margin: without | with |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for name, r in rows.items():
        print(
            f"| {name} | {r['all']} / {r['masked']} ({r['kept_share']:.0%} kept) | "
            f"{r['all_glare_share']:.1%} | {r['masked_glare_share']:.1%} | "
            f"{r['all_zone_share']:.1%} | {r['masked_zone_share']:.1%} |"
        )
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
