"""Recipes compared on the folds trained so far, at fixed floors (a CV still running).

A CV's fold records score each fold with its own decision: a floor tuned on about 18
validation images, checks and all, which moves by a few hundredths from one training to
the next. The fair comparison (``cv_floor``, the floor chosen out of fold) needs all eight
folds. Until then, this scores the fold models of the finished folds of several recipes
the way ``cv_floor`` does (Otsu + floor alone, ``selection.FLOOR_ONLY``), at each floor of
``training.P_MIN_GRID``, optionally with the average of some recipes' maps (``--ensemble``,
as ``python -m lab cv-ensemble``), each paired against the first recipe at the same floor on the
same images at the masks' native resolution.

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (not committed). Run:
``python -m lab.studies.partial --work runs/cv_default --folds 0,1,2 --recipes
default-r256 default-r256-distill --ensemble default-r256 default-r256-s2 default-r256-s3``.
Prints a Markdown table; writes nothing.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from glaredet.dataset import find_samples, load_folds
from glaredet.decision import P_MIN_GRID
from lab import selection
from lab.experiments import fold_dir
from lab.studies.common import paired

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"


def f1_at_floors(items: Sequence[selection.OutOfFold]) -> dict[float, np.ndarray]:
    """Per-image F1 ``(n,)`` of Otsu + floor alone at each floor of ``P_MIN_GRID``."""
    cache: selection.Cache = {}
    return {
        p: np.array(
            [
                r["f1"]
                for r in selection.evaluate(
                    selection.at_floor(items, p), selection.FLOOR_ONLY, cache
                )[0]
            ]
        )
        for p in P_MIN_GRID
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--work", default="runs/cv_default")
    ap.add_argument("--folds-file", default=str(ROOT / "results" / "folds.json"))
    ap.add_argument("--combo", default="rgb+photometric")
    ap.add_argument("--folds", required=True, help="comma-separated fold numbers, e.g. 0,1,2")
    ap.add_argument("--recipes", nargs="+", required=True, help="the first is the reference")
    ap.add_argument("--ensemble", nargs="*", default=[], help="recipes to average as a row")
    args = ap.parse_args(argv)

    ks = [int(k) for k in args.folds.split(",")]
    folds = load_folds(args.folds_file)
    samples = {s.id: s for s in find_samples(args.data) if s.complete}
    names = list(dict.fromkeys([*args.recipes, *args.ensemble]))
    dirs = [[fold_dir(args.work, r, args.combo, k) for k in ks] for r in names]
    outs = dict(
        zip(names, selection.collect_members(samples, [folds[k] for k in ks], dirs), strict=True)
    )
    rows = {r: outs[r] for r in args.recipes}
    if args.ensemble:
        rows["+".join(args.ensemble) + " (averaged)"] = selection.average(
            [outs[r] for r in args.ensemble]
        )
    scored = {name: f1_at_floors(items) for name, items in rows.items()}
    ref = scored[args.recipes[0]]
    n = len(next(iter(ref.values())))
    print(
        f"folds {args.folds} ({n} images), Otsu + floor alone; paired against {args.recipes[0]}\n"
    )
    print("| recipe | " + " | ".join(f"F1 at {p}" for p in P_MIN_GRID) + " |")
    print("|---|" + "---:|" * len(P_MIN_GRID))
    for name, by_floor in scored.items():
        cells = []
        for p in P_MIN_GRID:
            if name == args.recipes[0]:
                cells.append(f"{by_floor[p].mean():.4f}")
            else:
                d = paired(by_floor[p], ref[p])
                cells.append(
                    f"{d['f1']:.4f} ({d['minus_reference']:+.4f} ± {d['standard_error']:.4f})"
                )
        print(f"| {name} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
