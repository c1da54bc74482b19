"""Can the floor find the regions and a lower level draw them? Hysteresis, scored out of fold.

The floor that the CV chooses out of fold (0.6-0.7) cuts false regions (the map's weak,
scattered responses), but it also cuts the found regions short: out of fold most of the
F1 lost is in the extent of found regions (``lab/studies/rays.py``). A hysteresis
cut (as Canny's edges) separates the two jobs: the Otsu + floor mask says where glare is
(the seeds), and each seed region is grown into the connected pixels that reach a lower
level (8-connected, at the mask's native size), so no new region can appear.

Growth levels: the map's own Otsu threshold (``otsu``: the regions of plain Otsu that
reach the floor somewhere, the paper's extents with the floor as a gate), and the applied
threshold minus ``delta`` (``minus<delta>``, at least ``MIN_LEVEL``). Otsu + floor as the
CV files score it (threshold from the map at network scale, minimum area, no other
checks); for every fold the (floor, growth) with the best mean per-image F1 on the other
folds' images is chosen (nested, as ``cv_floor``) and paired against the plain floor
chosen the same way, on the 199 images at the masks' native resolution.

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (not committed); several ``--members`` are averaged as
``python -m lab cv-ensemble`` does. Run: ``python -m lab.studies.hysteresis --work
runs/cv_default --members default-r256 default-r256-s2``.
Writes ``results/study_hysteresis_<members>.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.decision import P_MIN_GRID, threshold_for, upsample
from glaredet.metrics import counts, scores
from lab import selection
from lab.studies.common import (
    ensemble_items,
    ensemble_parser,
    floor_mask,
    means_by_floor,
    nested_rules,
    print_rules,
    study_header,
    write_study,
)

ROOT = Path(__file__).resolve().parents[2]

DELTAS = (0.1, 0.2, 0.3, 0.4)  # growth level = applied threshold - delta
MIN_LEVEL = 0.05  # no growth level below this
GROWTHS = ["otsu"] + [f"minus{d:g}" for d in DELTAS]


def grow(core: np.ndarray, low: np.ndarray) -> np.ndarray:
    """``core`` and the pixels of ``low`` 8-connected to it through ``low``: both boolean
    ``(H, W)``, ``core`` inside ``low`` or not (its pixels always count). ``-> (H, W) bool``."""
    if not core.any():
        return np.zeros_like(core, bool)
    _, lab = cv2.connectedComponents((low | core).astype(np.uint8), connectivity=8)
    keep = np.unique(lab[core])
    return np.asarray(np.isin(lab, keep[keep > 0]), bool)


def growth_level(name: str, t: float, t_otsu: float) -> float:
    """The level a growth named in ``GROWTHS`` grows to, for the applied threshold ``t``
    and the map's Otsu threshold ``t_otsu``; pixels strictly above it are grown into."""
    if name == "otsu":
        return t_otsu
    return max(MIN_LEVEL, t - float(name.removeprefix("minus")))


def image_table(it: selection.OutOfFold) -> np.ndarray:
    """F1 of the image at each floor (rows, ``P_MIN_GRID``) as Otsu + floor cuts it
    (column 0) and grown to each of ``GROWTHS`` (columns 1..)."""
    truth = it.truth.astype(bool)
    h, w = truth.shape
    up = upsample(it.prob, (w, h))
    table = np.zeros((len(P_MIN_GRID), 1 + len(GROWTHS)))
    for a, q in enumerate(P_MIN_GRID):
        d = selection.with_gate(replace(it.base, p_min=q), selection.FLOOR_ONLY)
        core = floor_mask(it.prob, up, d)
        table[a, 0] = scores(counts(core, truth))["f1"]
        t, t_otsu = threshold_for(np.asarray(it.prob, np.float32), d)
        for b, name in enumerate(GROWTHS, start=1):
            grown = grow(core, up > growth_level(name, t, t_otsu))
            table[a, b] = scores(counts(grown, truth))["f1"]
    return table


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from tqdm import tqdm

    args = ensemble_parser(__doc__).parse_args(argv)
    items = ensemble_items(args)
    t = np.array([image_table(it) for it in tqdm(items, desc="images")])
    folds = np.array([it.fold for it in items])
    plain, rules = nested_rules(t, folds, ["plain", *GROWTHS], "hysteresis", range(t.shape[2]))
    grown = rules.pop("hysteresis")
    res = {
        **study_header(args, items),
        "plain_floor_out_of_fold": round(float(plain.mean()), 4),
        "hysteresis_nested": grown,
        "each_growth_nested": rules,
        "mean_f1_on_all_images": means_by_floor(t, ["plain", *GROWTHS]),
    }
    out = write_study(args, "study_hysteresis", res)
    name = "+".join(args.members)
    g = res["hysteresis_nested"]
    best = max(res["mean_f1_on_all_images"].items(), key=lambda kv: kv[1])
    print(
        f"{name}: hysteresis {g['f1']:.4f} "
        f"{g['minus_plain_floor']:+.4f} (se {g['standard_error']:.4f}; higher {g['higher']}, "
        f"lower {g['lower']}); best on all images: {best[0]} {best[1]:.4f}"
    )
    print_rules("each growth", plain, rules)
    print(f"wrote {out}")
    return res


if __name__ == "__main__":
    main()
