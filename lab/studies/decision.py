"""Is the gap to F1 0.60 in the decision or in the network? Decision-side variants scored
on the out-of-fold predictions of a cross-validation's fold models.

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (they are not committed). Every image is predicted by
the model of the fold that did not train on it, as in the CV, and scored at the mask's
native resolution. Variants, each against the CV's own rule on the same images (paired
mean difference and its standard error):

- **p_min by nested CV**: the floor chosen on the other folds' out-of-fold images (about
  175) instead of each fold model's own 18 validation images; with Otsu + floor alone and
  with the checks of the ``default`` and ``budget`` rules chosen for it (nested likewise),
  from the whole grid and from its white-clipping gates only (``*_white_only``: washed out
  read on min(R, G, B), as the shipped default reads it).
- **test-time augmentation**: the probabilities averaged with those of the mirrored image
  (``flip``), of the image at 7/6 or 4/3 of the model's network scale (224 or 256 px for
  a 192-px model: ``scale224``, ``scale256``), or both (``flip+scale256``); scored with
  Otsu + floor (each fold's p_min) and plain Otsu.
- **the best threshold per image** (chosen with the image's own mask, from 0.05 to 0.95
  in steps of 0.05, minimum area 0.2% as Otsu + floor): not a rule, an upper bound on what
  any rule that thresholds the network's map with one value per image could reach.

Run (after ``python -m lab cv --recipe default-s1 --work runs/cv_default``):
``python -m lab.studies.decision --work runs/cv_default --recipe default-s1``.
Writes ``results/study_decision_<recipe>.json``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.dataset import find_samples, load_folds, load_sample
from glaredet.decision import DecisionConfig
from glaredet.io import write_json
from glaredet.metrics import counts, scores
from glaredet.modelio import load_network, read_model_files
from glaredet.preprocess import resize_long_side
from glaredet.training import predict_probabilities
from lab import selection
from lab.experiments import combo_name, fold_dir, has_model
from lab.recipes import recipe
from lab.studies.common import paired

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"

FLOOR_ONLY = selection.FLOOR_ONLY  # Otsu + floor alone, the CV files' "floor_only"
THRESHOLDS = np.round(np.arange(0.05, 0.951, 0.05), 2)
# the larger network scales of the test-time augmentation, as shares of the model's
TTA_SCALES = (7 / 6, 4 / 3)


def tta_sizes(input_size: int) -> tuple[int, int]:
    """The two larger network scales (long side, px) averaged in: 224 and 256 for 192."""
    small, large = (round(input_size * f) for f in TTA_SCALES)
    return small, large


def _f1s(recs: Sequence[dict[str, Any]]) -> np.ndarray:
    return np.array([r["f1"] for r in sorted(recs, key=lambda r: r["id"])])


def _mean(recs: Sequence[dict[str, Any]]) -> float:
    return float(np.mean([r["f1"] for r in recs])) if recs else 0.0


def nested_floor(items: Sequence[selection.OutOfFold], reference: np.ndarray) -> dict[str, Any]:
    """Each fold's own p_min against p_min chosen on the other folds
    (:func:`selection.nested_floor`: Otsu + floor, and the two rules' checks chosen at that
    floor); ``reference``: the per-image F1 of Otsu + floor with each fold's own p_min."""
    cache: selection.Cache = {}
    floor_recs, floors, _, _, _ = selection.nested_floor(items, cache)
    own = {it.fold: it.base.p_min for it in items}
    chosen = {str(k): {"nested": p, "own": own[k]} for k, p in floors.items()}
    out: dict[str, Any] = {"p_min": chosen, "floor": paired(_f1s(floor_recs), reference)}
    # the checks chosen from the whole grid, and from its white-clipping gates only
    # (min(R, G, B): the definition that a compressed or tinted white sky does not meet)
    white = selection.WHITE_GRID
    at_all = selection.at_floor(items, selection.choose_floor(items, cache))  # all folds' floor
    for name, grid in (("", selection.GATE_GRID), ("_white_only", white)):
        for rule in selection.RULES:
            new, _, gates, nfa, nn = selection.nested_floor(items, cache, rule, grid)
            recs, _, fa, n = selection.nested(items, cache, rule=rule)
            out[rule + name] = {
                **paired(_f1s(new), _f1s(recs)),
                "reference_f1": round(_mean(recs), 4),
                "false_alarm_rate": round(nfa / nn, 4),
                "reference_false_alarm_rate": round(fa / n, 4),
            }
            if name:
                out[rule + name]["chosen_on_all_folds"] = list(
                    selection.choose_gate(at_all, cache, rule, grid)[0]
                )
                out[rule + name]["nested_per_fold"] = {str(k): list(g) for k, g in gates.items()}
    return out


def best_threshold(items: Sequence[selection.OutOfFold], reference: np.ndarray) -> dict[str, Any]:
    """Per image, the F1 of the best single threshold (chosen with the mask: a bound),
    against ``reference`` (Otsu + floor's per-image F1)."""
    best = []
    for it in items:
        size = (it.truth.shape[1], it.truth.shape[0])
        p = np.clip(cv2.resize(it.prob, size, interpolation=cv2.INTER_LINEAR), 0.0, 1.0)
        f1 = 0.0
        for t in THRESHOLDS:
            m = p >= t
            if np.count_nonzero(m) < 0.002 * m.size:
                m = np.zeros_like(m)
            f1 = max(f1, scores(counts(m, it.truth))["f1"])
        best.append((it.id, f1))
    return paired(np.array([f for _, f in sorted(best)]), reference)


def tta(
    items: Sequence[selection.OutOfFold],
    samples: dict[str, Any],
    fold_dirs: Sequence[Path],
    reference: np.ndarray,
    progress: bool = True,
) -> dict[str, Any]:
    """Otsu + floor and plain Otsu with each test-time augmentation against without
    (``reference``: Otsu + floor's per-image F1 without)."""
    from tqdm import tqdm

    by_fold: dict[int, list[selection.OutOfFold]] = {}
    for it in items:
        by_fold.setdefault(it.fold, []).append(it)
    variants: dict[str, list[selection.OutOfFold]] = {}
    for k, its in sorted(by_fold.items()):
        f = read_model_files(fold_dirs[k])
        net = load_network(f)
        small, large = tta_sizes(f.model.input_size)
        for it in tqdm(its, desc=f"augmented {k}", disable=not progress, leave=False):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                image, _ = load_sample(samples[it.id])
            h, w = it.small.shape[:2]
            mirrored = np.ascontiguousarray(it.small[:, ::-1])
            bigger = [resize_long_side(image, s) for s in (small, large)]
            pf, ps, pl = predict_probabilities(net, [mirrored, *bigger], f.model)
            pf = pf[:, ::-1]
            ps, pl = (cv2.resize(p, (w, h), interpolation=cv2.INTER_AREA) for p in (ps, pl))
            maps = {
                "flip": (it.prob + pf) / 2,
                f"scale{small}": (it.prob + ps) / 2,
                f"scale{large}": (it.prob + pl) / 2,
                f"flip+scale{large}": (it.prob + pf + pl) / 3,
            }
            for v, p in maps.items():
                variants.setdefault(v, []).append(
                    replace(it, prob=np.ascontiguousarray(p, np.float32), crops=[])
                )
    ref_floor = reference
    ref_otsu = _f1s(selection.evaluate(items, DecisionConfig("otsu"))[0])
    out: dict[str, Any] = {
        "none": {
            "floor": round(float(ref_floor.mean()), 4),
            "otsu": round(float(ref_otsu.mean()), 4),
        }
    }
    for v, its in variants.items():
        out[v] = {
            "floor": paired(_f1s(selection.evaluate(its, FLOOR_ONLY)[0]), ref_floor),
            "otsu": paired(_f1s(selection.evaluate(its, DecisionConfig("otsu"))[0]), ref_otsu),
        }
    return out


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--work", default="runs/cv_default", help="the CV's --work folder")
    ap.add_argument("--recipe", default="default-s1")
    ap.add_argument("--representations", default="rgb,photometric")
    ap.add_argument("--folds", default=None, help="only these folds, e.g. 0,1 (default all)")
    ap.add_argument("--out", default=None, help="default results/study_decision_<recipe>.json")
    args = ap.parse_args(argv)
    model, _ = recipe(args.recipe, args.representations.split(","))
    combo = combo_name(model.representations)
    folds = load_folds(ROOT / "results" / "folds.json")
    ks = [int(k) for k in args.folds.split(",")] if args.folds else list(range(len(folds)))
    dirs = [fold_dir(args.work, args.recipe, combo, k) for k in range(len(folds))]
    absent = [str(dirs[k]) for k in ks if not has_model(dirs[k])]
    if absent:
        sys.exit(
            f"no fold model at {absent[0]}: run `python -m lab cv --recipe {args.recipe} "
            f"--representations {args.representations} --work {args.work}` first"
        )
    samples = {s.id: s for s in find_samples(args.data) if s.complete}
    items = selection.collect(samples, [folds[k] for k in ks], [dirs[k] for k in ks])
    for it in items:  # collect numbers the folds it was given from 0
        it.fold = ks[it.fold]
    reference = _f1s(selection.evaluate(items, FLOOR_ONLY)[0])  # the CV's Otsu + floor
    res = {
        "recipe": args.recipe,
        "combo": combo,
        "folds": ks,
        "images": len(items),
        "p_min_by_nested_cv": nested_floor(items, reference),
        "test_time_augmentation": tta(items, samples, dirs, reference),
        "best_threshold_per_image": best_threshold(items, reference),
    }
    out = Path(args.out) if args.out else ROOT / "results" / f"study_decision_{args.recipe}.json"
    write_json(out, res)
    for line in summary(res):
        print(line)
    print(f"wrote {out}")
    return res


def summary(res: dict[str, Any]) -> list[str]:
    """One line per variant: mean F1, the paired difference and its standard error."""

    def row(name: str, r: dict[str, Any]) -> str:
        return (
            f"{name:34s} F1 {r['f1']:.4f}  {r['minus_reference']:+.4f} "
            f"(se {r['standard_error']:.4f}; higher {r['higher']}, lower {r['lower']})"
        )

    n = res["p_min_by_nested_cv"]
    lines = [f"{res['recipe']} {res['combo']}, {res['images']} images out of fold"]
    lines.append(row("p_min nested, Otsu + floor", n["floor"]))
    for rule in [r + w for w in ("", "_white_only") for r in selection.RULES]:
        if rule not in n:  # a study stored before the white-only variant
            continue
        r = n[rule]
        lines.append(
            row(f"p_min nested, {rule} rule", r)
            + f" false alarms {r['false_alarm_rate']:.3f} vs {r['reference_false_alarm_rate']:.3f}"
        )
    for v in (v for v in res["test_time_augmentation"] if v != "none"):
        for rule in ("floor", "otsu"):
            lines.append(
                row(
                    f"{v}, {'Otsu + floor' if rule == 'floor' else 'plain Otsu'}",
                    res["test_time_augmentation"][v][rule],
                )
            )
    lines.append(row("best threshold per image (bound)", res["best_threshold_per_image"]))
    return lines


if __name__ == "__main__":
    main()
