"""What the studies share: paired differences, the ensemble items and their parser, the
floor tables and cuts, the nested choice of a rule, and writing a study's results."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.dataset import find_samples, load_folds
from glaredet.decision import (
    P_MIN_GRID,
    DecisionConfig,
    cut,
    threshold_for,
    upsample,
)
from glaredet.io import write_json
from glaredet.metrics import counts, scores
from lab import selection
from lab.experiments import combo_name, fold_dir, has_model
from lab.recipes import recipe

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"

__all__ = [
    "cut_mask",
    "ensemble_items",
    "ensemble_parser",
    "floor_and_cuts_table",
    "floor_mask",
    "means_by_floor",
    "nested",
    "nested_choice",
    "nested_rules",
    "paired",
    "print_rules",
    "study_header",
    "write_study",
]


def paired(new: np.ndarray, ref: np.ndarray, diff_key: str = "minus_reference") -> dict[str, float]:
    """Mean per-image F1 of ``new``, its paired difference to ``ref`` (stored under
    ``diff_key``) with the standard error, and the images higher / lower."""
    d = new - ref
    return {
        "f1": round(float(new.mean()), 4),
        diff_key: round(float(d.mean()), 4),
        "standard_error": round(float(d.std(ddof=1) / np.sqrt(d.size)), 4),
        "higher": int((d > 1e-9).sum()),
        "lower": int((d < -1e-9).sum()),
    }


def ensemble_parser(doc: str) -> argparse.ArgumentParser:
    """The options of a study on an ensemble's out-of-fold maps (``doc``: the study's
    docstring, whose first paragraph describes it): --data, --work, --members,
    --representations, --out."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--work", default="runs/cv_default", help="the CV's --work folder")
    ap.add_argument("--members", nargs="+", default=["default-r256", "default-r256-s2"])
    ap.add_argument("--representations", default="rgb,photometric")
    ap.add_argument("--out", default=None)
    return ap


def ensemble_items(args: argparse.Namespace) -> list[selection.OutOfFold]:
    """Every image predicted by the ``--members``' fold models of the fold that did not
    train on it, their probabilities averaged (as ``python -m lab cv-ensemble``); exits with one
    line naming the first fold model that is not under ``--work``."""
    folds = load_folds(ROOT / "results" / "folds.json")
    members = []
    for name in args.members:
        model, _ = recipe(name, args.representations.split(","))
        combo = combo_name(model.representations)
        dirs = [fold_dir(args.work, name, combo, k) for k in range(len(folds))]
        absent = [str(d) for d in dirs if not has_model(d)]
        if absent:
            sys.exit(f"no fold model at {absent[0]}: run `python -m lab cv --recipe {name}` first")
        members.append(dirs)
    samples = {s.id: s for s in find_samples(args.data) if s.complete}
    return selection.average(selection.collect_members(samples, folds, members))


def study_header(args: argparse.Namespace, items: Sequence[selection.OutOfFold]) -> dict:
    """The first keys of an ensemble study's results: members, combo, images."""
    return {
        "members": args.members,
        "combo": combo_name(args.representations.split(",")),
        "images": len(items),
    }


def means_by_floor(tables: np.ndarray, names: Sequence[str]) -> dict[str, float]:
    """``tables`` ``(images, floors, columns)`` of per-image F1 at each ``P_MIN_GRID``
    floor (rows) and column (``names``): the mean over the images, keyed
    ``"<name> floor=<q>"``, floors outer."""
    means = tables.mean(axis=0)
    return {
        f"{n} floor={q}": round(float(means[a, b]), 4)
        for a, q in enumerate(P_MIN_GRID)
        for b, n in enumerate(names)
    }


def write_study(args: argparse.Namespace, study: str, res: dict[str, Any]) -> Path:
    """Write ``res`` to ``--out``, or to ``results/<study>_<members joined by +>.json``."""
    name = "+".join(args.members)
    out = Path(args.out) if args.out else ROOT / "results" / f"{study}_{name}.json"
    write_json(out, res)
    return out


def floor_mask(prob_small: np.ndarray, prob_native: np.ndarray, d: DecisionConfig) -> np.ndarray:
    """Otsu + floor of ``glaredet.decision.decide`` (no checks): the threshold from the
    map at network scale ``prob_small``, applied to ``prob_native`` ``(H, W)``; the mask is
    emptied when it covers less than ``d.min_area`` of the frame. ``-> (H, W) bool``."""
    t, t_otsu = threshold_for(np.asarray(prob_small, np.float32), d)
    mask = cut(prob_native, t, t_otsu, d.method)
    if np.count_nonzero(mask) < max(d.min_area, 1e-12) * mask.size:
        mask[:] = False
    return np.asarray(mask, bool)


def nested_choice(tables: np.ndarray, folds: np.ndarray, columns: Sequence[int]) -> np.ndarray:
    """Per image, its F1 at the (floor, column) among ``columns`` with the best mean F1
    over the other folds' images (:func:`nested` over the pairs). ``tables``:
    ``(images, floors, columns)``."""
    sub = tables[:, :, list(columns)].reshape(len(tables), -1)
    return nested(sub, folds, np.ones(sub.shape[1], bool))[0]


def cut_mask(up: np.ndarray, t: float, min_area: float) -> np.ndarray:
    """``up >= t`` (``(H, W)``), emptied when it covers less than ``min_area`` of it."""
    mask = up >= t
    if np.count_nonzero(mask) < max(min_area, 1e-12) * mask.size:
        mask[:] = False
    return np.asarray(mask, bool)


def floor_and_cuts_table(it: selection.OutOfFold, cuts: Sequence[float]) -> np.ndarray:
    """F1 of the image at each floor (rows, ``P_MIN_GRID``): Otsu + floor (column 0), then
    each threshold of ``cuts`` never below the floor, with Otsu + floor's minimum area
    (columns 1..), on the map upsampled to the mask's size. ``-> (floors, 1 + len(cuts))``."""
    truth = it.truth.astype(bool)
    h, w = truth.shape
    up = upsample(it.prob, (w, h))
    table = np.zeros((len(P_MIN_GRID), 1 + len(cuts)))
    for a, q in enumerate(P_MIN_GRID):
        d = selection.with_gate(replace(it.base, p_min=q), selection.FLOOR_ONLY)
        table[a, 0] = scores(counts(floor_mask(it.prob, up, d), truth))["f1"]
        for b, t in enumerate(cuts, start=1):
            table[a, b] = scores(counts(cut_mask(up, max(t, q), d.min_area), truth))["f1"]
    return table


def nested_rules(
    t: np.ndarray,
    folds: np.ndarray,
    names: Sequence[str],
    any_name: str,
    any_columns: Sequence[int],
) -> tuple[np.ndarray, dict[str, dict[str, float]]]:
    """``(plain, rules)``: per image, Otsu + floor with the floor chosen on the other folds
    (column 0 of ``t`` ``(images, floors, columns)``); and for each column ``b >= 1``
    (named ``names[b]``) the (floor, column) chosen the same way between the plain floors
    and that column's, paired against ``plain``; ``any_name``: the choice among
    ``any_columns``."""
    plain = nested_choice(t, folds, [0])
    rules = {
        name: paired(nested_choice(t, folds, [0, b]), plain, "minus_plain_floor")
        for b, name in enumerate(names)
        if b > 0
    }
    rules[any_name] = paired(nested_choice(t, folds, any_columns), plain, "minus_plain_floor")
    return plain, rules


def print_rules(name: str, plain: np.ndarray, rules: dict[str, dict[str, float]]) -> None:
    """One line for the plain floor, one for each of :func:`nested_rules`' rules."""
    print(f"{name}: plain floor {float(plain.mean()):.4f}")
    for n, r in rules.items():
        print(
            f"  {n}: {r['f1']:.4f} {r['minus_plain_floor']:+.4f} (se {r['standard_error']:.4f}; "
            f"higher {r['higher']}, lower {r['lower']})"
        )


def nested(table: np.ndarray, folds: np.ndarray, allowed: np.ndarray) -> tuple[np.ndarray, dict]:
    """Each fold's images scored with the ``allowed`` variant best on the other folds."""
    out = np.zeros(len(table))
    chosen = {}
    for k in np.unique(folds):
        means = table[folds != k].mean(axis=0)
        j = int(np.flatnonzero(allowed)[np.argmax(means[allowed])])
        out[folds == k] = table[folds == k, j]
        chosen[int(k)] = j
    return out, chosen
