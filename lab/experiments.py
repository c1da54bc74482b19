"""Cross-validation and the representation ablation (docs/DESIGN.md, Evaluation), resumable.

For each fold of ``results/folds.json`` the model is trained on the other folds (its
validation images, used for checkpoint selection and the decision floor, are taken from
those training folds only), then tested on the fold at each mask's native resolution.
Each finished fold is stored at once (``<out>/parts/<combo>/fold_<k>.json``), so a rerun
skips it; an interrupted fold resumes from its last epoch checkpoint under ``work_dir``.
When all folds are done, ``<out>/<combo>.json`` holds the recipe, the decision parameters
and one record per test image.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet import representations as reps
from glaredet.dataset import find_samples, load_folds, load_sample
from glaredet.decision import DecisionConfig, otsu_threshold
from glaredet.errors import DatasetError, GlareDetError
from glaredet.io import write_json
from glaredet.metrics import counts, scores, summarize
from glaredet.modelconfig import ModelConfig
from glaredet.modelio import CONFIG_NAME, WEIGHTS_NAME, read_model_files
from glaredet.training import (
    Prepared,
    TrainConfig,
    checkpoint_progress,
    prepare,
    recipe_identity,
    train_prepared,
)
from lab import selection
from lab.recipes import recipe, recipe_path

__all__ = [
    "ALL_COMBOS",
    "BASELINES",
    "check_same_recipe",
    "combo_name",
    "fold_dir",
    "has_model",
    "recipe_doc",
    "run_baseline",
    "run_cv",
    "run_ensemble_cv",
]

ALL_COMBOS: tuple[tuple[str, ...], ...] = tuple(
    c for r in range(1, 5) for c in itertools.combinations(reps.NAMES, r)
)
BASELINES: dict[str, str] = {
    "baseline-photometric-otsu": "Otsu on the photometric map I_G (mean of its channels)",
    "baseline-v240": "V = max(R, G, B) >= 240",
}
PROTOCOL = "8-fold CV over results/folds.json; per-image metrics at native mask resolution"


def combo_name(names: Sequence[str] | str) -> str:
    """``("photometric", "rgb") -> "rgb+photometric"`` (canonical order)."""
    return "+".join(reps.canonical(names))


def _image_record(
    sample_id: str, fold: int, pred_by_rule: dict[str, np.ndarray], truth: np.ndarray
) -> dict[str, Any]:
    rec: dict[str, Any] = {"id": sample_id, "fold": fold}
    for rule, pred in pred_by_rule.items():
        c = counts(pred, truth)
        entry = {**{k: round(v, 6) for k, v in scores(c).items()}, **c.to_dict()}
        if rule == "default":
            rec.update(entry)
        else:
            rec[rule] = entry
    return rec


def fold_dir(work_dir: str | os.PathLike[str], recipe_name: str, combo: str, k: int) -> Path:
    """Where :func:`run_cv` keeps fold ``k``'s model of ``combo`` under ``recipe_name`` (and
    where :func:`run_ensemble_cv` reads it)."""
    return Path(work_dir) / recipe_name / combo / f"fold_{k}"


def kept_dir(keep_dir: str | os.PathLike[str], recipe_name: str, combo: str, k: int) -> Path:
    """Where :func:`keep_model` keeps fold ``k``'s finished model (laid out as the work
    folder: ``keep_dir/<recipe>/<combo>/fold_<k>``)."""
    return fold_dir(keep_dir, recipe_name, combo, k)


def keep_model(model_dir: Path, target: Path) -> None:
    """Copy a finished fold's model (its config and weights, not its checkpoint) to
    ``target``, a committed folder: a fresh checkout has no ``runs/``, and the out-of-fold
    scoring and the students' teachers need every fold's model. The files are written
    atomically, the weights before the config (:func:`has_model` looks for both)."""
    from glaredet.io import atomic_open

    target.mkdir(parents=True, exist_ok=True)
    for name in (WEIGHTS_NAME, CONFIG_NAME):
        with atomic_open(target / name) as f:
            f.write((model_dir / name).read_bytes())


def finished_model(
    work_dir: str | os.PathLike[str],
    keep_dir: str | os.PathLike[str] | None,
    recipe_name: str,
    combo: str,
    k: int,
) -> Path | None:
    """Fold ``k``'s finished model: in the work folder, else among the kept ones
    (:func:`keep_model`); None when neither holds it."""
    dirs = [fold_dir(work_dir, recipe_name, combo, k)]
    if keep_dir is not None:
        dirs.append(kept_dir(keep_dir, recipe_name, combo, k))
    return next((d for d in dirs if has_model(d)), None)


def has_model(path: Path) -> bool:
    """Whether a fold's training finished there: its model's config and weights exist,
    and its checkpoint, where there is one, has run all of the recipe's epochs (a training
    stopped part of the way leaves its best model so far)."""
    if not ((path / CONFIG_NAME).is_file() and (path / WEIGHTS_NAME).is_file()):
        return False
    progress = checkpoint_progress(path)
    return progress is None or progress[0] >= progress[1]


def _fold_summaries(parts: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each fold's record without its per-image list, in fold order."""
    return [
        {k: v for k, v in p.items() if k != "images"}
        for p in sorted(parts, key=lambda p: p["fold"])
    ]


def _assemble(
    out: Path, combo: str, parts: list[dict[str, Any]], meta: dict[str, Any]
) -> dict[str, Any]:
    images = sorted((r for p in parts for r in p["images"]), key=lambda r: r["id"])
    doc = {
        **meta,
        "combo": combo,
        "folds": _fold_summaries(parts),
        "summary": {
            "default": summarize(images),
            **{
                rule: summarize(images, key=rule)
                for rule in ("otsu", "fixed_0.5")
                if images and rule in images[0]
            },
        },
        "images": images,
    }
    write_json(out / f"{combo}.json", doc)
    return doc


def run_cv(
    data_dir: str | os.PathLike[str],
    representations: Sequence[str] | str,
    recipe_name: str = "ablation",
    folds_path: str | os.PathLike[str] = "results/folds.json",
    out_dir: str | os.PathLike[str] = "results/cv",
    work_dir: str | os.PathLike[str] = "runs/cv",
    only_folds: Sequence[int] | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    prepared: list[Prepared] | None = None,
    model_override: ModelConfig | None = None,
    train_override: TrainConfig | None = None,
    threads: int | None = None,
    extra_sources: str | os.PathLike[str] | None = None,
    keep_dir: str | os.PathLike[str] | None = None,
) -> dict[str, Any] | None:
    """Cross-validate one representation combination; returns the assembled document
    when every fold is done (else None, after finishing the folds asked for).

    ``extra_sources``: a manifest whose training sources (all but the release itself:
    boxes, glare-free frames, other masks) join every fold's training; the folds and the
    scoring stay the release's.

    ``keep_dir``: a committed folder that keeps each finished fold's model
    (:func:`keep_model`), so that a CV longer than one session's ``runs/`` survives; the
    models are looked up under ``work_dir`` first, then there.

    The out-of-fold scoring needs every fold's model under ``work_dir`` or ``keep_dir``; a
    fresh checkout holds the fold records (committed) but not ``runs/``. Without
    ``only_folds`` the lost models are retrained (and their records rewritten from them);
    with it only those of the folds asked for, and the document waits (None) for the
    others."""
    model, tcfg = recipe(recipe_name, representations)
    model = model_override or model
    tcfg = train_override or tcfg
    if threads is not None:
        tcfg = replace(tcfg, threads=threads)
    combo = combo_name(model.representations)
    out = Path(out_dir)
    parts_dir = out / "parts" / combo
    say = log or (lambda s: None)
    folds = load_folds(folds_path)
    samples = {s.id: s for s in find_samples(data_dir) if s.complete}
    missing = sorted(set().union(*folds) - set(samples))
    if missing:
        raise DatasetError(f"{data_dir}: fold ids without a complete pair: {missing[:5]}")
    todo = [k for k in range(len(folds)) if only_folds is None or k in only_folds]
    extras, extra_names = _extra_samples(extra_sources, model, tcfg, progress)
    identity = {"model": model.to_dict(), "train": tcfg.identity()}
    if extra_names:
        identity["extra_sources"] = extra_names
    check_same_recipe(out / f"{combo}.json", identity)
    for stored in sorted(parts_dir.glob("fold_*.json")) if parts_dir.exists() else []:
        check_same_recipe(stored, identity)
    recorded = {k for k in range(len(folds)) if (parts_dir / f"fold_{k}.json").exists()}
    pending = [k for k in todo if k not in recorded]
    if len(recorded | set(pending)) == len(folds):
        # every fold will have its record: the out-of-fold scoring needs every fold's model,
        # and a fresh checkout has the records (committed) but not the models (runs/)
        lost = [
            k
            for k in sorted(recorded)
            if finished_model(work_dir, keep_dir, recipe_name, combo, k) is None
        ]
    else:
        lost = []
    # folds not asked for are left as they are: their lost models are not retrained, and
    # the out-of-fold scoring waits for them (below)
    unscored = [k for k in lost if k not in todo]
    lost = [k for k in lost if k in todo]
    if (pending or lost) and prepared is None:
        ids = sorted(set().union(*folds))
        prepared = prepare([samples[i] for i in ids], model.input_size, progress=progress)
    by_id = {p.id: p for p in prepared or []}
    for k in lost:
        say(
            f"{combo} fold {k}: its record is stored but its model is not under {work_dir} "
            "(a fresh checkout?); retraining it for the out-of-fold scoring, and its record "
            "is rewritten from the new model"
        )

    @functools.cache
    def at_size(size: int) -> list[Prepared]:
        """Every sample (the release's and the extra sources') at a teacher's input size,
        prepared once for all folds: a fold's teachers read its training samples among
        them (:func:`glaredet.distill.teacher_maps`)."""
        release = prepare([samples[i] for i in sorted(set().union(*folds))], size, progress)
        sized = replace(model, input_size=size)
        return release + _extra_samples(extra_sources, sized, tcfg, progress)[0]

    for k in sorted(set(pending) | set(lost)):
        t0 = time.perf_counter()
        test_ids = sorted(folds[k])
        train_ids = sorted(i for j, f in enumerate(folds) if j != k for i in f)
        assert not set(test_ids) & set(train_ids), "a test image is in the training set"
        say(f"{combo} fold {k}: train {len(train_ids)}, test {len(test_ids)}")
        teachers = fold_teachers(tcfg, work_dir, combo, k, test_ids, keep_dir)
        start = fold_init(tcfg, work_dir, combo, k, test_ids, keep_dir)
        res = train_prepared(
            [by_id[i] for i in train_ids] + extras,
            model,
            tcfg,
            fold_dir(work_dir, recipe_name, combo, k),
            resume=True,
            progress=progress,
            log=say,
            teacher_dirs=teachers,
            teacher_data=at_size,
            init=start,
        )
        files = read_model_files(res.out_dir)
        val_ids = set(files.training.get("val_ids", []))
        assert not val_ids & set(test_ids), "a test image was used for validation"
        items = selection.collect(samples, [test_ids], [res.out_dir], progress=progress)
        items = [replace(it, fold=k) for it in items]  # collect numbers its folds from 0
        images, fa, n = selection.evaluate(items, None)
        part = {
            "fold": k,
            "recipe": identity,
            "test_ids": test_ids,
            "best_epoch": res.best_epoch,
            "val_f1": res.best_val_f1 if math.isfinite(res.best_val_f1) else None,
            "decision": files.decision.to_dict(),
            "seconds": round(time.perf_counter() - t0, 1),
            "images": images,
        }
        if keep_dir is not None:
            keep_model(res.out_dir, kept_dir(keep_dir, recipe_name, combo, k))
        write_json(parts_dir / f"fold_{k}.json", part)
        f1 = float(np.mean([r["f1"] for r in images]))
        say(f"{combo} fold {k} done: mean F1 {f1:.4f}, false alarms {fa}/{n} ({part['seconds']} s)")
    done = sorted(parts_dir.glob("fold_*.json")) if parts_dir.exists() else []
    if keep_dir is not None:  # folds trained before --keep was given are kept too
        for k in range(len(folds)):
            work, kept = (
                fold_dir(work_dir, recipe_name, combo, k),
                kept_dir(keep_dir, recipe_name, combo, k),
            )
            if (parts_dir / f"fold_{k}.json").exists() and has_model(work) and not has_model(kept):
                keep_model(work, kept)
    if len(done) < len(folds):
        return None
    if unscored:
        say(
            f"{combo}: every fold has its record, but the models of folds {unscored} are not "
            f"under {work_dir}{'' if keep_dir is None else ' or ' + str(keep_dir)}; the "
            "out-of-fold scoring needs them: rerun without --folds (or with them) to retrain "
            "them and assemble the file"
        )
        return None
    parts = [json.loads(p.read_text()) for p in done]
    fold_dirs = [
        finished_model(work_dir, keep_dir, recipe_name, combo, k)
        or fold_dir(work_dir, recipe_name, combo, k)
        for k in range(len(folds))
    ]
    say(f"{combo}: all folds trained; scoring out of fold and choosing the decision's gate")
    items = selection.collect(samples, folds, fold_dirs, progress=progress)
    meta = {
        "recipe_name": recipe_name,
        "recipe_file": recipe_path(recipe_name),
        "model": model.to_dict(),
        "train": tcfg.to_dict(),
        "protocol": PROTOCOL,
        "decisions": DECISIONS,
        **({"extra_sources": extra_names} if extra_names else {}),
    }
    return _assemble_cv(out, combo, parts, items, meta)


def _extra_samples(
    manifest: str | os.PathLike[str] | None,
    model: ModelConfig,
    train: TrainConfig,
    progress: bool,
) -> tuple[list[Prepared], dict[str, int]]:
    """The training samples of a manifest's sources other than the release (none without
    a manifest), and how many frames each source gave."""
    if manifest is None:
        return [], {}
    from glaredet.sources import read_manifest
    from glaredet.training.frames import prepare_sources, training_reports

    release = [s.name for s in read_manifest(manifest) if s.kind == "release"]
    reports = training_reports(manifest, leave_out=release)
    extras = prepare_sources(
        reports, model.input_size, train.box_margin, train.glare_classes, progress=progress
    )
    names = {r.name: sum(p.id.startswith(r.name + "/") for p in extras) for r in reports}
    return extras, names


def fold_teachers(
    train: TrainConfig,
    work_dir: str | os.PathLike[str],
    combo: str,
    k: int,
    test_ids: Sequence[str],
    keep_dir: str | os.PathLike[str] | None = None,
) -> list[Path]:
    """The fold-``k`` models of the recipes ``train.teachers`` names (empty without
    distillation): trained, by :func:`run_cv` with the same ``work_dir`` (or kept in
    ``keep_dir``), on the same training folds, so no teacher has seen a test image. A
    teacher is the model of the student's representations ``combo`` where that recipe has
    one, else the model of the teacher recipe's own representations (a student may read
    fewer: :mod:`glaredet.distill`). Raises :class:`GlareDetError` when one is not there,
    or when one held out a test image for validation (another fold file)."""
    return [
        _fold_model(t, work_dir, keep_dir, _teacher_combo(t, work_dir, keep_dir, combo, k), k,
                    test_ids, "teacher model", "teach")
        for t in train.teacher_recipes
    ]  # fmt: skip


def _teacher_combo(
    teacher: str,
    work_dir: str | os.PathLike[str],
    keep_dir: str | os.PathLike[str] | None,
    combo: str,
    k: int,
) -> str:
    """The representations whose fold-``k`` model of recipe ``teacher`` teaches a student
    of ``combo``: ``combo`` itself when that model exists, else the recipe's own."""
    if finished_model(work_dir, keep_dir, teacher, combo, k) is not None:
        return combo
    return combo_name(recipe(teacher)[0].representations)


def fold_init(
    train: TrainConfig,
    work_dir: str | os.PathLike[str],
    combo: str,
    k: int,
    test_ids: Sequence[str],
    keep_dir: str | os.PathLike[str] | None = None,
) -> Path | None:
    """The fold-``k`` model of ``train.init_recipe`` that the fold's training starts from
    (None without one), found as :func:`fold_teachers` finds teachers."""
    if not train.init_recipe:
        return None
    return _fold_model(
        train.init_recipe, work_dir, keep_dir, combo, k, test_ids, "model to start from", "start"
    )


def _fold_model(
    recipe_name: str,
    work_dir: str | os.PathLike[str],
    keep_dir: str | os.PathLike[str] | None,
    combo: str,
    k: int,
    test_ids: Sequence[str],
    what: str,
    role: str,
) -> Path:
    """Fold ``k``'s finished model of ``recipe_name`` for another recipe's fold (a teacher,
    a start); raises :class:`GlareDetError` when there is none, and asserts that it
    validated on no test image."""
    d = finished_model(work_dir, keep_dir, recipe_name, combo, k)
    if d is None:
        raise GlareDetError(
            f"no {what} at {fold_dir(work_dir, recipe_name, combo, k)}: run `python -m lab "
            f"cv --recipe {recipe_name} --representations {combo.replace('+', ',')} --work "
            f"{work_dir}` first (its folds {role} this recipe's)"
        )
    seen = set(read_model_files(d).training.get("val_ids", [])) & set(test_ids)
    assert not seen, f"{what} {d} validated on test images {sorted(seen)[:3]}"
    return d


def run_ensemble_cv(
    data_dir: str | os.PathLike[str],
    members: Sequence[tuple[str, Sequence[str] | str]],
    folds_path: str | os.PathLike[str] = "results/folds.json",
    out_dir: str | os.PathLike[str] = "results/cv_ensemble",
    work_dir: str | os.PathLike[str] = "runs/cv",
    name: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    keep_dir: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Score an ensemble of cross-validated models without training: each ``(recipe,
    representations)`` member's fold models (``work_dir/<recipe>/<combo>/fold_<k>``, left
    by :func:`run_cv` with the same ``work_dir``, or kept in ``keep_dir``) predict their
    fold's test images, the probabilities are averaged (:func:`lab.selection.average`) and
    scored like :func:`run_cv`'s (nested choice of the checks). Writes ``out_dir/<name>.json``."""
    say = log or (lambda s: None)
    folds = load_folds(folds_path)
    samples = {s.id: s for s in find_samples(data_dir) if s.complete}
    found: list[tuple[str, str, dict[str, Any], list[Path]]] = []  # recipe, combo, model, dirs
    for recipe_name, representations in members:
        model, _ = recipe(recipe_name, representations)
        combo = combo_name(model.representations)
        kept = [
            finished_model(work_dir, keep_dir, recipe_name, combo, k) for k in range(len(folds))
        ]
        absent = [
            str(fold_dir(work_dir, recipe_name, combo, k)) for k, d in enumerate(kept) if d is None
        ]
        dirs = [d for d in kept if d is not None]
        if absent:
            raise GlareDetError(
                f"no fold model at {absent[0]}: run `python -m lab cv --recipe {recipe_name} "
                f"--representations {','.join(model.representations)} --work {work_dir}` first"
            )
        found.append((recipe_name, combo, model.to_dict(), dirs))
    name = name or "ensemble-" + "-".join(f"{r}.{c}" for r, c, _, _ in found)
    say(f"{name}: predicting out of fold with " + ", ".join(f"{r} {c}" for r, c, _, _ in found))
    outs = selection.collect_members(samples, folds, [d for *_, d in found], progress=progress)
    items = selection.average(outs)
    say(f"{name}: scoring out of fold and choosing the decision's gate")
    meta = {
        "recipe_name": "+".join(sorted({r for r, _, _, _ in found})),
        "members": [{"recipe": r, "combo": c, "model": m} for r, c, m, _ in found],
        "protocol": PROTOCOL,
        "decisions": {
            **DECISIONS,
            "ensemble": "the mean of the members' probabilities; p_min the mean of theirs",
        },
    }
    return _assemble_cv(Path(out_dir), name, [], items, meta)


def recipe_doc(recipe_name: str, representations: Sequence[str] | str) -> dict[str, Any]:
    """What identifies a recipe's results: the model config and the training config."""
    model, tcfg = recipe(recipe_name, representations)
    return {"model": model.to_dict(), "train": tcfg.identity()}


def check_same_recipe(path: Path, recipe_doc: dict[str, Any]) -> None:
    """Refuse to reuse stored results made with another recipe (older parts without a
    recorded recipe are taken as they are)."""
    if not path.exists():
        return
    doc = json.loads(path.read_text())
    stored = doc.get("recipe") or (
        {"model": doc["model"], "train": doc["train"]}
        if "model" in doc and "train" in doc
        else None
    )
    if stored is not None and (
        stored["model"] != recipe_doc["model"]
        or recipe_identity(stored["train"]) != recipe_identity(recipe_doc["train"])
    ):
        raise GlareDetError(
            f"{path} was made with another recipe; use another --out or remove it to redo it"
        )


DECISIONS = {
    "default": "otsu+floor + washed-out check; p_min tuned on validation images of the "
    "training folds; min_area, min_saturated and the washed-out definition chosen by nested "
    "CV maximising mean F1 minus the false-alarm rate on glare-free crops",
    "budget_5pct": "as default, but the nested choice takes the best F1 among gates with "
    "<= 5% false alarms on glare-free crops",
    "floor_only": "otsu+floor, p_min as default, min_area 0.002, no washed-out check",
    "otsu": "plain Otsu (the paper's)",
    "fixed_0.5": "probability >= 0.5",
    "frame_score": "(models with a learned frame score) each fold's decision as trained: the "
    "score decides has_glare, the mask is its Otsu + floor cut; every other rule sets the "
    "score aside",
    "cv_floor": "otsu+floor as floor_only, but p_min chosen by nested CV (on the other "
    "folds' out-of-fold images, best mean F1) instead of on each model's validation images",
    "default_cv_floor": "as default, but p_min chosen by nested CV as cv_floor and the "
    "checks chosen (nested) at that floor",
    "budget_5pct_cv_floor": "as budget_5pct, with p_min chosen as cv_floor",
    "default_white_cv_floor": "as default_cv_floor, with the checks chosen from the "
    "white-clipping gates only (washed out where min(R, G, B) clips)",
    "budget_5pct_white_cv_floor": "as budget_5pct_cv_floor, with the checks chosen from "
    "the white-clipping gates only",
    "cv_floor_grow": "as cv_floor, with the found regions grown to a lower level "
    "(grow_to) chosen by nested CV: the best mean F1 among levels whose mean recall on the "
    f"other folds reaches {selection.MIN_RECALL}",
    "default_white_cv_floor_grow": "as default_white_cv_floor, with the found regions "
    "grown to the level of cv_floor_grow",
}


def _assemble_cv(
    out: Path, combo: str, parts: list[dict[str, Any]], items: list[Any], meta: dict[str, Any]
) -> dict[str, Any]:
    cache: selection.Cache = {}
    # Models with a learned frame score: "frame_score" scores each fold's decision with its
    # score deciding; every other rule scores the masks without it (a frame the score
    # calls clear would otherwise count as F1 0 in the pixel rules), as for models without.
    scored = [it for it in items if it.base.frame_score is not None]
    by_score = selection.evaluate(items, None) if scored else None
    items = [without_score(it) for it in items]
    default, gates, fa, n = selection.nested(items, cache)
    budget, budget_gates, bfa, bn = selection.nested(items, cache, rule="budget")
    cv_floor, floors, _, cfa, cn = selection.nested_floor(items, cache)
    # the checks chosen at the CV's floor, per rule and grid: records and their gates
    at_cv_floor = [(r, c) for c in ("all", "white") for r in selection.RULES]
    cv_rules: dict[tuple[str, str], tuple[list[dict[str, Any]], dict[int, Any], int, int]] = {}
    for r, c in at_cv_floor:
        recs, _, per_fold, a, m = selection.nested_floor(items, cache, r, selection.CHECKS[c])
        cv_rules[r, c] = (recs, per_fold, a, m)
    grown, levels, gfa, gn = selection.nested_growth(items, floors, cache=cache)
    white_gates = cv_rules["default", "white"][1]
    grown_white = selection.nested_growth(items, floors, white_gates, levels, cache)
    others = {
        "budget_5pct": (budget, bfa, bn),
        "floor_only": selection.evaluate(items, selection.FLOOR_ONLY),
        "otsu": selection.evaluate(items, DecisionConfig("otsu")),
        "fixed_0.5": selection.evaluate(items, DecisionConfig("fixed", p_min=0.5, min_area=0.0)),
        "cv_floor": (cv_floor, cfa, cn),
        **{
            ("default" if r == "default" else "budget_5pct")
            + ("_white" if c == "white" else "")
            + "_cv_floor": (recs, a, m)
            for (r, c), (recs, _, a, m) in cv_rules.items()
        },
        "cv_floor_grow": (grown, gfa, gn),
        "default_white_cv_floor_grow": (grown_white[0], *grown_white[2:]),
        **({"frame_score": by_score} if by_score is not None else {}),
    }
    by_rule = {r: {x["id"]: x for x in recs} for r, (recs, _, _) in others.items()}
    keep = ("precision", "recall", "f1", "accuracy", "iou", "tp", "fp", "fn", "tn", "false_alarms")
    images = []
    for rec in default:
        images.append({**rec, **{r: {k: by_rule[r][rec["id"]][k] for k in keep} for r in others}})
    gate_all, table = selection.choose_gate(items, cache)
    budget_all, _ = selection.choose_gate(items, cache, rule="budget")
    p_all = selection.choose_floor(items, cache)
    at_p = selection.at_floor(items, p_all)
    cv_gate_entries: dict[str, Any] = {}
    for r, c in at_cv_floor:
        stem = selection.gate_key(r, "cv", c)
        cv_gate_entries[stem + "nested_per_fold"] = {
            str(k): list(v) for k, v in cv_rules[r, c][1].items()
        }
        chosen, _ = selection.choose_gate(at_p, cache, r, selection.CHECKS[c])
        cv_gate_entries[stem + "chosen_on_all_folds"] = list(chosen)
    cv_gate_entries[selection.GROW_NESTED_KEY] = {str(k): v for k, v in levels.items()}
    grow_table = selection.growth_table(at_p, cache=cache)
    cv_gate_entries[selection.GROW_ALL_KEY] = selection.pick_growth(grow_table)
    cv_gate_entries["cv_floor_grow_table_all_folds"] = grow_table
    false_alarms = {
        "default": fa / n if n else 0.0,
        **{r: (a / m if m else 0.0) for r, (_, a, m) in others.items()},
    }
    doc = {
        **meta,
        "combo": combo,
        "folds": _fold_summaries(parts),
        "gate": {
            "fields": [
                "min_area",
                "min_saturated",
                "saturation_channel",
                "saturation_level",
                "max_surround",
            ],
            "nested_per_fold": {str(k): list(v) for k, v in gates.items()},
            "chosen_on_all_folds": list(gate_all),
            "budget_5pct_nested_per_fold": {str(k): list(v) for k, v in budget_gates.items()},
            "budget_5pct_chosen_on_all_folds": list(budget_all),
            "table_all_folds": table,
            selection.FLOOR_NESTED_KEY: {str(k): v for k, v in floors.items()},
            selection.FLOOR_ALL_KEY: p_all,
            **cv_gate_entries,
        },
        "glare_free_crops": n,
        "false_alarm_rate": false_alarms,
        "summary": {"default": summarize(images), **{r: summarize(images, key=r) for r in others}},
        "images": images,
    }
    write_json(out / f"{combo}.json", doc)
    return doc


def without_score(it: selection.OutOfFold) -> selection.OutOfFold:
    """An out-of-fold item decided by the hand-set checks, its model's frame score set
    aside (:func:`glaredet.decision.with_frame_rule`, ``"checks"``)."""
    from glaredet.decision import with_frame_rule

    return replace(it, base=with_frame_rule(it.base, "checks"))


def baseline_mask(image: np.ndarray, name: str) -> np.ndarray:
    """Learning-free baselines: ``(H, W, 3) uint8 -> (H, W) bool``.

    - ``baseline-photometric-otsu``: Otsu on the photometric map I_G (mean of its three
      channels), the Andalibi-Chandler idea the paper reviews;
    - ``baseline-v240``: V = max(R, G, B) >= 240.
    """
    if name == "baseline-v240":
        return np.asarray(reps.value_channel(image) >= 240)
    if name == "baseline-photometric-otsu":
        g = reps.photometric(image).mean(axis=2)
        return np.asarray(g > otsu_threshold(g))
    raise ValueError(f"unknown baseline {name!r}; valid: {', '.join(BASELINES)}")


def run_baseline(
    data_dir: str | os.PathLike[str],
    name: str,
    folds_path: str | os.PathLike[str] = "results/folds.json",
    out_dir: str | os.PathLike[str] = "results/cv",
    progress: bool = True,
) -> dict[str, Any]:
    """A learning-free baseline under the same protocol (every image tested once, native size)."""
    import warnings

    from tqdm import tqdm

    folds = load_folds(folds_path)
    samples = {s.id: s for s in find_samples(data_dir) if s.complete}
    parts = []
    for k, f in enumerate(folds):
        images = []
        for i in tqdm(sorted(f), desc=f"{name} fold {k}", disable=not progress, leave=False):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                image, truth = load_sample(samples[i])
            images.append(_image_record(i, k, {"default": baseline_mask(image, name)}, truth))
        parts.append({"fold": k, "images": images})
    meta = {
        "recipe_name": name,
        "protocol": PROTOCOL + "; no training",
        "decisions": {"default": BASELINES[name]},
    }
    return _assemble(Path(out_dir), name, parts, meta)
