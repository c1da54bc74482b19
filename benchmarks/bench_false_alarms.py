"""Bright is not glare, in numbers: the shipped models' false-alarm rate on glare-free images.

For each shipped model, the share of glare-free images for which ``has_glare`` is True:

- **synthetic**: the 20 built-in glare-free scenes (``glaredet.synthetic.glare_free_scene``:
  bright overcast sky, blue sky with white clouds, a white car and wall, snow; 5 seeds each);
- **held-out crops**: crops with no glare pixel and a margin around them
  (``glaredet.glarefree.glare_free_crops``) cut from the 20 dataset images the model held
  out from training (its validation split, ``val_ids`` in its config.json).

The 8-fold cross-validation measures the same kind of crops on all 199 images with the
fold models (``"false_alarm_rate"`` in ``results/cv_*/<combo>.json``); this script measures
the shipped weights themselves. Run:
``python benchmarks/bench_false_alarms.py --data ../shared/data/glare-dataset``.
Writes ``results/bench_false_alarms.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"

from glaredet import GlareDetector  # noqa: E402
from glaredet.detector import PRETRAINED  # noqa: E402
from glaredet.glarefree import false_alarm_rate, held_out_crops  # noqa: E402
from glaredet.synthetic import GLARE_FREE_KINDS, glare_free_scene  # noqa: E402


def main(data: Path, threads: int) -> dict[str, Any]:
    scenes = [glare_free_scene(k, seed=s) for k in GLARE_FREE_KINDS for s in range(5)]
    out: dict[str, Any] = {"threads": threads, "models": {}}
    for name in PRETRAINED:
        det = GlareDetector.from_pretrained(name, threads=threads)
        rows: dict[str, Any] = {}
        r, a, n = false_alarm_rate(det, scenes)
        rows["synthetic"] = {"alarms": a, "images": n, "rate": r}
        if data.is_dir():
            crops = held_out_crops(data, det.info.get("val_ids", []))
            r, a, n = false_alarm_rate(det, crops)
            rows["held_out_crops"] = {"alarms": a, "images": n, "rate": r}
        out["models"][name] = rows
        line = ", ".join(
            f"{k} {v['alarms']}/{v['images']} ({100 * v['rate']:.1f}%)" for k, v in rows.items()
        )
        print(f"{name}: {line}", flush=True)
    if not data.is_dir():
        print(f"(no dataset at {data}: held-out crops skipped)", file=sys.stderr)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench_false_alarms.json")
    args = ap.parse_args()
    doc = main(args.data, args.threads)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")
