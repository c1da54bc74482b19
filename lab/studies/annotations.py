"""Do the masks follow one convention? Out-of-fold scores by the colour the mask is drawn in.

The released masks are drawn in white, in pure red, or in both (``ABOUT.md`` of the
dataset): traces of different annotators or tools. If they also drew the glare's extent
differently, no detector can match all of them with one cut. This study groups the 199
images by mask colour — ``red`` (under ``RED_BELOW`` of the glare pixels white), ``white``
(at least ``WHITE_FROM``), ``mixed`` between; a glare pixel is white when its smallest
channel is > 127 (docs/DESIGN.md, Data: the largest > 127 makes it glare) — and gives, per group,
the stored per-image scores of CV result files under one decision key, the glare's median
share of the frame and the median ratio of predicted to true glare area
(``(tp + fp) / (tp + fn)``). The groups are :func:`glaredet.dataset.mask_style`'s. All red
and mixed masks are among the first 100 ids, so the same is given per batch of ids (up to
``--batch-split`` and after), to tell the colour from the batch: do the white masks of the
two batches draw the same extent?

Needs only the dataset and committed CV files (no models). Run:
``python -m lab.studies.annotations results/cv_default_r256/rgb+photometric.json
results/cv_ensemble/ensemble-default-r256.rgb+photometric-default-r256-s2.rgb+photometric.json``.
Writes ``results/study_annotations.json``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.dataset import (
    MASK_STYLES,
    RED_BELOW,
    WHITE_FROM,
    binarize_mask,
    find_samples,
    mask_style,
    mask_white_share,
    read_image,
)
from glaredet.io import write_json

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"


def summary(records: Sequence[dict[str, Any]], groups: dict[str, str], key: str) -> dict:
    """Per group (and ``all``): images, mean precision / recall / F1 under ``key``, the
    median ratio of predicted to true glare area, and for ``mixed`` and ``red`` how much
    higher the mean F1 over all would be if the group scored the white masks' mean."""
    out: dict[str, Any] = {}
    for g in (*MASK_STYLES, "all"):
        rs = [r[key] for r in records if g == "all" or groups[r["id"]] == g]
        if not rs:
            continue
        ratio = [(r["tp"] + r["fp"]) / max(r["tp"] + r["fn"], 1) for r in rs]
        out[g] = {
            "images": len(rs),
            **{
                m: round(float(np.mean([r[m] for r in rs])), 4)
                for m in ("precision", "recall", "f1")
            },
            "median_predicted_to_true_area": round(float(np.median(ratio)), 3),
        }
    for g in ("mixed", "red"):
        if g in out and "white" in out:  # what the group's shortfall costs the mean over all
            lost = out[g]["images"] * (out["white"]["f1"] - out[g]["f1"]) / out["all"]["images"]
            out[g]["mean_f1_lost_against_white"] = round(float(lost), 4)
    return out


def batch_of(image_id: str, split: int) -> str:
    """``"up to 100"`` or ``"after 100"`` (``split`` 100): the batch an id (``try_NNN``) is in."""
    n = int("".join(c for c in image_id if c.isdigit()))
    return f"up to {split}" if n <= split else f"after {split}"


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", nargs="+", help="CV result files (python -m lab cv / cv-ensemble)")
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--keys", default="cv_floor,otsu", help="decision keys, comma-separated")
    ap.add_argument("--batch-split", type=int, default=100, help="last id of the first batch")
    ap.add_argument("--out", default=str(ROOT / "results" / "study_annotations.json"))
    args = ap.parse_args(argv)
    samples = [s for s in find_samples(args.data) if s.complete]
    shares: dict[str, float] = {}
    glare: dict[str, float] = {}
    for s in tqdm(samples, desc="masks"):
        m = read_image(s.mask)
        shares[s.id] = mask_white_share(m)
        glare[s.id] = float(np.mean(binarize_mask(m)))
    groups = {i: mask_style(v) for i, v in shares.items()}
    res: dict[str, Any] = {
        "rule": {"red_below": RED_BELOW, "white_from": WHITE_FROM},
        "groups": {
            g: {
                "images": sum(v == g for v in groups.values()),
                "median_glare_share": round(
                    float(np.median([glare[i] for i, v in groups.items() if v == g] or [0.0])), 4
                ),
                "ids": [i for i, v in sorted(groups.items()) if v == g],
            }
            for g in MASK_STYLES
        },
        "results": {},
        "batches": {},
    }
    for f in args.results:
        records = json.loads(Path(f).read_text())["images"]
        res["results"][f] = {k: summary(records, groups, k) for k in args.keys.split(",")}
        batches = sorted({batch_of(r["id"], args.batch_split) for r in records}, reverse=True)
        res["batches"][f] = {
            b: {
                k: summary(
                    [r for r in records if batch_of(r["id"], args.batch_split) == b], groups, k
                )
                for k in args.keys.split(",")
            }
            for b in batches
        }
    write_json(Path(args.out), res)
    for g, row in res["groups"].items():
        ids = row["ids"] or ["-"]
        print(
            f"{g}: {row['images']} masks, {ids[0]} to {ids[-1]}, median glare share "
            f"{row['median_glare_share']}"
        )
    for f, by_key in res["results"].items():
        for k, s in by_key.items():
            print(f"{f} [{k}]")
            for g, row in s.items():
                print(f"  {g:6s} {row}")
            for b, by_batch in res["batches"][f].items():
                for g, row in by_batch[k].items():
                    print(f"  ids {b}, {g:6s} {row}")
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main()
