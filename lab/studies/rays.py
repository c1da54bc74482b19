"""Where do the out-of-fold masks lose F1, and can a flare's rays be grown onto them?

Out of fold, Otsu + floor draws a flare's core as a blob, while the masks draw a core with
thin rays and streaks. This study first splits each image's errors by kind, and scores
each kind fixed with the mask's help (not rules: upper bounds on what fixing that kind
alone could give):

- ``no_false_regions``: predicted regions that touch no glare removed;
- ``missed_regions_added``: glare regions that no predicted region touches added;
- ``no_overreach``: the pixels of touching predicted regions outside the glare removed;
- ``no_shortfall``: the pixels of touched glare regions outside the prediction added;
- ``thin_glare_added``: the glare pixels of thin structures (rays, streaks: the mask at
  network scale minus its opening with a 5-px disc, radius ``THIN_RADIUS``; the training
  weight ``glaredet.losses.thin_parts`` opens with a 5-px square) added.

Then a mask-free rule that grows rays: the white top-hat of the probability map (the map
minus its grey opening with a disc of radius ``r`` px at network scale) marks thin ridges
of the map; those reaching ``tau`` and connected to the Otsu + floor mask are added to it.
The floor and (``r``, ``tau``) or no growth are chosen jointly for each fold on the other
folds' out-of-fold images (nested, as the CV files' ``cv_floor``) and paired against the
floor chosen the same way without growth, on the same 199 images at the masks' native
resolution (Otsu + floor, minimum area 0.2%, no other checks).

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (not committed); several ``--members`` are averaged as
``python -m lab cv-ensemble`` does. Run:
``python -m lab.studies.rays --work runs/cv_default --members default-r256 default-r256-s2``.
Writes ``results/study_rays_<members>.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.decision import P_MIN_GRID, decide
from glaredet.io import write_json
from glaredet.losses import THIN_RADIUS
from glaredet.metrics import counts, scores
from lab import selection
from lab.experiments import combo_name
from lab.studies.common import ensemble_items, ensemble_parser, nested_choice, paired

ROOT = Path(__file__).resolve().parents[2]

RADII = (2, 3, 5)
LEVELS = (0.03, 0.06, 0.1, 0.15)


def f1(pred: np.ndarray, truth: np.ndarray) -> float:
    """Per-image F1 of two boolean ``(H, W)`` masks, as the CV files score it."""
    return scores(counts(pred, truth))["f1"]


def _disc(r: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def error_kinds(pred: np.ndarray, truth: np.ndarray, thin: np.ndarray) -> dict[str, float]:
    """The image's F1 with each kind of error fixed by the mask (``pred``, ``truth``,
    ``thin``: boolean ``(H, W)`` at native size; ``thin``: the mask's thin parts)."""
    _, lab = cv2.connectedComponents(pred.astype(np.uint8))
    hit = np.unique(lab[pred & truth])
    false_regions = pred & ~np.isin(lab, hit)
    _, lab = cv2.connectedComponents(truth.astype(np.uint8))
    found = np.unique(lab[pred & truth])
    missed = truth & ~np.isin(lab, found)
    overreach = pred & ~truth & ~false_regions
    shortfall = truth & ~pred & ~missed
    return {
        "as_drawn": f1(pred, truth),
        "no_false_regions": f1(pred & ~false_regions, truth),
        "missed_regions_added": f1(pred | missed, truth),
        "no_overreach": f1(pred & ~overreach, truth),
        "no_shortfall": f1(pred | shortfall, truth),
        "thin_glare_added": f1(pred | thin, truth),
    }


def grow_rays(prob: np.ndarray, core: np.ndarray, radius: int, level: float) -> np.ndarray:
    """The network-scale pixels to add to ``core``: where the white top-hat of ``prob``
    (``(h, w) float32``) with a disc of ``radius`` px reaches ``level``, in components
    (8-connected, with ``core``) that hold ``core`` pixels. ``core``: boolean ``(h, w)``.
    Returns boolean ``(h, w)``, disjoint from ``core``."""
    ridges = cv2.morphologyEx(prob, cv2.MORPH_TOPHAT, _disc(radius)) >= level
    _, lab = cv2.connectedComponents((ridges | core).astype(np.uint8))
    keep = np.unique(lab[core])
    return np.isin(lab, keep[keep > 0]) & ~core


def image_table(it: selection.OutOfFold) -> tuple[np.ndarray, dict[str, float]]:
    """F1 of the image at each floor (rows, ``P_MIN_GRID``) without growth (column 0) and
    with each (radius, level) (columns 1..), and its error kinds at the floor 0.6."""
    truth = it.truth.astype(bool)
    size = (truth.shape[1], truth.shape[0])
    h, w = it.prob.shape
    table = np.zeros((len(P_MIN_GRID), 1 + len(RADII) * len(LEVELS)))
    kinds: dict[str, float] = {}
    for a, q in enumerate(P_MIN_GRID):
        d = selection.with_gate(replace(it.base, p_min=q), selection.FLOOR_ONLY)
        core = decide(it.prob, d, out_size=size, with_regions=False, image=it.small).mask
        core = core.astype(bool)
        table[a, 0] = f1(core, truth)
        if q == 0.6:
            small_truth = cv2.resize(truth.astype(np.uint8), (w, h), interpolation=cv2.INTER_AREA)
            thick = cv2.morphologyEx(small_truth, cv2.MORPH_OPEN, _disc(THIN_RADIUS))
            thin_small = ((small_truth > 0) & (thick == 0)).astype(np.uint8)
            thin = cv2.resize(thin_small, size, interpolation=cv2.INTER_NEAREST).astype(bool)
            kinds = error_kinds(core, truth, thin & truth)
        core_small = cv2.resize(core.astype(np.uint8), (w, h), interpolation=cv2.INTER_AREA) > 0
        b = 1
        for r in RADII:
            for level in LEVELS:
                add = grow_rays(it.prob, core_small, r, level) if core.any() else core_small
                up = cv2.resize(add.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
                table[a, b] = f1(core | up.astype(bool), truth)
                b += 1
    return table, kinds


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from tqdm import tqdm

    args = ensemble_parser(__doc__).parse_args(argv)
    items = ensemble_items(args)
    rows = [image_table(it) for it in tqdm(items, desc="images")]
    tables = np.array([t for t, _ in rows])
    folds = np.array([it.fold for it in items])
    plain = nested_choice(tables, folds, [0])
    grown = nested_choice(tables, folds, range(tables.shape[2]))
    kinds = {k: round(float(np.mean([r[k] for _, r in rows])), 4) for k in rows[0][1]}
    variants = [(r, lv) for r in RADII for lv in LEVELS]
    at_06 = tables[:, P_MIN_GRID.index(0.6)]
    res = {
        "members": args.members,
        "combo": combo_name(args.representations.split(",")),
        "images": len(items),
        "error_kinds_fixed_by_the_mask_at_floor_0.6": kinds,
        "plain_floor_out_of_fold": round(float(plain.mean()), 4),
        "rays_grown_nested": paired(grown, plain, "minus_plain_floor"),
        "at_floor_0.6": {
            "plain": round(float(at_06[:, 0].mean()), 4),
            **{
                f"r{r}_t{lv}": round(float(at_06[:, 1 + j].mean()), 4)
                for j, (r, lv) in enumerate(variants)
            },
        },
    }
    name = "+".join(args.members)
    out = Path(args.out) if args.out else ROOT / "results" / f"study_rays_{name}.json"
    write_json(out, res)
    print(f"{name}: error kinds fixed by the mask at floor 0.6: {kinds}")
    g = res["rays_grown_nested"]
    print(
        f"  plain floor {res['plain_floor_out_of_fold']:.4f}; rays grown {g['f1']:.4f} "
        f"{g['minus_plain_floor']:+.4f} (se {g['standard_error']:.4f}; higher {g['higher']}, "
        f"lower {g['lower']})"
    )
    print(f"wrote {out}")
    return res


if __name__ == "__main__":
    main()
