"""Out-of-fold predictions and the choice of the decision's area and washed-out checks.

After the cross-validation has trained one model per fold, every image is predicted by
the model that did not see it (out of fold), and so are glare-free crops cut from it
(:func:`glaredet.glarefree.glare_free_crops`). The decision's ``min_area`` and
``min_saturated`` are then chosen by **nested** cross-validation: for fold k, the setting
with the best mean per-image F1 among those with at most 5% false alarms on glare-free
crops is picked on the other seven folds and applied to fold k. ``p_min`` stays the one
each fold's model tuned on its own validation images. The setting chosen on all eight
folds becomes the default of the shipped model.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.dataset import Sample, load_sample
from glaredet.decision import DecisionConfig, decide
from glaredet.glarefree import glare_free_crops
from glaredet.metrics import counts, scores
from glaredet.modelio import load_network, read_model_files
from glaredet.preprocess import resize_long_side, value_channel
from glaredet.training import predict_probabilities

__all__ = [
    "GATE_GRID",
    "MAX_FALSE_ALARMS",
    "OutOfFold",
    "choose_gate",
    "collect",
    "evaluate",
    "nested",
]

GATE_GRID: tuple[tuple[float, float], ...] = tuple(
    (a, s) for a in (0.002, 0.005, 0.01) for s in (0.0, 0.005, 0.02, 0.05)
)
MAX_FALSE_ALARMS = 0.05


@dataclass
class OutOfFold:
    """One test image as seen by the model of its fold (all maps at network scale)."""

    id: str
    fold: int
    base: DecisionConfig
    prob: np.ndarray
    value: np.ndarray
    truth: np.ndarray
    crops: list[tuple[np.ndarray, np.ndarray, tuple[int, int]]] = field(default_factory=list)


def collect(
    samples: dict[str, Sample],
    folds: Sequence[Sequence[str]],
    fold_dirs: Sequence[Path],
    progress: bool = True,
) -> list[OutOfFold]:
    """Predict every fold's test images and their glare-free crops with that fold's model."""
    from tqdm import tqdm

    out = []
    for k, (ids, d) in enumerate(zip(folds, fold_dirs, strict=True)):
        files = read_model_files(d)
        net = load_network(files)
        cfg = files.model
        for i in tqdm(sorted(ids), desc=f"out-of-fold {k}", disable=not progress, leave=False):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                image, truth = load_sample(samples[i])
            smalls = [resize_long_side(image, cfg.input_size)]
            crops = list(glare_free_crops(image, truth))
            smalls += [resize_long_side(c, cfg.input_size) for c in crops]
            probs = predict_probabilities(net, smalls, cfg)
            item = OutOfFold(i, k, files.decision, probs[0], value_channel(smalls[0]), truth)
            for c, s, p in zip(crops, smalls[1:], probs[1:], strict=True):
                item.crops.append((p, value_channel(s), (c.shape[1], c.shape[0])))
            out.append(item)
    return out


def _with_gate(base: DecisionConfig, gate: tuple[float, float]) -> DecisionConfig:
    return replace(base, method="otsu+floor", min_area=gate[0], min_saturated=gate[1])


def _score_item(it: OutOfFold, d: DecisionConfig) -> dict[str, Any]:
    size = (it.truth.shape[1], it.truth.shape[0])
    mask = decide(it.prob, d, out_size=size, with_regions=False, value=it.value).mask
    c = counts(mask, it.truth)
    fa = sum(
        decide(p, d, out_size=s, with_regions=False, value=v).has_glare for p, v, s in it.crops
    )
    return {
        "id": it.id,
        "fold": it.fold,
        **{k: round(v, 6) for k, v in scores(c).items()},
        **c.to_dict(),
        "glare_free_crops": len(it.crops),
        "false_alarms": int(fa),
    }


Cache = dict[tuple[str, str], dict[str, Any]]


def evaluate(
    items: Sequence[OutOfFold],
    rule: DecisionConfig | tuple[float, float] | None,
    cache: Cache | None = None,
) -> tuple[list[dict[str, Any]], int, int]:
    """Per-image records (metrics and counts at native resolution) and the false alarms.

    ``rule`` is a fixed decision, a gate ``(min_area, min_saturated)`` applied on top of each
    fold's tuned decision, or None for each fold's decision unchanged. ``cache`` (shared by
    the calls of one selection) keeps each (image, decision) scored once.
    Returns ``(records, false_alarms, glare_free_crops)``.
    """
    recs = []
    for it in items:
        if isinstance(rule, DecisionConfig):
            d = rule
        elif rule is None:
            d = it.base
        else:
            d = _with_gate(it.base, rule)
        if cache is None:
            recs.append(_score_item(it, d))
            continue
        key = (it.id, repr(d))
        if key not in cache:
            cache[key] = _score_item(it, d)
        recs.append(cache[key])
    alarms = sum(r["false_alarms"] for r in recs)
    n = sum(r["glare_free_crops"] for r in recs)
    return recs, alarms, n


def choose_gate(
    items: Sequence[OutOfFold], cache: Cache | None = None
) -> tuple[tuple[float, float], list[dict[str, Any]]]:
    """The gate with the best mean F1 among those with <= 5% false alarms (else the one with
    the fewest false alarms), and the table of every gate tried."""
    table = []
    for gate in GATE_GRID:
        recs, fa, n = evaluate(items, gate, cache)
        table.append(
            {
                "min_area": gate[0],
                "min_saturated": gate[1],
                "f1": float(np.mean([r["f1"] for r in recs])) if recs else 0.0,
                "false_alarm_rate": fa / n if n else 0.0,
            }
        )
    ok = [t for t in table if t["false_alarm_rate"] <= MAX_FALSE_ALARMS]
    best = (
        max(ok, key=lambda t: t["f1"])
        if ok
        else min(table, key=lambda t: (t["false_alarm_rate"], -t["f1"]))
    )
    return (best["min_area"], best["min_saturated"]), table


def nested(
    items: Sequence[OutOfFold], cache: Cache | None = None
) -> tuple[list[dict[str, Any]], dict[int, tuple[float, float]], int, int]:
    """Nested selection: each fold scored with the gate chosen on the other folds."""
    folds = sorted({it.fold for it in items})
    recs: list[dict[str, Any]] = []
    gates: dict[int, tuple[float, float]] = {}
    alarms = n = 0
    cache = {} if cache is None else cache
    for k in folds:
        gate, _ = choose_gate([it for it in items if it.fold != k], cache)
        gates[k] = gate
        r, fa, m = evaluate([it for it in items if it.fold == k], gate, cache)
        recs += r
        alarms += fa
        n += m
    return sorted(recs, key=lambda r: r["id"]), gates, alarms, n
