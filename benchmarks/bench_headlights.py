"""Headlights at night: from which lamp size the shipped models call a frame blinded.

The dataset is mostly sun. ``glaredet.synthetic.night_scene`` draws a dark road at night
with the two headlights of an oncoming car (clipped white discs with a bloom), at 720p,
for lamp radii from 0.6% to 4% of the frame's width, 3 seeds each. For each shipped model
and radius this prints and stores:

- **flagged**: the share of frames with ``has_glare`` (single-frame ``detect``);
- **lamps masked**: the share of the lamps' clipped pixels inside ``detect``'s mask;
- **stream masked**: the same for the feature mask (default 8-px margin) of
  ``det.stream`` after 4 identical frames, where every region is kept however small;
- **off-lamp**: the share of the frame masked further than 3 lamp radii from a lamp
  (the dark road and sky; should stay 0).

Run: ``python benchmarks/bench_headlights.py``. Writes ``results/bench_headlights.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from glaredet import GlareDetector  # noqa: E402
from glaredet.detector import PRETRAINED  # noqa: E402
from glaredet.io import write_json  # noqa: E402
from glaredet.synthetic import night_scene  # noqa: E402

RADII = (0.006, 0.008, 0.012, 0.018, 0.025, 0.04)
SEEDS = (0, 1, 2)
SIZE = (1280, 720)


def _near(truth: np.ndarray, px: int) -> np.ndarray:
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    return np.asarray(cv2.dilate(truth.astype(np.uint8), k), bool)


def measure(det: GlareDetector, radius: float) -> dict[str, float]:
    """Mean over :data:`SEEDS` of the four numbers of the module docstring at ``radius``."""
    rows = []
    for seed in SEEDS:
        image, truth = night_scene(*SIZE, radius=radius, seed=seed)
        r = det.detect(image)
        last = list(det.stream([image] * 4, fps=30))[-1]
        far = ~_near(truth, int(3 * radius * SIZE[0]))
        rows.append(
            (
                float(r.has_glare),
                float(r.mask[truth].mean()),
                float((last.feature_mask() == 0)[truth].mean()),
                float(r.mask[far].mean()),
            )
        )
    m = np.mean(rows, axis=0)
    keys = ("flagged", "lamps_masked", "stream_masked", "off_lamp")
    return {k: round(float(v), 4) for k, v in zip(keys, m, strict=True)}


def main(threads: int, progress: bool = True) -> dict[str, Any]:
    from tqdm import tqdm

    out: dict[str, Any] = {"size": list(SIZE), "seeds": len(SEEDS), "models": {}}
    bar = tqdm(total=len(PRETRAINED) * len(RADII), desc="headlights", disable=not progress)
    for name in PRETRAINED:
        det = GlareDetector.from_pretrained(name, threads=threads)
        out["models"][name] = {}
        for r in RADII:
            out["models"][name][f"{r:g}"] = measure(det, r)
            bar.update()
    bar.close()
    return out


def table(res: dict[str, Any]) -> str:
    lines = [
        "| model | lamp radius (share of width) | lamp discs' share of the frame | flagged | "
        "lamps masked | stream masked | off-lamp |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    w, h = res["size"]
    for name, rows in res["models"].items():
        for r, v in rows.items():
            share = 2 * np.pi * (float(r) * w) ** 2 / (w * h)
            lines.append(
                f"| {name} | {float(r):.1%} | {share:.2%} | {v['flagged']:.0%} | "
                f"{v['lamps_masked']:.0%} | {v['stream_masked']:.0%} | {v['off_lamp']:.2%} |"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench_headlights.json")
    a = ap.parse_args()
    res = main(a.threads)
    print(table(res))
    write_json(a.out, res)
    print(f"wrote {a.out}", file=sys.stderr)
