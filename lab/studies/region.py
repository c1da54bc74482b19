"""Can a threshold per glare region do better than one per image? Scored out of fold.

Out of fold the shipped models find small glare but draw it too large, and draw large
glare too small (``python -m lab report``, by glare size). Two mask-free rules that threshold
each region of the Otsu + floor mask on its own, against one floor for the whole image:

- **relative to the region's peak** (``peak``): a region keeps the pixels whose
  probability reaches ``alpha`` times the region's maximum (and the floor);
- **a higher floor for small regions** (``small``): regions under ``share`` of the frame
  (at network scale) are thresholded at a floor ``step`` higher.

Each family holds the plain floors too; for every fold the member with the best mean
per-image F1 on the other folds' out-of-fold images is chosen (nested, as the CV files'
``cv_floor``) and paired against the plain floor chosen the same way, on the same 199
images at the masks' native resolution (Otsu + floor, minimum area 0.2%, no other checks).

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (not committed); several ``--members`` are averaged as
``python -m lab cv-ensemble`` does. Run:
``python -m lab.studies.region --work runs/cv_default --members default-r256 default-r256-s2``.
Writes ``results/study_region_<members>.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.decision import otsu_threshold
from glaredet.io import write_json
from glaredet.metrics import counts, scores
from lab import selection
from lab.experiments import combo_name
from lab.studies.common import ensemble_items, ensemble_parser, nested, paired

ROOT = Path(__file__).resolve().parents[2]

FLOORS = (0.5, 0.6, 0.7)
ALPHAS = (0.7, 0.8, 0.9)
SMALL_SHARES = (0.005, 0.01, 0.02)
SMALL_STEPS = (0.1, 0.2)
MIN_AREA = selection.FLOOR_ONLY[0]

# a variant: (family, floor, parameter a, parameter b); plain floors belong to every family
Variant = tuple[str, float, float, float]


def variants() -> list[Variant]:
    """The plain floors, then each family's members."""
    out: list[Variant] = [("plain", f, 0.0, 0.0) for f in FLOORS]
    out += [("peak", f, a, 0.0) for f in FLOORS for a in ALPHAS]
    out += [("small", f, s, d) for f in FLOORS for s in SMALL_SHARES for d in SMALL_STEPS]
    return out


def thresholds(prob: np.ndarray, v: Variant) -> tuple[np.ndarray, float]:
    """``prob (h, w) float32`` -> the per-pixel threshold ``(h, w) float32`` of variant
    ``v`` at network scale, and Otsu's threshold of ``prob``."""
    family, floor, a, b = v
    t_otsu = otsu_threshold(prob)
    t = max(t_otsu, floor)
    thr = np.full(prob.shape, t, np.float32)
    base = (prob >= t) & (prob > t_otsu)
    if family == "plain" or not base.any():
        return thr, t_otsu
    n, labels, stats, _ = cv2.connectedComponentsWithStats(base.astype(np.uint8), connectivity=8)
    lab = np.asarray(labels, np.intp)
    if family == "peak":
        peak = np.zeros(n, np.float32)
        np.maximum.at(peak, lab.ravel(), prob.ravel())
        per = np.maximum(t, a * peak)
    else:  # small regions get a higher floor
        share = stats[:, cv2.CC_STAT_AREA] / prob.size
        per = np.where(share < a, max(t_otsu, floor + b), t)
    per[0] = t
    return per.astype(np.float32)[lab], t_otsu


def f1_row(item: selection.OutOfFold, vs: Sequence[Variant]) -> np.ndarray:
    """Per-image F1 of every variant at the mask's native resolution."""
    h, w = item.truth.shape
    up = cv2.resize(item.prob, (w, h), interpolation=cv2.INTER_LINEAR)
    row = []
    for v in vs:
        thr, t_otsu = thresholds(item.prob, v)
        mask = (up >= cv2.resize(thr, (w, h), interpolation=cv2.INTER_NEAREST)) & (up > t_otsu)
        if np.count_nonzero(mask) < MIN_AREA * mask.size:
            mask[:] = False
        row.append(scores(counts(mask, item.truth))["f1"])
    return np.array(row)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from tqdm import tqdm

    args = ensemble_parser(__doc__).parse_args(argv)
    items = ensemble_items(args)
    vs = variants()
    table = np.array([f1_row(it, vs) for it in tqdm(items, desc="variants")])
    fold_of = np.array([it.fold for it in items])
    family = np.array([v[0] for v in vs])
    one, one_chosen = nested(table, fold_of, family == "plain")
    res: dict[str, Any] = {
        "members": args.members,
        "combo": combo_name(args.representations.split(",")),
        "images": len(items),
        "one_floor_f1": round(float(one.mean()), 4),
        "one_floor_chosen": {k: vs[j][1] for k, j in one_chosen.items()},
        "families": {},
        "mean_f1_on_all_images": {
            f"{v[0]} floor={v[1]} a={v[2]} b={v[3]}": round(float(m), 4)
            for v, m in zip(vs, table.mean(axis=0), strict=True)
        },
    }
    print(f"{'+'.join(args.members)}: one floor out of fold {res['one_floor_f1']:.4f}")
    for fam in ("peak", "small"):
        got, chosen = nested(table, fold_of, (family == "plain") | (family == fam))
        res["families"][fam] = {
            **paired(got, one, "minus_one_floor"),
            "chosen": {k: list(vs[j]) for k, j in chosen.items()},
        }
        r = res["families"][fam]
        print(
            f"  {fam:>5}: F1 {r['f1']:.4f} {r['minus_one_floor']:+.4f} "
            f"(se {r['standard_error']:.4f}; higher {r['higher']}, lower {r['lower']})"
        )
    out = (
        Path(args.out)
        if args.out
        else ROOT / "results" / f"study_region_{'+'.join(args.members)}.json"
    )
    write_json(out, res)
    print(f"wrote {out}")
    return res


if __name__ == "__main__":
    main()
