"""Can the map's own expected glare area set the cut? An area-matched threshold, out of fold.

The best threshold per image (a bound, chosen with the image's mask) beats one floor by
about 0.09 F1 (``lab/studies/floor.py``), and nothing tried so far predicts it. The
threshold can also be read as an area: cut the map where the mask covers the share of the
frame the glare covers. If the network's probabilities are calibrated, their mean is the
expected glare share, so the cut that keeps that share of the pixels is a rule with no
mask. This study scores, at each floor (``t = max(area cut, floor)``, minimum area as
Otsu + floor):

- ``area<c>``: the cut keeping ``c`` times the map's mean share (``c`` in ``SCALES``);
- ``fitted``: the share predicted by ``log share = a + b log mean`` fitted by least squares
  on the other folds' images (nested: a fold's images never fit their own line);
- ``true_area`` (a bound, not a rule): the cut keeping the mask's own share.

Otsu + floor (column ``plain``) as the CV files score it. For every fold the (floor,
column) with the best mean per-image F1 on the other folds' images is chosen (nested, as
``cv_floor``) among the plain floors and one rule's, and paired against the plain floor
chosen the same way, on the 199 images at the masks' native resolution.

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (not committed); several ``--members`` are averaged as
``python -m lab cv-ensemble`` does. Run: ``python -m lab.studies.area --work
runs/cv_default --members default-r256 default-r256-s2``.
Writes ``results/study_area_<members>.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lab import selection
from lab.studies.common import (
    ensemble_items,
    ensemble_parser,
    floor_and_cuts_table,
    means_by_floor,
    nested_rules,
    print_rules,
    study_header,
    write_study,
)

ROOT = Path(__file__).resolve().parents[2]

SCALES = (0.5, 0.7, 1.0, 1.4, 2.0)
COLUMNS = ["plain"] + [f"area{c:g}" for c in SCALES] + ["fitted", "true_area"]
SHARE_MIN = 1e-4  # shares are clipped to [SHARE_MIN, 1] before logs and cuts


def area_cut(prob: np.ndarray, share: float) -> float:
    """The threshold ``t`` at which ``prob >= t`` keeps about ``share`` of the pixels of
    ``prob`` (``(h, w)`` in [0, 1]; ``share`` clipped to [SHARE_MIN, 1]): the value of
    rank ``ceil(share * n)`` from the top."""
    flat = np.sort(np.asarray(prob, np.float64).ravel())[::-1]
    k = int(np.ceil(float(np.clip(share, SHARE_MIN, 1.0)) * flat.size))
    return float(flat[min(max(k, 1), flat.size) - 1])


def fit_share(means: np.ndarray, shares: np.ndarray) -> tuple[float, float]:
    """``(a, b)`` of the least-squares line ``log share = a + b log mean`` (both clipped to
    [SHARE_MIN, 1] first)."""
    x = np.log(np.clip(means, SHARE_MIN, 1.0))
    y = np.log(np.clip(shares, SHARE_MIN, 1.0))
    b, a = np.polyfit(x, y, 1)
    return float(a), float(b)


def image_table(it: selection.OutOfFold, fitted_share: float) -> np.ndarray:
    """F1 of the image at each floor (rows, ``P_MIN_GRID``) for each of ``COLUMNS``;
    ``fitted_share``: the share the fitted line predicts for this image."""
    mean = float(np.mean(it.prob))
    shares = [c * mean for c in SCALES] + [fitted_share, float(it.truth.astype(bool).mean())]
    return floor_and_cuts_table(it, [area_cut(it.prob, s) for s in shares])


def fitted_shares(means: np.ndarray, shares: np.ndarray, folds: np.ndarray) -> np.ndarray:
    """Each image's share from the line fitted on the other folds' images only."""
    out = np.zeros(len(means))
    for k in np.unique(folds):
        a, b = fit_share(means[folds != k], shares[folds != k])
        x = np.log(np.clip(means[folds == k], SHARE_MIN, 1.0))
        out[folds == k] = np.exp(a + b * x)
    return out


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from tqdm import tqdm

    args = ensemble_parser(__doc__).parse_args(argv)
    items = ensemble_items(args)
    folds = np.array([it.fold for it in items])
    means = np.array([float(np.mean(it.prob)) for it in items])
    shares = np.array([float(it.truth.astype(bool).mean()) for it in items])
    fitted = fitted_shares(means, shares, folds)
    t = np.array(
        [image_table(it, f) for it, f in tqdm(zip(items, fitted, strict=True), desc="images")]
    )
    plain, rules = nested_rules(t, folds, COLUMNS, "any_area_rule", range(len(COLUMNS) - 1))
    lx, ly = np.log(np.clip(means, SHARE_MIN, 1)), np.log(np.clip(shares, SHARE_MIN, 1))
    a, b = fit_share(means, shares)
    res = {
        **study_header(args, items),
        "plain_floor_out_of_fold": round(float(plain.mean()), 4),
        "nested": rules,
        "share_vs_map_mean": {
            "correlation_of_logs": round(float(np.corrcoef(lx, ly)[0, 1]), 4),
            "line_on_all_images": {"a": round(a, 4), "b": round(b, 4)},
            "median_ratio_share_to_mean": round(float(np.median(shares / means)), 4),
        },
        "mean_f1_on_all_images": means_by_floor(t, COLUMNS),
    }
    out = write_study(args, "study_area", res)
    print_rules("+".join(args.members), plain, rules)
    print(f"  share against the map's mean: {res['share_vs_map_mean']}")
    print(f"wrote {out}")
    return res


if __name__ == "__main__":
    main()
