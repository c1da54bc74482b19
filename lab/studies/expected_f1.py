"""Can the map choose its own cut? The threshold that maximises the map's expected F1, out of fold.

The best threshold per image (a bound, chosen with the image's mask) beats one floor by
about 0.09 F1, and neither the floor of alike images (``study_floor.py``) nor a cut
matched to the map's expected area (``study_area.py``) predicts it. If the map's pixel
probabilities ``p`` were calibrated, the F1 of the mask ``S`` would be expected to be
about ``2 * sum_{i in S} p_i / (|S| + sum_i p_i)`` (the plug-in F1), which the top-``k``
pixels maximise for one ``k`` per image: a cut that moves with the map's own confidence
(a map sure of a few pixels cuts high, an unsure one lower), with no mask and nothing fitted
but one number.

The maps are trained with the glare class weighted (``pos_weight``), so their odds are
larger than the true odds; each rule ``ef1_c<c>`` first divides the odds by ``c``
(``p' = p / (p + c (1 - p))``, ``c`` in ``ODDS_SCALES``), finds the plug-in cut on ``p'``
at network scale and maps it back to ``p``. At each floor ``q`` the cut is ``max(cut, q)``
with Otsu + floor's minimum area. Otsu + floor (column ``plain``) as the CV files score
it. For every fold the (floor, column) with the best mean per-image F1 on the other folds'
images is chosen (nested, as ``cv_floor``) among the plain floors and one rule's (or all
rules': ``any_ef1_rule``), and paired against the plain floor chosen the same way, on
the images at the masks' native resolution. One rule needs no choice at all: ``c`` the
members' training ``pos_weight`` (the weight that inflated the odds) at the lowest floor
(``at_the_training_pos_weight_no_floor``), paired likewise, with the share of the
glare-free crops cut from the images (as the CV files count false alarms) that it and
Otsu + floor flag at each floor, neither with the shipped rule's checks.

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (not committed); several ``--members`` are averaged as
``python -m lab cv-ensemble`` does. Run: ``python -m lab.studies.expected_f1 --work
runs/cv_default --members default-r256-b4``.
Writes ``results/study_expected_f1_<members>.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.decision import P_MIN_GRID, upsample
from lab import selection
from lab.recipes import recipe
from lab.studies.common import (
    cut_mask,
    ensemble_items,
    ensemble_parser,
    floor_and_cuts_table,
    floor_mask,
    means_by_floor,
    nested_rules,
    paired,
    print_rules,
    study_header,
    write_study,
)

ROOT = Path(__file__).resolve().parents[2]

ODDS_SCALES = (1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0)
COLUMNS = ["plain"] + [f"ef1_c{c:g}" for c in ODDS_SCALES]


def rescale_odds(prob: np.ndarray, c: float) -> np.ndarray:
    """``prob`` (any shape, in [0, 1]) with its odds divided by ``c > 0``:
    ``p / (p + c (1 - p))``, float64, in [0, 1]; 0 and 1 stay 0 and 1."""
    p = np.asarray(prob, np.float64)
    return p / np.maximum(p + c * (1.0 - p), 1e-300)


def unscale_odds(q: float, c: float) -> float:
    """The inverse of :func:`rescale_odds` for one value ``q`` in [0, 1]."""
    return float(c * q / max(1.0 - q + c * q, 1e-300))


def expected_f1_cut(prob: np.ndarray) -> tuple[float, float]:
    """``(t, f)``: the threshold ``t`` such that ``prob >= t`` is the top-``k`` set that
    maximises the plug-in F1 ``f = 2 * sum_top_k(p) / (k + sum(p))`` of ``prob`` (any
    shape, in [0, 1], at least one pixel). Ties at ``t`` are all kept (the set
    ``prob >= t``), as a threshold does; ``f`` is that set's plug-in F1. An all-zero map
    gives ``(inf, 0.0)``: nothing is kept."""
    flat = np.sort(np.asarray(prob, np.float64).ravel())[::-1]
    total = float(flat.sum())
    if total <= 0.0:
        return float("inf"), 0.0
    k = np.arange(1, flat.size + 1)
    top = np.cumsum(flat)
    # only the last index of each run of ties is a threshold's set
    ends = np.append(flat[1:] != flat[:-1], True)
    ef1 = np.where(ends, 2.0 * top / (k + total), -1.0)
    best = int(np.argmax(ef1))
    return float(flat[best]), float(ef1[best])


def ef1_threshold(prob: np.ndarray, c: float) -> float:
    """The plug-in F1 cut of ``prob`` (``(h, w)`` in [0, 1]) after its odds are divided by
    ``c``, as a threshold on ``prob`` itself (``inf``: keep nothing)."""
    t, _ = expected_f1_cut(rescale_odds(prob, c))
    return t if not np.isfinite(t) else unscale_odds(t, c)


def image_table(it: selection.OutOfFold) -> np.ndarray:
    """F1 of the image at each floor (rows, ``P_MIN_GRID``) for each of ``COLUMNS``."""
    return floor_and_cuts_table(it, [ef1_threshold(it.prob, c) for c in ODDS_SCALES])


def crop_alarms(it: selection.OutOfFold, c: float) -> np.ndarray:
    """How many of the image's glare-free crops are flagged (any pixel kept, at or above the
    minimum area), at each floor (rows, ``P_MIN_GRID``), by Otsu + floor (column 0) and by
    the plug-in cut with the odds divided by ``c`` (column 1). ``-> (floors, 2) int``."""
    out = np.zeros((len(P_MIN_GRID), 2), int)
    for p, _, size in it.crops:
        up = upsample(p, size)
        t = ef1_threshold(p, c)
        for a, q in enumerate(P_MIN_GRID):
            d = selection.with_gate(replace(it.base, p_min=q), selection.FLOOR_ONLY)
            out[a, 0] += bool(floor_mask(p, up, d).any())
            out[a, 1] += bool(cut_mask(up, max(t, q), d.min_area).any())
    return out


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from tqdm import tqdm

    args = ensemble_parser(__doc__).parse_args(argv)
    items = ensemble_items(args)
    folds = np.array([it.fold for it in items])
    t = np.array([image_table(it) for it in tqdm(items, desc="images")])
    plain, rules = nested_rules(t, folds, COLUMNS, "any_ef1_rule", range(len(COLUMNS)))
    # the rules at the grid's lowest floor, and the best of these cuts per image (a bound)
    lowest = int(np.argmin(P_MIN_GRID))
    # the one rule with nothing chosen on the folds: the odds divided by the members'
    # training pos_weight (the weight that inflated them), at the lowest floor
    weights = {recipe(m, args.representations.split(","))[1].pos_weight for m in args.members}
    fixed: dict[str, Any] = {}
    if len(weights) == 1 and (w := weights.pop()) in ODDS_SCALES:
        col = COLUMNS.index(f"ef1_c{w:g}")
        fixed = {"c": w, **paired(t[:, lowest, col], plain, "minus_plain_floor")}
        n_crops = sum(len(it.crops) for it in items)
        alarms = np.sum([crop_alarms(it, w) for it in tqdm(items, desc="glare-free crops")], axis=0)
        fixed["glare_free_crops"] = n_crops
        fixed["false_alarm_rate_by_floor"] = {
            f"{name} floor={q:g}": round(float(alarms[a, b]) / max(n_crops, 1), 4)
            for b, name in enumerate(["plain", COLUMNS[col]])
            for a, q in enumerate(P_MIN_GRID)
        }
    res = {
        **study_header(args, items),
        "plain_floor_out_of_fold": round(float(plain.mean()), 4),
        "nested": rules,
        "at_the_training_pos_weight_no_floor": fixed,
        "best_of_these_cuts_per_image_bound": round(float(t.max(axis=(1, 2)).mean()), 4),
        f"at_floor_{P_MIN_GRID[lowest]:g}": {
            n: round(float(t[:, lowest, b].mean()), 4) for b, n in enumerate(COLUMNS)
        },
        "mean_f1_on_all_images": means_by_floor(t, COLUMNS),
    }
    out = write_study(args, "study_expected_f1", res)
    print_rules("+".join(args.members), plain, rules)
    print(f"  at the lowest floor: {res[f'at_floor_{P_MIN_GRID[lowest]:g}']}")
    print(f"  odds divided by the training pos_weight, no floor: {fixed}")
    print(f"wrote {out}")
    return res


if __name__ == "__main__":
    main()
