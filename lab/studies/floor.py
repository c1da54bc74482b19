"""Can the floor be chosen per image? A nearest-neighbour floor scored out of fold.

The gap between Otsu + floor (one floor for every image) and the best threshold per
image (a bound, chosen with the image's own mask: ``study_decision.py``) is where F1 0.60
lies. This study asks whether the images that look alike to the network want the same
floor: for each test image, the floor ``p_min`` is the one with the best mean F1 over the
``k`` training-fold images nearest to it in a space of features of its probability map and
its network-scale image (no mask needed: a rule a detector could apply). Nested as the CV:
a fold's images are scored with floors chosen on the other folds' out-of-fold images only.

Features (standardised on the training folds): Otsu's threshold of the map, the share of
pixels at or above 0.3, 0.5, 0.7 and 0.9, the map's maximum and mean, and the image's
shares of pixels whose min(R, G, B) reaches 245 and whose max(R, G, B) reaches 250.
``k = all`` is the one floor chosen on all training-fold images (the CV files' ``cv_floor``);
every row is paired against it on the same 199 images.

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (not committed); several ``--members`` are averaged as
``python -m lab cv-ensemble`` does. Run:
``python -m lab.studies.floor --work runs/cv_default --members default-r256 default-r256-s2``.
Writes ``results/study_floor_<members>.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.decision import otsu_threshold
from glaredet.io import write_json
from lab import selection
from lab.experiments import combo_name
from lab.studies.common import (
    ensemble_items,
    ensemble_parser,
    paired,
)

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"

FLOORS = tuple(round(float(t), 2) for t in np.arange(0.3, 0.951, 0.05))
NEIGHBOURS: tuple[int | None, ...] = (5, 10, 20, 40, 80, None)  # None: all training images


def features(prob: np.ndarray, small: np.ndarray) -> np.ndarray:
    """``prob`` ``(h, w) float32`` in [0, 1], ``small`` ``(h, w, 3) uint8`` -> ``(8,) float64``."""
    shares = [float((prob >= t).mean()) for t in (0.3, 0.5, 0.7, 0.9)]
    clipped_min = float((small.min(axis=2) >= 245).mean())
    clipped_max = float((small.max(axis=2) >= 250).mean())
    peak, mean = float(prob.max()), float(prob.mean())
    return np.array([otsu_threshold(prob), *shares, peak, mean, clipped_min, clipped_max])


def f1_table(items: Sequence[selection.OutOfFold]) -> np.ndarray:
    """Per image (rows, in ``items`` order) the F1 of Otsu + floor at each of ``FLOORS``."""
    from tqdm import tqdm

    cols = []
    for t in tqdm(FLOORS, desc="floors", leave=False):
        recs, _, _ = selection.evaluate(
            [replace(it, crops=[]) for it in selection.at_floor(items, t)],
            selection.FLOOR_ONLY,
        )
        cols.append([r["f1"] for r in recs])
    return np.array(cols).T


def nearest_floor(
    feats: np.ndarray, table: np.ndarray, folds: np.ndarray, k: int | None
) -> np.ndarray:
    """For each image, the floor (index into ``FLOORS``) with the best mean F1 over its ``k``
    nearest images of the other folds (all of them when ``k`` is None)."""
    chosen = np.zeros(len(feats), int)
    for f in np.unique(folds):
        test, train = folds == f, folds != f
        mu, sd = feats[train].mean(axis=0), feats[train].std(axis=0) + 1e-9
        z_train, z_test = (feats[train] - mu) / sd, (feats[test] - mu) / sd
        for i, z in zip(np.flatnonzero(test), z_test, strict=True):
            d = np.linalg.norm(z_train - z, axis=1)
            near = np.argsort(d)[:k] if k is not None else slice(None)
            chosen[i] = int(np.argmax(table[train][near].mean(axis=0)))
    return chosen


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = ensemble_parser(__doc__).parse_args(argv)
    items = ensemble_items(args)
    table = f1_table(items)
    feats = np.array([features(it.prob, it.small) for it in items])
    fold_of = np.array([it.fold for it in items])
    bound = table.max(axis=1)
    chosen = {k: nearest_floor(feats, table, fold_of, k) for k in NEIGHBOURS}
    rows_of = np.arange(len(items))
    one = table[rows_of, chosen[None]]  # one floor, chosen on all training-fold images
    rows: dict[str, Any] = {}
    for k, idx in chosen.items():
        rows["all" if k is None else str(k)] = {
            **paired(table[rows_of, idx], one, "minus_one_floor"),
            "floors_used": {str(FLOORS[j]): int((idx == j).sum()) for j in np.unique(idx)},
        }
    res = {
        "members": args.members,
        "combo": combo_name(args.representations.split(",")),
        "images": len(items),
        "floors": list(FLOORS),
        "features": "otsu, share>=0.3/0.5/0.7/0.9, max, mean, min(RGB)>=245, max(RGB)>=250",
        "one_floor_f1": round(float(one.mean()), 4),
        "best_floor_per_image_bound": paired(bound, one, "minus_one_floor"),
        "nearest_neighbours": rows,
    }
    name = "+".join(args.members)
    out = Path(args.out) if args.out else ROOT / "results" / f"study_floor_{name}.json"
    write_json(out, res)
    print(f"{name}: one floor out of fold {res['one_floor_f1']:.4f}")
    for key, r in rows.items():
        print(
            f"  k={key:>3}: F1 {r['f1']:.4f} {r['minus_one_floor']:+.4f} "
            f"(se {r['standard_error']:.4f}; higher {r['higher']}, lower {r['lower']})"
        )
    b = res["best_floor_per_image_bound"]
    print(f"  best floor per image (bound): {b['f1']:.4f}")
    print(f"wrote {out}")
    return res


if __name__ == "__main__":
    main()
