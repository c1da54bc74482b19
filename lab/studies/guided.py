"""Can the image's own edges place the mask's boundary better? Scored out of fold.

Out of fold most of the F1 lost is in the extent of found regions: their overreach and
their shortfall (``lab/studies/rays.py``). The decision upsamples the network's map
(256 px) bilinearly to the image's size and thresholds it, so a region's boundary is where
a smooth map crosses the threshold, not where the glare's edge is in the photo. A guided
filter (He, Sun and Tang, 2010) upsamples the map along the image's own edges instead: at
native size, each pixel's probability becomes ``a * I + b``, a linear function of the
image's gray level ``I`` fitted to the bilinear map in a window around it (radius ``r``,
regularised by ``eps``), so the map follows the photo's edges where the photo has them
(contrast above ``sqrt(eps)``) and stays smooth elsewhere.

Otsu + floor as the CV files score it (threshold from the map at network scale, minimum
area, no other checks) on the bilinear map (``plain``) and on each guided map (``r`` a
share of the image's long side, ``eps`` on gray levels in [0, 1]); for every fold the
(floor, variant) with the best mean per-image F1 on the other folds' images is chosen
(nested, as ``cv_floor``) and paired against the plain floor chosen the same way, on the
199 images at the masks' native resolution.

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (not committed); several ``--members`` are averaged as
``python -m lab cv-ensemble`` does. Run:
``python -m lab.studies.guided --work runs/cv_default --members default-r256 default-r256-s2``.
Writes ``results/study_guided_<members>.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.dataset import find_samples, load_sample
from glaredet.decision import P_MIN_GRID, upsample
from glaredet.metrics import counts, scores
from lab import selection
from lab.studies.common import (
    ensemble_items,
    ensemble_parser,
    floor_mask,
    means_by_floor,
    nested_choice,
    paired,
    study_header,
    write_study,
)

ROOT = Path(__file__).resolve().parents[2]

SHARES = (0.005, 0.01, 0.02)  # window radius as a share of the image's long side
EPSILONS = (1e-4, 1e-3, 1e-2)  # on gray levels in [0, 1]
VARIANTS = [(s, e) for s in SHARES for e in EPSILONS]


def guided_filter(guide: np.ndarray, src: np.ndarray, radius: int, eps: float) -> np.ndarray:
    """He et al.'s guided filter: ``guide`` and ``src`` ``(H, W) float32`` (any range),
    windows of ``(2 radius + 1)^2`` (borders reflected), ``-> (H, W) float32``."""
    k = (2 * radius + 1, 2 * radius + 1)

    def box(x: np.ndarray) -> np.ndarray:
        return np.asarray(cv2.boxFilter(x, cv2.CV_32F, k, borderType=cv2.BORDER_REFLECT_101))

    g = np.asarray(guide, np.float32)
    p = np.asarray(src, np.float32)
    mean_g, mean_p = box(g), box(p)
    var_g = box(g * g) - mean_g * mean_g
    cov = box(g * p) - mean_g * mean_p
    a = cov / (var_g + np.float32(eps))
    b = mean_p - a * mean_g
    return np.asarray(box(a) * g + box(b), np.float32)


def image_table(it: selection.OutOfFold, image: np.ndarray) -> np.ndarray:
    """F1 of the image at each floor (rows, ``P_MIN_GRID``) on the bilinear map (column 0)
    and on each guided map of ``VARIANTS`` (columns 1..); ``image`` ``(H, W, 3) uint8`` at
    the mask's size."""
    truth = it.truth.astype(bool)
    h, w = truth.shape
    up = upsample(it.prob, (w, h))
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    maps = [up] + [guided_filter(gray, up, max(1, round(s * max(h, w))), e) for s, e in VARIANTS]
    table = np.zeros((len(P_MIN_GRID), len(maps)))
    for a, q in enumerate(P_MIN_GRID):
        d = selection.with_gate(replace(it.base, p_min=q), selection.FLOOR_ONLY)
        for b, m in enumerate(maps):
            table[a, b] = scores(counts(floor_mask(it.prob, m, d), truth))["f1"]
    return table


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from tqdm import tqdm

    args = ensemble_parser(__doc__).parse_args(argv)
    items = ensemble_items(args)
    samples = {s.id: s for s in find_samples(args.data) if s.complete}
    tables = []
    for it in tqdm(items, desc="images"):
        image, _ = load_sample(samples[it.id])
        if image.shape[:2] != it.truth.shape:
            image = cv2.resize(image, it.truth.shape[::-1], interpolation=cv2.INTER_AREA)
        tables.append(image_table(it, image))
    t = np.array(tables)
    folds = np.array([it.fold for it in items])
    plain = nested_choice(t, folds, [0])
    guided = nested_choice(t, folds, range(t.shape[2]))
    names = ["plain"] + [f"r{s}_eps{e:g}" for s, e in VARIANTS]
    res = {
        **study_header(args, items),
        "plain_floor_out_of_fold": round(float(plain.mean()), 4),
        "guided_nested": paired(guided, plain, "minus_plain_floor"),
        "mean_f1_on_all_images": means_by_floor(t, names),
    }
    out = write_study(args, "study_guided", res)
    name = "+".join(args.members)
    g = res["guided_nested"]
    best = max(res["mean_f1_on_all_images"].items(), key=lambda kv: kv[1])
    print(
        f"{name}: plain floor {res['plain_floor_out_of_fold']:.4f}; guided {g['f1']:.4f} "
        f"{g['minus_plain_floor']:+.4f} (se {g['standard_error']:.4f}; higher {g['higher']}, "
        f"lower {g['lower']}); best on all images: {best[0]} {best[1]:.4f}"
    )
    print(f"wrote {out}")
    return res


if __name__ == "__main__":
    main()
