"""Recipes compared on the folds trained so far, at fixed floors (a CV still running).

A CV's fold records score each fold with its own decision: a floor tuned on about 18
validation images, checks and all, which moves by a few hundredths from one training to
the next. The fair comparison (``cv_floor``, the floor chosen out of fold) needs all eight
folds. Until then, this scores the fold models of the finished folds of several recipes
the way ``cv_floor`` does (Otsu + floor alone, ``selection.FLOOR_ONLY``), at each floor of
``training.P_MIN_GRID``, optionally with the average of some recipes' maps (``--ensemble``,
as ``python -m lab cv-ensemble``), each paired against the first recipe at the same floor on the
same images at the masks' native resolution.

A model with a learned frame score is scored with the score set aside (the masks, as
``cv_floor`` scores them). ``--reference-cv FILE`` (a finished CV's document, e.g.
``results/cv_default_r256_lite0/rgb+photometric.json``, whose fold models may be gone)
adds a second table: each recipe at the floor that CV chose out of fold for each fold,
paired against that CV's stored ``cv_floor`` records of the same images.

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>``, or ``--keep DIR`` kept (``lab cv --keep``). Run:
``python -m lab.studies.partial --work runs/cv --keep results/cv_models --folds 0
--recipes default-mixed default-mixed-r3 --reference-cv
results/cv_default_r256_lite0/rgb+photometric.json --out results/study_partial_cv.json``.
Prints Markdown tables; ``--out`` also writes them as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.dataset import find_samples, load_folds
from glaredet.decision import P_MIN_GRID
from glaredet.errors import GlareDetError
from glaredet.io import write_json
from lab import selection
from lab.experiments import finished_model, fold_dir, without_score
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


def at_reference_floors(
    items: Sequence[selection.OutOfFold], floors: dict[int, float]
) -> np.ndarray:
    """Per-image F1 ``(n,)`` of Otsu + floor alone, each fold's items at ``floors[fold]``."""
    cache: selection.Cache = {}
    out = []
    for it in items:
        one = selection.at_floor([it], floors[it.fold])
        out.append(selection.evaluate(one, selection.FLOOR_ONLY, cache)[0][0]["f1"])
    return np.array(out)


def stored_cv_floor(doc: dict[str, Any], ids: Sequence[str]) -> tuple[np.ndarray, dict[int, float]]:
    """A finished CV document's stored ``cv_floor`` F1 of the images ``ids`` and the floor
    it chose out of fold for each fold."""
    by_id = {r["id"]: r for r in doc["images"]}
    missing = [i for i in ids if i not in by_id]
    if missing:
        raise GlareDetError(f"the reference CV has no record of {missing[:3]}")
    floors = {int(k): float(v) for k, v in doc["gate"][selection.FLOOR_NESTED_KEY].items()}
    return np.array([by_id[i]["cv_floor"]["f1"] for i in ids]), floors


def _model_dirs(args: argparse.Namespace, recipe: str, ks: Sequence[int]) -> list[Any]:
    dirs = []
    for k in ks:
        d = finished_model(args.work, args.keep, recipe, args.combo, k)
        if d is None:
            raise GlareDetError(
                f"no finished fold {k} of {recipe} under "
                f"{fold_dir(args.work, recipe, args.combo, k)}"
                + (f" or {args.keep}" if args.keep else "")
            )
        dirs.append(d)
    return dirs


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--work", default="runs/cv_default")
    ap.add_argument("--folds-file", default=str(ROOT / "results" / "folds.json"))
    ap.add_argument("--combo", default="rgb+photometric")
    ap.add_argument("--folds", required=True, help="comma-separated fold numbers, e.g. 0,1,2")
    ap.add_argument("--recipes", nargs="+", required=True, help="the first is the reference")
    ap.add_argument("--ensemble", nargs="*", default=[], help="recipes to average as a row")
    ap.add_argument("--keep", default=None, help="kept fold models (`lab cv --keep`)")
    ap.add_argument("--reference-cv", default=None, help="a finished CV's JSON document")
    ap.add_argument("--out", default=None, help="also write the tables as JSON")
    args = ap.parse_args(argv)

    ks = [int(k) for k in args.folds.split(",")]
    folds = load_folds(args.folds_file)
    samples = {s.id: s for s in find_samples(args.data) if s.complete}
    names = list(dict.fromkeys([*args.recipes, *args.ensemble]))
    dirs = [_model_dirs(args, r, ks) for r in names]
    collected = selection.collect_members(samples, [folds[k] for k in ks], dirs)
    outs = {
        r: [  # the fold's number, not its place among ks; the masks without a frame score
            without_score(replace(it, fold=ks[it.fold])) for it in items
        ]
        for r, items in zip(names, collected, strict=True)
    }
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
    doc: dict[str, Any] = {
        "folds": ks,
        "images": n,
        "rule": "Otsu + floor alone (selection.FLOOR_ONLY), frame scores set aside",
        "f1_at_floor": {
            name: {str(p): round(float(v.mean()), 4) for p, v in by_floor.items()}
            for name, by_floor in scored.items()
        },
    }
    if args.reference_cv:
        ids = [it.id for it in next(iter(rows.values()))]
        ref_doc = json.loads(Path(args.reference_cv).read_text())
        stored, floors = stored_cv_floor(ref_doc, ids)
        doc["reference_cv"] = {
            "file": args.reference_cv,
            "cv_floor_f1": round(float(stored.mean()), 4),
        }
        doc["against_reference"] = {}
        print(
            f"\nat {args.reference_cv}'s out-of-fold floors {[floors[k] for k in ks]}, paired "
            f"against its stored cv_floor ({stored.mean():.4f} on these images)\n"
        )
        print("| recipe | F1 | difference ± s.e. | images higher / lower |")
        print("|---|---:|---:|---:|")
        for name, items in rows.items():
            d = paired(at_reference_floors(items, floors), stored)
            doc["against_reference"][name] = d
            print(
                f"| {name} | {d['f1']:.4f} | {d['minus_reference']:+.4f} ± "
                f"{d['standard_error']:.4f} | {d['higher']} / {d['lower']} |"
            )
    if args.out:
        write_json(args.out, doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
