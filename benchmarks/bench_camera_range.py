"""Other cameras' output: clipping below 255 (and what ``white_level`` fixes), compression,
blur, noise.

The washed-out and surround checks of the shipped decision rule read clipping as 255. A
camera whose output clips lower never reaches it: limited-range video left unexpanded
(white at 235, ``glaredet.synthetic.limited_range``) or white balance applied after
clipping (a clipped white becomes (255, 242, 230), ``tinted_highlights``). Each image is
run as it is, through each of those two, with the shipped ``white_level`` of 255 and with
the camera's clipping level (``DecisionConfig.white_level``, ``--white-level``; for tinted
highlights the lowest channel's, 230); and, as other cameras degrade an image, re-encoded
as JPEG at quality 20, blurred (Gaussian, sigma 1.5 px) and with noise (Gaussian, sigma
6 levels). For each shipped model this prints and stores:

- **held-out flagged / F1**: the share of the 20 dataset images the model never trained
  on that are flagged, and their mean per-image F1 at native size (needs the dataset);
- **built-in glare flagged**: the built-in example scene and the night scene with
  headlights (2 images);
- **glare-free flagged**: the 20 built-in glare-free scenes (overcast, white clouds,
  white car and wall, snow) that are flagged: false alarms.

Run: ``python benchmarks/bench_camera_range.py [--data DIR]``. Writes
``results/bench_camera_range.json``. ``--models`` takes shipped names or model folders
(each with its own decision, e.g. one set with ``python -m lab set-decision``) and ``--out``
another file.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet import GlareDetector
from glaredet.detector import PRETRAINED
from glaredet.io import write_json
from glaredet.metrics import counts, scores
from glaredet.synthetic import (
    GLARE_FREE_KINDS,
    blur,
    example_scene,
    glare_free_scene,
    jpeg,
    limited_range,
    night_scene,
    noise,
    tinted_highlights,
)
from lab.glarefree import held_out_pairs

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"

# (row name, camera transform, white_level)
CONDITIONS: tuple[tuple[str, Callable[[np.ndarray], np.ndarray], int], ...] = (
    ("full range", lambda x: x, 255),
    ("limited range, white_level 255", limited_range, 255),
    ("limited range, white_level 235", limited_range, 235),
    ("tinted highlights, white_level 255", tinted_highlights, 255),
    ("tinted highlights, white_level 230", tinted_highlights, 230),
    ("JPEG quality 20", jpeg, 255),
    ("blur, sigma 1.5 px", blur, 255),
    ("noise, sigma 6", noise, 255),
)


def main(
    data: Path, threads: int, progress: bool = True, models: Sequence[str] = PRETRAINED
) -> dict[str, Any]:
    from tqdm import tqdm

    glare = [example_scene()[0], night_scene()[0]]
    free = [glare_free_scene(k, seed=s) for k in GLARE_FREE_KINDS for s in range(5)]
    out: dict[str, Any] = {"threads": threads, "models": {}}
    for name in models:
        if name in PRETRAINED:
            det = GlareDetector.from_pretrained(name, threads=threads)
        else:
            det = GlareDetector.load(name, backend="torch", threads=threads)
        shipped = det.decision
        held = held_out_pairs(data, det.info.get("val_ids", [])) if data.is_dir() else []
        rows: dict[str, Any] = {}
        for row, camera, level in tqdm(CONDITIONS, desc=name, disable=not progress):
            det.decision = replace(shipped, white_level=level)
            res: dict[str, Any] = {
                "glare_flagged": sum(det.detect(camera(g)).has_glare for g in glare),
                "glare_images": len(glare),
                "glare_free_flagged": sum(det.detect(camera(f)).has_glare for f in free),
                "glare_free_images": len(free),
            }
            if held:
                rs = [(det.detect(camera(img)), truth) for img, truth in held]
                res["held_out_images"] = len(held)
                res["held_out_flagged"] = round(float(np.mean([r.has_glare for r, _ in rs])), 4)
                f1 = [scores(counts(r.mask, t))["f1"] for r, t in rs]
                res["held_out_f1"] = round(float(np.mean(f1)), 4)
            rows[row] = res
        det.decision = shipped
        out["models"][name] = rows
    if not data.is_dir():
        print(f"(no dataset at {data}: held-out images skipped)", file=sys.stderr)
    return out


def table(res: dict[str, Any]) -> str:
    lines = [
        "| model | camera, decision | held-out flagged | held-out F1 | built-in glare flagged "
        "| glare-free flagged |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for name, rows in res["models"].items():
        for row, v in rows.items():
            held = (
                f"{v['held_out_flagged']:.0%} | {v['held_out_f1']:.3f}"
                if "held_out_f1" in v
                else "— | —"
            )
            lines.append(
                f"| {name} | {row} | {held} | {v['glare_flagged']}/{v['glare_images']} | "
                f"{v['glare_free_flagged']}/{v['glare_free_images']} |"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench_camera_range.json")
    ap.add_argument("--models", nargs="+", default=list(PRETRAINED))
    a = ap.parse_args()
    res = main(a.data, a.threads, models=a.models)
    print(table(res))
    write_json(a.out, res)
    print(f"wrote {a.out}", file=sys.stderr)
