"""Bright is not glare, in numbers: the shipped models' false-alarm rate on glare-free images.

For each shipped model, the share of glare-free images for which ``has_glare`` is True:

- **synthetic**: the 20 built-in glare-free scenes (``glaredet.synthetic.glare_free_scene``:
  bright overcast sky, blue sky with white clouds, a white car and wall, snow; 5 seeds each);
- **synthetic, over-exposed x1.2**: the same 20 scenes as an over-exposed camera records
  them (brightness x1.2, clipped: the clouds, the car, the wall and the snow turn pure
  white; still no light source in view). No model trains on these scenes;
- **held-out crops**: crops with no glare pixel and a margin around them
  (``glaredet.glarefree.glare_free_crops``) cut from the 20 dataset images the model held
  out from training (its validation split, ``val_ids`` in its config.json), as they are
  and over-exposed the same way (x1.2, clipped).

The 8-fold cross-validation measures the same kind of crops on all 199 images with the
fold models (``"false_alarm_rate"`` in ``results/cv_*/<combo>.json``); this script measures
the shipped weights themselves. Run:
``python benchmarks/bench_false_alarms.py --data ../shared/data/glare-dataset``.
Writes ``results/bench_false_alarms.json``. ``--models`` takes shipped names or model
folders (e.g. the fold models of a CV under ``runs/``) to compare recipes; a folder's
model keeps its own ``p_min`` and gets the shipped default's checks (minimum area and
washed-out check, chosen by the nested CV), so that recipes are compared under one rule;
with ``--own-checks`` it keeps its whole decision (to compare decisions set with
``python -m lab set-decision``).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from glaredet import GlareDetector
from glaredet.detector import PRETRAINED, pretrained_dir
from glaredet.io import write_json
from glaredet.modelio import read_model_files
from glaredet.synthetic import GLARE_FREE_KINDS, glare_free_scene, overexposed
from lab.glarefree import false_alarm_rate, held_out_crops

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"

# (row name, exposure gain) of the synthetic scene sets
EXPOSURES = (("synthetic", 1.0), ("synthetic_overexposed_1.2", 1.2))


def main(data: Path, threads: int, models: list[str], own_checks: bool = False) -> dict[str, Any]:
    scenes = {
        row: [glare_free_scene(k, seed=s, exposure=g) for k in GLARE_FREE_KINDS for s in range(5)]
        for row, g in EXPOSURES
    }
    out: dict[str, Any] = {"threads": threads, "models": {}}
    # the shipped default's decision, for model folders (read from its config only)
    shipped = read_model_files(pretrained_dir(PRETRAINED[0])).decision
    for name in models:
        if name in PRETRAINED:
            det = GlareDetector.from_pretrained(name, threads=threads)
        else:
            det = GlareDetector.load(name, backend="torch", threads=threads)
            if not own_checks:  # the folder's own floor, the shipped default's checks
                det.decision = replace(shipped, p_min=det.decision.p_min)
        rows: dict[str, Any] = {}
        for row, images in scenes.items():
            r, a, n = false_alarm_rate(det, images)
            rows[row] = {"alarms": a, "images": n, "rate": r}
        if data.is_dir():
            crops = held_out_crops(data, det.info.get("val_ids", []))
            for row, g in (("held_out_crops", 1.0), ("held_out_crops_overexposed_1.2", 1.2)):
                r, a, n = false_alarm_rate(det, [overexposed(c, g) for c in crops])
                rows[row] = {"alarms": a, "images": n, "rate": r}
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
    ap.add_argument("--models", nargs="+", default=list(PRETRAINED))
    ap.add_argument(
        "--own-checks",
        action="store_true",
        help="model folders keep their own checks, not the shipped default's",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench_false_alarms.json")
    args = ap.parse_args()
    doc = main(args.data, args.threads, args.models, args.own_checks)
    write_json(args.out, doc)
    print(f"wrote {args.out}")
