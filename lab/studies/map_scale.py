"""Does the glare map need the network's full resolution? (issue 51, a student's budget)

A width-8 decoder spends a fifth of its network's operations at the input's full
resolution (its last merge, and the lite0 encoder's stride-1 block that feeds it). This
study asks what that level is worth before anyone trains without it: the shipped
default's kept fold models predict their test images out of fold (as ``lab cv`` scores
them), and each map is brought to ``1/f`` of the network's scale and back — its logits
averaged over ``f x f`` cells, then bilinearly upsampled (half-pixel centres, as
``ModelConfig.decoder_stride`` 2 upsamples its stride-2 logits). Each factor is scored as
``cv_floor`` is (Otsu + a floor chosen on the other seven folds, at the masks' native
resolution), paired on the same images against the maps as they are (``f`` 1).

It bounds what the output's scale alone costs: a network trained to end at stride 2 also
loses what its full-resolution layers computed, and may learn to make up for it.

Needs the fold models of ``lab cv --keep results/cv_models`` (the default's:
``results/cv_models/default/rgb+photometric``). Run: ``python -m lab.studies.map_scale``
(about 3 minutes). Writes ``results/study_map_scale.json``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.dataset import find_samples, load_folds
from glaredet.errors import GlareDetError
from glaredet.io import write_json
from lab import selection
from lab.studies.common import paired

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"
FACTORS = (1, 2, 4)
_EPS = 1e-6


def coarser(prob: np.ndarray, f: int) -> np.ndarray:
    """``prob`` ``(h, w)`` in [0, 1] through a map ``f`` times coarser: its logits averaged
    over ``f x f`` cells (a last partial cell over what it holds), then bilinearly back to
    ``(h, w)`` with half-pixel centres. ``f`` 1 returns ``prob`` unchanged. ``-> (h, w)``
    float32 in (0, 1)."""
    if f == 1:
        return prob
    p = np.clip(np.asarray(prob, np.float64), _EPS, 1 - _EPS)
    z = np.log(p) - np.log1p(-p)
    h, w = z.shape
    sh, sw = -(-h // f), -(-w // f)
    padded = np.pad(z, ((0, sh * f - h), (0, sw * f - w)), constant_values=np.nan)
    small = np.nanmean(padded.reshape(sh, f, sw, f), axis=(1, 3)).astype(np.float32)
    up = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    return (1.0 / (1.0 + np.exp(-up))).astype(np.float32)


def at_factor(items: Sequence[selection.OutOfFold], f: int) -> list[selection.OutOfFold]:
    """The items with their maps (and their glare-free crops' maps) through :func:`coarser`."""
    return [
        replace(
            it,
            prob=coarser(it.prob, f),
            crops=[(coarser(p, f), small, size) for p, small, size in it.crops],
        )
        for it in items
    ]


def _shown(path: Path) -> str:
    """``path`` relative to the checkout where it lies inside it (a stored result names no
    machine's folders), else as given."""
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA), help="the released dataset")
    ap.add_argument("--folds-file", default=str(ROOT / "results" / "folds.json"))
    ap.add_argument(
        "--models",
        default=str(ROOT / "results" / "cv_models" / "default" / "rgb+photometric"),
        help="the fold models, fold_<k> under it (lab cv --keep)",
    )
    ap.add_argument("--out", default=str(ROOT / "results" / "study_map_scale.json"))
    args = ap.parse_args(argv)

    folds = load_folds(args.folds_file)
    dirs = [Path(args.models) / f"fold_{k}" for k in range(len(folds))]
    missing = [str(d) for d in dirs if not (d / "config.json").is_file()]
    if missing:
        raise GlareDetError(
            f"fold models missing: {missing[0]} (and {len(missing) - 1} more); keep them with "
            "python -m lab cv ... --keep results/cv_models"
        )
    samples = {s.id: s for s in find_samples(args.data) if s.complete}
    items = selection.collect(samples, folds, dirs)
    f1: dict[int, np.ndarray] = {}
    rows: dict[str, Any] = {}
    for f in FACTORS:
        recs, floors, _, alarms, crops = selection.nested_floor(at_factor(items, f), {})
        f1[f] = np.array([r["f1"] for r in recs])
        rows[str(f)] = {
            **paired(f1[f], f1[FACTORS[0]]),
            "floors_per_fold": {str(k): v for k, v in floors.items()},
            "false_alarms": alarms,
            "glare_free_crops": crops,
        }
        print(f"1/{f} scale: floor F1 {f1[f].mean():.4f}, false alarms {alarms}/{crops}")
    res = {"models": _shown(Path(args.models)), "images": len(items), "by_factor": rows}
    write_json(Path(args.out), res)
    print(json.dumps(res, indent=1))
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main()
