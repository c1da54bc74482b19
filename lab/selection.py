"""Out-of-fold predictions and the choice of the decision's area and washed-out checks.

After the cross-validation has trained one model per fold, every image is predicted by
the model that did not see it (out of fold), and so are glare-free crops cut from it
(:func:`lab.glarefree.glare_free_crops`). The decision's checks — ``min_area``,
``min_saturated``, what counts as washed out (``saturation_channel`` and
``saturation_level``) and how dark a region's surround must be (``max_surround``) — are
then chosen by **nested** cross-validation: for fold k, the
gate is picked on the other seven folds and applied to fold k. ``p_min`` stays the one
each fold's model tuned on its own validation images. The gate chosen on all eight folds
becomes the default of the shipped model.

The floor ``p_min`` itself can be chosen the same way (:func:`choose_floor`,
:func:`nested_floor`): on the other folds' out-of-fold images (about 175) instead of one
model's 18 validation images, which is a less noisy choice; the gate is then chosen at
that floor.

The found regions can also be grown to a lower level (``DecisionConfig.grow_to``) for a
mask that covers more of the glare: :func:`choose_growth` picks the level with the best
mean F1 among those whose mean per-image recall reaches :data:`MIN_RECALL` (nested as the
floor by :func:`nested_growth`). Growing adds no region, so it leaves the false alarms of
the gate as they are.

Two rules pick a gate (:data:`RULES`): ``"default"`` maximises mean per-image F1 minus the
false-alarm rate on glare-free crops (a false alarm on a glare-free frame weighs as much
as a point of F1 on a glare frame); ``"budget"`` takes the best F1 among gates with at
most 5% false alarms (or the fewest false alarms if none). Both are reported.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.dataset import Sample, load_sample
from glaredet.decision import P_MIN_GRID, DecisionConfig, decide, ensemble_decision
from glaredet.errors import ResultsError
from glaredet.metrics import counts, scores
from glaredet.modelio import load_network, read_model_files
from glaredet.preprocess import resize_long_side
from lab.glarefree import glare_free_crops

__all__ = [
    "CHECKS",
    "FLOOR_ALL_KEY",
    "FLOOR_NESTED_KEY",
    "FLOOR_ONLY",
    "GATE_GRID",
    "GROW_ALL_KEY",
    "GROW_LEVELS",
    "GROW_NESTED_KEY",
    "MAX_FALSE_ALARMS",
    "MIN_RECALL",
    "RULES",
    "WHITE_GRID",
    "Gate",
    "OutOfFold",
    "at_floor",
    "at_growth",
    "average",
    "choose_floor",
    "choose_gate",
    "choose_growth",
    "collect",
    "collect_members",
    "decision_from_cv",
    "evaluate",
    "gate_key",
    "nested",
    "nested_floor",
    "nested_growth",
    "pick_growth",
    "with_gate",
]

# (min_area, min_saturated, saturation_channel, saturation_level, max_surround)
Gate = tuple[float, float, str, int, int]
# What counts as washed out: a clipped value channel, or every channel clipped (white).
# Only clipping levels are offered: lower "white" levels fire on white cars, snow and
# overcast skies (measured on glare_free_scene), which are not glare.
WASHED_OUT = (("max", 250), ("min", 245), ("min", 250))
# How dark a region's surround must be (DecisionConfig.max_surround; 256: no check). Only
# clipping levels: a surround at 240 or above is a blown-out sky, snow field or wall. Lower
# levels (180-220 were tried) also reject the sun in a pale sky, whose surround beyond the
# bloom reaches min(R, G, B) = 214 in the built-in sun video, and that is glare.
SURROUNDS = (256, 240, 250)
GATE_GRID: tuple[Gate, ...] = tuple(
    (a, s, c, lv, m)
    for a in (0.005, 0.01, 0.02)
    for s in (0.005, 0.02)
    for c, lv in WASHED_OUT
    for m in SURROUNDS
)
# The gates that call a region washed out only where every channel clips (white):
# a compressed or tinted white sky does not meet them, a bright value channel does
# (benchmarks/bench_false_alarms.py); :data:`CHECKS` names the two grids.
WHITE_GRID: tuple[Gate, ...] = tuple(g for g in GATE_GRID if g[2] == "min")
CHECKS = {"all": GATE_GRID, "white": WHITE_GRID}
MAX_FALSE_ALARMS = 0.05
RULES = ("default", "budget")
# Otsu + floor alone (the CV files' "floor_only"): minimum area 0.2%, no washed-out check
FLOOR_ONLY = (0.002, 0.0)
# The levels the found regions may be grown to (1.0: no growth); the mean per-image recall
# the growth must reach out of fold is MIN_RECALL
GROW_LEVELS = (1.0, 0.5, 0.45, 0.4, 0.35, 0.3, 0.25, 0.2)
# The mean per-image recall the growth level (``grow_to``) is chosen to reach out of fold
# (:func:`choose_growth`): a mask for keeping features off glare should miss little of it;
# 0.77 lies above the recall of the paper's best combination (0.762, RGB + photometric,
# its Table I).
MIN_RECALL = 0.77


@dataclass
class OutOfFold:
    """One test image as seen by the model of its fold: probabilities and the image
    (``small``, ``(h, w, 3) uint8``) at network scale, the mask at native size; each crop is
    ``(probabilities, small image, native (width, height))``."""

    id: str
    fold: int
    base: DecisionConfig
    prob: np.ndarray
    small: np.ndarray
    truth: np.ndarray
    crops: list[tuple[np.ndarray, np.ndarray, tuple[int, int]]] = field(default_factory=list)


def collect(
    samples: dict[str, Sample],
    folds: Sequence[Sequence[str]],
    fold_dirs: Sequence[Path],
    progress: bool = True,
) -> list[OutOfFold]:
    """Predict every fold's test images and their glare-free crops with that fold's model."""
    return collect_members(samples, folds, [fold_dirs], progress)[0]


def collect_members(
    samples: dict[str, Sample],
    folds: Sequence[Sequence[str]],
    members: Sequence[Sequence[Path]],
    progress: bool = True,
    camera: Callable[[np.ndarray], np.ndarray] | None = None,
    crops: bool = True,
) -> list[list[OutOfFold]]:
    """:func:`collect` for several models at once (``members[m][k]``: member ``m``'s model
    of fold ``k``): each test image is decoded and its glare-free crops are cut once, then
    every member predicts them. Returns one list per member, in the order of ``members``.

    ``camera``: applied to each decoded ``(h, w, 3) uint8`` image before its crops are
    cut and it is predicted (another camera's rendering of the same scene: dimmer, tinted,
    compressed; ``(h, w, 3) uint8`` out); the mask is scored as it is.

    ``crops=False``: only the test images are predicted; the items' ``crops`` stay empty
    (for a study that scores the images alone: the crops are about 40% of the forward
    passes).
    """
    from tqdm import tqdm

    from glaredet.training import predict_probabilities

    for dirs in members:
        if len(dirs) != len(folds):
            raise ValueError(f"{len(folds)} folds but {len(dirs)} fold models: {list(dirs)[:2]}")
    outs: list[list[OutOfFold]] = [[] for _ in members]
    for k, ids in enumerate(folds):
        files = [read_model_files(dirs[k]) for dirs in members]
        nets = [load_network(f) for f in files]
        for i in tqdm(sorted(ids), desc=f"out-of-fold {k}", disable=not progress, leave=False):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                image, truth = load_sample(samples[i])
            if camera is not None:
                image = camera(image)
            cut = list(glare_free_crops(image, truth)) if crops else []
            scaled: dict[int, list[np.ndarray]] = {}  # by input_size, shared by members
            for out, f, net in zip(outs, files, nets, strict=True):
                size = f.model.input_size
                if size not in scaled:
                    scaled[size] = [resize_long_side(x, size) for x in (image, *cut)]
                smalls = scaled[size]
                probs = predict_probabilities(net, smalls, f.model)
                item = OutOfFold(i, k, f.decision, probs[0], smalls[0], truth)
                for c, s, p in zip(cut, smalls[1:], probs[1:], strict=True):
                    item.crops.append((p, s, (c.shape[1], c.shape[0])))
                out.append(item)
    return outs


def average(members: Sequence[Sequence[OutOfFold]]) -> list[OutOfFold]:
    """The out-of-fold predictions of an ensemble: for each image, the mean of the members'
    probabilities (image and crops) and of their ``p_min``; the rest of the decision is the
    first member's. Members must hold the same images in the same order, predicted at the
    same network scale (the same ``input_size``)."""
    if not members:
        raise ValueError("an ensemble needs at least one member")
    out = []
    for its in zip(*members, strict=True):
        first = its[0]
        for it in its[1:]:
            if (it.id, it.fold, len(it.crops)) != (first.id, first.fold, len(first.crops)):
                raise ValueError(f"ensemble members disagree on image {first.id} or its fold")
            if it.prob.shape != first.prob.shape:
                raise ValueError(
                    f"ensemble members predict {first.id} at {first.prob.shape} and "
                    f"{it.prob.shape}: members need the same input_size"
                )
        crops = [
            (np.mean([it.crops[j][0] for it in its], axis=0).astype(np.float32), c[1], c[2])
            for j, c in enumerate(first.crops)
        ]
        out.append(
            replace(
                first,
                prob=np.mean([it.prob for it in its], axis=0).astype(np.float32),
                crops=crops,
                base=ensemble_decision([it.base for it in its]),
            )
        )
    return out


def with_gate(base: DecisionConfig, gate: Sequence[Any]) -> DecisionConfig:
    """``base`` with a gate's checks: ``(min_area, min_saturated)`` keeps ``base``'s
    washed-out definition and surround check; 4 values set the washed-out definition and
    no surround check (gates stored before it existed); 5 values set all of :data:`Gate`."""
    if len(gate) not in (2, 4, 5):
        raise ValueError(f"a gate has 2, 4 or 5 values, got {list(gate)}")
    d = replace(base, method="otsu+floor", min_area=gate[0], min_saturated=gate[1])
    if len(gate) >= 4:
        d = replace(d, saturation_channel=gate[2], saturation_level=int(gate[3]))
        d = replace(d, max_surround=int(gate[4]) if len(gate) == 5 else 256)
    return d


def _score_item(it: OutOfFold, d: DecisionConfig) -> dict[str, Any]:
    size = (it.truth.shape[1], it.truth.shape[0])
    mask = decide(it.prob, d, out_size=size, with_regions=False, image=it.small).mask
    c = counts(mask, it.truth)
    fa = sum(
        decide(p, d, out_size=s, with_regions=False, image=v).has_glare for p, v, s in it.crops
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
    rule: DecisionConfig | Sequence[Any] | None,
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
            d = with_gate(it.base, rule)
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


def _mean_f1(recs: Sequence[dict[str, Any]]) -> float:
    return _mean(recs, "f1")


def choose_gate(
    items: Sequence[OutOfFold],
    cache: Cache | None = None,
    rule: str = "default",
    grid: Sequence[Gate] = GATE_GRID,
) -> tuple[Gate, list[dict[str, Any]]]:
    """The gate of ``grid`` picked by ``rule`` (see :data:`RULES`) and the table of every
    gate tried."""
    if rule not in RULES:
        raise ValueError(f"unknown selection rule {rule!r}; valid: {', '.join(RULES)}")
    table: list[dict[str, Any]] = []
    scored: list[tuple[Gate, float, float]] = []  # (gate, mean F1, false-alarm rate)
    for gate in grid:
        recs, fa, n = evaluate(items, gate, cache)
        scored.append((gate, _mean_f1(recs), fa / n if n else 0.0))
        table.append(
            {
                "min_area": gate[0],
                "min_saturated": gate[1],
                "saturation_channel": gate[2],
                "saturation_level": gate[3],
                "max_surround": gate[4],
                "f1": scored[-1][1],
                "false_alarm_rate": scored[-1][2],
            }
        )
    if rule == "default":
        best = max(scored, key=lambda t: t[1] - t[2])
    else:
        ok = [t for t in scored if t[2] <= MAX_FALSE_ALARMS]
        best = max(ok, key=lambda t: t[1]) if ok else min(scored, key=lambda t: (t[2], -t[1]))
    return best[0], table


def nested(
    items: Sequence[OutOfFold], cache: Cache | None = None, rule: str = "default"
) -> tuple[list[dict[str, Any]], dict[int, Gate], int, int]:
    """Nested selection: each fold scored with the gate chosen (by ``rule``) on the others."""
    folds = sorted({it.fold for it in items})
    recs: list[dict[str, Any]] = []
    gates: dict[int, Gate] = {}
    alarms = n = 0
    cache = {} if cache is None else cache
    for k in folds:
        gate, _ = choose_gate([it for it in items if it.fold != k], cache, rule)
        gates[k] = gate
        r, fa, m = evaluate([it for it in items if it.fold == k], gate, cache)
        recs += r
        alarms += fa
        n += m
    return sorted(recs, key=lambda r: r["id"]), gates, alarms, n


def at_floor(items: Sequence[OutOfFold], p_min: float) -> list[OutOfFold]:
    """The items with floor ``p_min`` in their decision in place of their fold model's own
    (a gate keeps a decision's ``p_min``)."""
    return [replace(it, base=replace(it.base, p_min=p_min)) for it in items]


def choose_floor(items: Sequence[OutOfFold], cache: Cache | None = None) -> float:
    """The ``p_min`` of :data:`glaredet.decision.P_MIN_GRID` with the best mean per-image
    F1 of Otsu + floor alone (:data:`FLOOR_ONLY`) on ``items``; ties go to the value
    nearest 0.5."""
    return max(
        P_MIN_GRID,
        key=lambda q: (_mean_f1(evaluate(at_floor(items, q), FLOOR_ONLY, cache)[0]), -abs(q - 0.5)),
    )


def nested_floor(
    items: Sequence[OutOfFold],
    cache: Cache | None = None,
    rule: str | None = None,
    grid: Sequence[Gate] = GATE_GRID,
) -> tuple[list[dict[str, Any]], dict[int, float], dict[int, Gate], int, int]:
    """Nested selection of the floor: each fold scored at the ``p_min`` chosen
    (:func:`choose_floor`) on the other folds, with Otsu + floor alone (``rule`` None) or
    with the gate of ``grid`` that ``rule`` picks at that floor on the other folds.
    Returns ``(records sorted by id, p_min per fold, gate per fold (empty for None),
    false alarms, glare-free crops)``."""
    cache = {} if cache is None else cache
    recs: list[dict[str, Any]] = []
    floors: dict[int, float] = {}
    gates: dict[int, Gate] = {}
    alarms = n = 0
    for k in sorted({it.fold for it in items}):
        train = [it for it in items if it.fold != k]
        test = [it for it in items if it.fold == k]
        p = floors[k] = choose_floor(train, cache)
        gate: Sequence[Any] = FLOOR_ONLY
        if rule is not None:
            gate = gates[k] = choose_gate(at_floor(train, p), cache, rule, grid)[0]
        r, fa, m = evaluate(at_floor(test, p), gate, cache)
        recs += r
        alarms += fa
        n += m
    return sorted(recs, key=lambda r: r["id"]), floors, gates, alarms, n


def at_growth(items: Sequence[OutOfFold], level: float) -> list[OutOfFold]:
    """The items with their decision's found regions grown to ``level`` (``grow_to``)."""
    return [replace(it, base=replace(it.base, grow_to=level)) for it in items]


def _mean(recs: Sequence[dict[str, Any]], key: str) -> float:
    return float(np.mean([r[key] for r in recs])) if recs else 0.0


def growth_table(
    items: Sequence[OutOfFold], gate: Sequence[Any] = FLOOR_ONLY, cache: Cache | None = None
) -> list[dict[str, float]]:
    """Mean per-image precision, recall and F1 of ``items`` under ``gate`` at each level
    of :data:`GROW_LEVELS` (the items keep their floors)."""
    rows = []
    for level in GROW_LEVELS:
        recs = evaluate(at_growth(items, level), gate, cache)[0]
        rows.append(
            {"grow_to": level, **{k: _mean(recs, k) for k in ("precision", "recall", "f1")}}
        )
    return rows


def choose_growth(
    items: Sequence[OutOfFold],
    gate: Sequence[Any] = FLOOR_ONLY,
    cache: Cache | None = None,
    min_recall: float = MIN_RECALL,
) -> float:
    """The level of :data:`GROW_LEVELS` with the best mean per-image F1 among those whose
    mean recall on ``items`` reaches ``min_recall``; the one with the highest recall if
    none does."""
    return pick_growth(growth_table(items, gate, cache), min_recall)


def pick_growth(rows: Sequence[dict[str, float]], min_recall: float = MIN_RECALL) -> float:
    """The ``grow_to`` that :func:`choose_growth` picks from a :func:`growth_table`."""
    ok = [r for r in rows if r["recall"] >= min_recall]
    best = max(ok, key=lambda r: r["f1"]) if ok else max(rows, key=lambda r: r["recall"])
    return best["grow_to"]


def nested_growth(
    items: Sequence[OutOfFold],
    floors: dict[int, float],
    gates: dict[int, Gate] | None = None,
    levels: dict[int, float] | None = None,
    cache: Cache | None = None,
) -> tuple[list[dict[str, Any]], dict[int, float], int, int]:
    """Nested growth: each fold at its out-of-fold floor (``floors``, from
    :func:`nested_floor`) with its regions grown to the level :func:`choose_growth` picks
    on the other folds (Otsu + floor alone), or to ``levels`` when given; under the gate
    of ``gates`` per fold (Otsu + floor alone when None). Returns ``(records sorted by
    id, level per fold, false alarms, glare-free crops)``."""
    cache = {} if cache is None else cache
    recs: list[dict[str, Any]] = []
    chosen: dict[int, float] = {}
    alarms = n = 0
    for k in sorted({it.fold for it in items}):
        train = at_floor([it for it in items if it.fold != k], floors[k])
        test = at_floor([it for it in items if it.fold == k], floors[k])
        g = chosen[k] = levels[k] if levels is not None else choose_growth(train, cache=cache)
        gate: Sequence[Any] = FLOOR_ONLY if gates is None else gates[k]
        r, fa, m = evaluate(at_growth(test, g), gate, cache)
        recs += r
        alarms += fa
        n += m
    return sorted(recs, key=lambda r: r["id"]), chosen, alarms, n


# the ``gate`` keys of an assembled CV file that hold the out-of-fold floor ``p_min``: the
# one chosen on each fold's other folds, and the one chosen on all folds (the model's)
FLOOR_NESTED_KEY = "cv_floor_p_min_nested_per_fold"
FLOOR_ALL_KEY = "cv_floor_p_min_chosen_on_all_folds"
# ... and the growth level (:func:`nested_growth`), per fold and chosen on all folds
GROW_NESTED_KEY = "cv_floor_grow_to_nested_per_fold"
GROW_ALL_KEY = "cv_floor_grow_to_chosen_on_all_folds"


def gate_key(rule: str = "default", floor: str = "own", checks: str = "all") -> str:
    """The stem of the ``gate`` keys of an assembled CV file that hold the checks chosen by
    ``rule``, at each fold model's own floor or the CV's (``floor``), from ``checks``'s
    grid: ``""``, ``"budget_5pct_"``, ``"cv_floor_"``, ... ``"cv_floor_budget_5pct_white_"``;
    ``+ "chosen_on_all_folds"`` or ``+ "nested_per_fold"`` names the entry."""
    return (
        ("cv_floor_" if floor == "cv" else "")
        + ("budget_5pct_" if rule == "budget" else "")
        + ("white_" if checks == "white" else "")
    )


def decision_from_cv(
    doc: Any,
    base: DecisionConfig,
    rule: str = "default",
    floor: str = "own",
    checks: str = "all",
    source: str = "the file",
    grow: bool = False,
) -> DecisionConfig:
    """``base`` with the checks an assembled CV file (``doc``, the parsed JSON of
    ``python -m lab cv``) chose on all its out-of-fold images: by ``rule`` (see :data:`RULES`),
    at each fold model's own floor (``floor="own"``: ``base.p_min`` is kept) or at the
    floor the CV chose (``"cv"``: its ``p_min`` too), from the whole grid or the
    white-clipping gates (``checks``, see :data:`CHECKS`; ``"white"`` needs ``floor="cv"``);
    ``grow``: also the growth level chosen on all folds (:func:`choose_growth`; needs
    ``floor="cv"``; without it no growth). Raises :class:`ResultsError` (naming
    ``source``) when the file does not hold that choice."""
    if rule not in RULES or floor not in ("own", "cv") or checks not in CHECKS:
        raise ValueError(f"unknown choice rule={rule!r}, floor={floor!r}, checks={checks!r}")
    if checks == "white" and floor == "own":
        raise ResultsError(
            "the white-clipping checks are chosen at the CV's floor only: "
            "use floor='cv' (CLI: --floor cv)"
        )
    if grow and floor == "own":
        raise ResultsError(
            "the growth level is chosen at the CV's floor only: use floor='cv' (CLI: --floor cv)"
        )
    gates = doc.get("gate") if isinstance(doc, dict) else None
    if not isinstance(gates, dict) or "chosen_on_all_folds" not in gates:
        raise ResultsError(f"{source}: not an assembled cross-validation result")
    key = gate_key(rule, floor, checks) + "chosen_on_all_folds"
    if key not in gates:
        what = "white-clipping checks" if checks == "white" else "checks with the CV's floor"
        raise ResultsError(
            f"{source}: no {what} (assembled before they existed); rerun its python -m lab cv "
            "command to reassemble it"
        )
    d = with_gate(base, tuple(gates[key]))
    if floor == "cv":
        d = replace(d, p_min=float(gates[FLOOR_ALL_KEY]))
    if grow:
        if GROW_ALL_KEY not in gates:
            raise ResultsError(
                f"{source}: no growth level (assembled before it existed); rerun its "
                "python -m lab cv command to reassemble it"
            )
        return replace(d, grow_to=float(gates[GROW_ALL_KEY]))
    return replace(d, grow_to=1.0)
