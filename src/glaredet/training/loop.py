"""The training loop: one epoch, the schedule, and :func:`train` / :func:`train_prepared`.

Every epoch draws its shuffling and augmentation from a generator seeded by ``(seed,
epoch)``, and the checkpoint written after every epoch holds the weights, the optimizer
state, the history and the epoch in one safetensors file (written atomically), so
``resume`` continues an interrupted run (``kill -9`` included) losing at most the epoch in
progress, and 2 epochs in one go give the same weights as 1 epoch + resume + 1 epoch.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.backbone import LiteEncoder, load_imagenet_weights
from glaredet.dataset import find_samples, mask_style
from glaredet.decision import DecisionConfig
from glaredet.distill import LoadAt, teacher_maps
from glaredet.errors import DatasetError, GlareDetError
from glaredet.losses import box_peak_loss, overlap_loss, soft_bce, training_loss, weighted_bce
from glaredet.model import ModelConfig, build_model
from glaredet.modelio import load_network, read_model_files, save_model, set_decision
from glaredet.sources.manifest import is_manifest
from glaredet.training.augment import Batch, augmenter, make_batch
from glaredet.training.blend import blend_weights
from glaredet.training.checkpoints import (
    CHECKPOINT_NAME,
    WeightAverage,
    load_checkpoint,
    save_checkpoint,
)
from glaredet.training.config import TrainConfig, recipe_trajectory
from glaredet.training.data import (
    Prepared,
    prepare,
    share_of_ids,
    split_grouped,
    split_ids,
    taught,
)
from glaredet.training.frames import prepare_sources, training_reports
from glaredet.training.provenance import lineage
from glaredet.training.validate import (
    TRAIN_DECISION,
    fit_frame_decision,
    predict_probabilities,
    tune_decision,
)

__all__ = ["TrainResult", "lr_at", "train", "train_prepared"]


def loss_of(logits: Any, batch: Batch, train: TrainConfig) -> Any:
    """The recipe's loss of one batch (tensors as :class:`Batch` holds them): the mask loss
    with its overlap term, plus the distillation term where the recipe distils; a batch
    with box crops leaves their boxes' surround out of the cross-entropy, takes the overlap
    term over the crops with a full mask only, and adds the box term."""
    import torch

    target = torch.from_numpy(batch.y)
    if batch.box_ids is None or batch.known is None or batch.dense is None:
        value = training_loss(
            logits,
            target,
            train.loss,
            train.pos_weight,
            train.dice_weight,
            train.thin_weight,
            train.edge_weight,
        )
    else:
        known = torch.from_numpy(batch.known)
        value = weighted_bce(
            logits, target, train.pos_weight, train.thin_weight, train.edge_weight, known
        )
        dense = torch.from_numpy(batch.dense)
        if bool(dense.any()):
            value = value + train.dice_weight * overlap_loss(
                logits[dense], target[dense], train.loss
            )
        box_ids = torch.from_numpy(batch.box_ids)
        value = value + train.box_weight * box_peak_loss(logits, box_ids, train.box_share)
    if batch.soft is not None and train.distill_weight > 0:
        value = value + train.distill_weight * soft_bce(logits, torch.from_numpy(batch.soft))
    return value


def _start_pretrained(network: Any) -> int:
    """Fill every ImageNet-pretrained encoder of ``network`` (:class:`LiteEncoder`) with
    its ImageNet weights; the number of tensors copied (0 for a network without one)."""
    return sum(load_imagenet_weights(m) for m in network.modules() if isinstance(m, LiteEncoder))


def optimizer_for(network: Any, train: TrainConfig) -> Any:
    """AdamW over ``network``: one group at ``lr``, and where the network has pretrained
    encoders a second group of their pretrained weights at ``lr * encoder_lr`` (each group's
    ``lr_scale``, which the schedule multiplies)."""
    import torch

    own = [
        p
        for m in network.modules()
        if isinstance(m, LiteEncoder)
        for p in m.pretrained_parameters()
    ]
    ids = {id(p) for p in own}
    groups = [{"params": [p for p in network.parameters() if id(p) not in ids], "lr_scale": 1.0}]
    if own:
        groups.append({"params": own, "lr_scale": train.encoder_lr})
    return torch.optim.AdamW(groups, lr=train.lr, weight_decay=train.weight_decay)


def lr_at(step: int, total: int, train: TrainConfig) -> float:
    """Learning rate at ``step`` of ``total``: linear warm-up (5%), then cosine to 2% of it."""
    warm = max(1, int(0.05 * total))
    if step < warm:
        return train.lr * (step + 1) / warm
    t = (step - warm) / max(1, total - warm)
    return train.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, t))))


@dataclass
class TrainResult:
    """Where the model went and how training went."""

    out_dir: Path
    best_epoch: int
    best_val_f1: float
    decision: DecisionConfig
    history: list[dict[str, float]] = field(default_factory=list)


def _one_epoch(
    network: Any,
    optimizer: Any,
    data: Sequence[Prepared],
    model: ModelConfig,
    train: TrainConfig,
    epoch: int,
    aug: Any,
    progress: bool,
    average: WeightAverage | None = None,
    soft: Mapping[str, np.ndarray] | None = None,
) -> float:
    import torch
    from tqdm import tqdm

    rng = np.random.default_rng([train.seed, epoch])
    aug.set_random_seed(int(rng.integers(2**31)))
    torch.manual_seed(int(rng.integers(2**31)))
    pool = epoch_pool(data, train.mask_repeats)
    order = pool[rng.permutation(len(pool))]
    steps = math.ceil(len(order) / train.batch_size)
    total = steps * train.epochs
    network.train()
    losses = []
    bar = tqdm(
        range(steps),
        desc=f"epoch {epoch + 1}/{train.epochs}",
        unit="batch",
        leave=False,
        disable=not progress,
    )
    for b in bar:
        idx = order[b * train.batch_size : (b + 1) * train.batch_size]
        if len(idx) < 2 and len(order) >= 2:  # batch norm needs 2+ samples
            idx = np.concatenate([idx, order[:1]])
        batch = make_batch([data[i] for i in idx], model, train, aug, rng, soft)
        for g in optimizer.param_groups:
            g["lr"] = lr_at(epoch * steps + b, total, train) * g.get("lr_scale", 1.0)
        optimizer.zero_grad(set_to_none=True)
        xt = torch.from_numpy(batch.x)
        if train.channels_last:
            xt = xt.contiguous(memory_format=torch.channels_last)
        loss = loss_of(network(xt), batch, train)
        loss.backward()
        optimizer.step()
        if average is not None:
            average.update(network)
        losses.append(float(loss.detach()))
        bar.set_postfix(loss=f"{np.mean(losses):.4f}")
    return float(np.mean(losses))


def epoch_pool(data: Sequence[Prepared], mask_repeats: int) -> np.ndarray:
    """``(n,) intp``: the indices into ``data`` that one epoch draws, each once and each
    masked frame ``mask_repeats`` times in all (:attr:`TrainConfig.mask_repeats`), before
    shuffling. With 1: ``arange(len(data))``."""
    every = np.arange(len(data))
    masked = np.flatnonzero([d.kind == "mask" for d in data]).astype(every.dtype)
    return np.concatenate([every, *[masked] * (mask_repeats - 1)])


def _taking_part(
    data: Sequence[Prepared],
    train: TrainConfig,
    val_ids: Sequence[str] | None,
    say: Callable[[str], None],
) -> tuple[list[Prepared], list[str] | None]:
    """The samples that take part (``drop_red_masks``, ``train_share``) and the asked
    validation ids among them."""
    kept = list(data)
    wanted = list(val_ids) if val_ids is not None else None
    if train.drop_red_masks:
        red = {d.id for d in kept if mask_style(d.white_share) == "red"}
        kept = [d for d in kept if d.id not in red]
        wanted = [i for i in wanted if i not in red] if wanted is not None else None
        say(f"drop_red_masks: left out {len(red)} images with red masks: {', '.join(sorted(red))}")
    if train.train_share < 1.0:
        share = set(share_of_ids([d.id for d in kept], train.train_share, train.seed))
        left = len(kept) - len(share)
        kept = [d for d in kept if d.id in share]
        wanted = [i for i in wanted if i in share] if wanted is not None else None
        say(f"train_share {train.train_share:g}: {len(kept)} images take part, {left} left out")
    if len(kept) < 2:
        raise DatasetError(f"need at least 2 training images, got {len(kept)}")
    return kept, wanted


def _split_validation(
    data: Sequence[Prepared], train: TrainConfig, val_ids: Sequence[str] | None
) -> tuple[list[Prepared], list[Prepared], list[str]]:
    """``(training samples, validation samples, validation ids)``: a seeded share of
    ``data`` (whole groups of each kind of label where the samples have groups), or exactly
    ``val_ids``."""
    by_id = {d.id: d for d in data}
    if val_ids is None and not any(d.group for d in data):  # a dataset folder, as always
        train_ids, held = split_ids(list(by_id), train.val_fraction, train.seed)
    elif val_ids is None:  # a manifest's sources: whole groups of every kind of label
        train_ids, held = split_grouped(data, train.val_fraction, train.seed)
    else:
        held = sorted(set(val_ids))
        absent = [i for i in held if i not in by_id]
        if absent:
            raise DatasetError(
                f"validation ids not among the training images: {absent[:5]}; "
                "hold out only images of this dataset"
            )
        train_ids = [i for i in sorted(by_id) if i not in set(held)]
        if not train_ids:
            raise DatasetError("every image is a validation image; nothing left to train on")
    return [by_id[i] for i in train_ids], [by_id[i] for i in held], held


def _teachers(
    tr: Sequence[Prepared],
    model: ModelConfig,
    train: TrainConfig,
    teacher_dirs: Sequence[str | os.PathLike[str]] | None,
    progress: bool,
    load_at: LoadAt | None = None,
    needed: bool = True,
) -> dict[str, np.ndarray] | None:
    """The teachers' maps of the training images when the recipe distils (and ``needed``:
    epochs remain), else None; refuses teachers the recipe does not ask for, and a wrong
    number of them. ``load_at``: the training's samples at another input size, for
    teachers of another size (:func:`glaredet.distill.teacher_maps`)."""
    if train.distill_weight <= 0:
        if teacher_dirs:
            raise GlareDetError(
                "teacher models were given but the recipe does not distil (distill_weight 0); "
                "use a recipe with teachers"
            )
        return None
    names = ", ".join(train.teacher_recipes)
    if not teacher_dirs:
        raise GlareDetError(
            f"the recipe learns from teachers ({names}): give their trained models "
            "(glaredet train --teacher DIR, one per teacher)"
        )
    if len(teacher_dirs) != len(train.teacher_recipes):
        raise GlareDetError(
            f"the recipe learns from {len(train.teacher_recipes)} teachers ({names}) but "
            f"{len(teacher_dirs)} were given; give one trained model per teacher"
        )
    if not needed:
        return None
    return teacher_maps(tr, model, teacher_dirs, progress=progress, load_at=load_at)


def _fresh_state(model: ModelConfig, train: TrainConfig, val_ids: list[str]) -> dict[str, Any]:
    """The checkpoint state of a training before its first epoch."""
    return {
        "epoch": 0,
        "history": [],
        "best_val_f1": -1.0,
        "best_epoch": -1,
        "decision": TRAIN_DECISION.to_dict(),
        "train_config": train.to_dict(),
        "model_config": model.to_dict(),
        "val_ids": val_ids,
    }


def _resumed_state(
    ckpt: Path,
    parts: tuple[Any, Any, WeightAverage | None],
    model: ModelConfig,
    train: TrainConfig,
    val_ids: list[str],
) -> dict[str, Any]:
    """Load ``ckpt`` into ``parts`` (network, optimizer, average) and return its state,
    refusing a checkpoint of another recipe or other validation images."""
    state = load_checkpoint(ckpt, *parts)
    stored = recipe_trajectory(state["train_config"])
    if stored != train.trajectory() or state["model_config"] != model.to_dict():
        raise GlareDetError(f"{ckpt} was made with another recipe; use another --out")
    if state["val_ids"] != val_ids:
        raise GlareDetError(
            f"{ckpt} held out other validation images; resume with the same --val-like "
            "(or none) as the run that made it, or use another --out"
        )
    return state


def _network(
    model: ModelConfig,
    train: TrainConfig,
    fresh: bool,
    say: Callable[[str], None],
    init: str | os.PathLike[str] | None = None,
) -> tuple[Any, Any, WeightAverage | None]:
    """``(network, optimizer, weight average or None)``, seeded; a fresh run starts from
    the weights of the model directory ``init`` (fine-tuning) or else its pretrained
    encoder from ImageNet (a resumed one takes every weight from its checkpoint)."""
    import torch

    torch.manual_seed(train.seed)
    network = build_model(model)
    if fresh and init is not None:
        files = read_model_files(init)
        if files.model != model:
            raise GlareDetError(
                f"{init}: its network ({files.model.to_dict()}) is not the recipe's; "
                "fine-tune it with its own recipe (leave out --recipe)"
            )
        network.load_state_dict(load_network(files).state_dict())
        say(f"every weight starts from {init}")
    elif fresh:
        pretrained = _start_pretrained(network)
        if pretrained:
            say(f"the RGB encoder starts from ImageNet weights ({pretrained} tensors)")
    if train.channels_last:
        network = network.to(memory_format=torch.channels_last)
    optimizer = optimizer_for(network, train)
    average = WeightAverage(network, train.ema) if train.ema > 0 else None
    return network, optimizer, average


def _validate(
    judged: Any, va: Sequence[Prepared], model: ModelConfig
) -> tuple[float, DecisionConfig, dict[str, float]]:
    """Validation F1 of the mask frames of ``va`` at the tuned floor, that decision and the
    F1 by floor (NaN, the training decision and an empty table without validation masks)."""
    va = [s for s in va if s.kind == "mask"]
    if not va:
        return float("nan"), TRAIN_DECISION, {}
    probs = predict_probabilities(judged, [s.image for s in va], model)
    decision, table = tune_decision(probs, [s.mask for s in va], images=[s.image for s in va])
    return table[str(decision.p_min)], decision, table


@dataclass
class _Run:
    """What one training holds while its epochs run."""

    out: Path
    model: ModelConfig
    train: TrainConfig
    tr: list[Prepared]
    va: list[Prepared]
    held: list[str]
    soft: dict[str, np.ndarray] | None
    extra_info: dict[str, Any]
    teacher_dirs: Sequence[str | os.PathLike[str]] | None


def _run_epoch(
    run: _Run,
    parts: tuple[Any, Any, WeightAverage | None],
    state: dict[str, Any],
    epoch: int,
    aug: Any,
    progress: bool,
) -> dict[str, Any]:
    """One epoch, its validation, the model saved if it improved and the checkpoint
    written; ``state`` updated; returns the epoch's record."""
    network, optimizer, average = parts
    t0 = time.perf_counter()
    loss = _one_epoch(
        network, optimizer, run.tr, run.model, run.train, epoch, aug, progress, average, run.soft
    )
    judged = average.network if average is not None else network
    val_f1, decision, table = _validate(judged, run.va, run.model)
    judged_by_f1 = math.isfinite(val_f1)  # else every epoch replaces the model: the last
    rec = {
        "epoch": epoch + 1,
        "loss": loss,
        "val_f1": val_f1 if judged_by_f1 else None,  # strict JSON: no NaN
        "p_min": decision.p_min,
        "seconds": time.perf_counter() - t0,
    }
    state["history"].append(rec)
    if not judged_by_f1 or val_f1 > state["best_val_f1"]:
        state.update(best_val_f1=val_f1, best_epoch=epoch + 1, decision=decision.to_dict())
        teachers = [str(t) for t in run.teacher_dirs or []]
        info = {
            "recipe": run.train.to_dict(),
            "epoch": epoch + 1,
            "val_f1": rec["val_f1"],
            "val_p_min_table": table,
            "train_ids": len(run.tr),
            "trained_on": sorted(d.id for d in run.tr),
            "val_ids": run.held,
            **({"teacher_dirs": teachers} if run.soft is not None else {}),
            **run.extra_info,
        }
        save_model(run.out, judged, decision, info)
    state["epoch"] = epoch + 1
    save_checkpoint(run.out / CHECKPOINT_NAME, network, optimizer, state, average)
    return rec


def val_shown(rec: dict[str, Any]) -> float:
    """An epoch record's validation F1 for the progress bar (NaN without validation)."""
    return float("nan") if rec["val_f1"] is None else float(rec["val_f1"])


def train_prepared(
    data: Sequence[Prepared],
    model: ModelConfig,
    train: TrainConfig,
    out_dir: str | os.PathLike[str],
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    extra_info: dict[str, Any] | None = None,
    val_ids: Sequence[str] | None = None,
    teacher_dirs: Sequence[str | os.PathLike[str]] | None = None,
    init: str | os.PathLike[str] | None = None,
    teacher_data: LoadAt | None = None,
) -> TrainResult:
    """Train on prepared samples; write the best model (by validation F1) to ``out_dir``.

    The validation images (checkpoint selection and the floor) are a seeded
    ``train.val_fraction`` of ``data``, or exactly ``val_ids`` when given (e.g. another
    model's, :func:`~glaredet.training.data.held_out_ids`, so that an ensemble of the two
    keeps a common held-out set). ``out_dir`` receives ``config.json`` +
    ``model.safetensors`` (the model, updated when validation F1 improves) and
    ``checkpoint.safetensors`` (after every epoch, for ``resume``). Without ``resume`` an
    existing checkpoint is an error.

    ``teacher_dirs``: the trained models that teach when ``train.distill_weight > 0`` (one
    per recipe of ``train.teachers``, trained without this training's test images); their
    maps of the training images are computed once, before the first epoch.
    ``teacher_data(size)``: the same samples prepared at long side ``size`` (or more of
    them: they are looked up by id), for teachers whose input size is not the student's (a
    smaller student of a larger teacher).

    ``init``: a model directory whose weights the training starts from (fine-tuning a
    trained model on new sources; its network must be the recipe's).
    """
    import torch
    from tqdm import tqdm

    out = Path(out_dir)
    ckpt = out / CHECKPOINT_NAME
    if ckpt.exists() and not resume:
        raise GlareDetError(
            f"{ckpt} exists; pass resume (--resume) to continue it or use another --out"
        )
    say = log or (lambda s: None)
    data, val_ids = _taking_part(data, train, val_ids, say)
    if train.threads:
        torch.set_num_threads(train.threads)
        cv2.setNumThreads(train.threads)
    tr, va, held = _split_validation(data, train, val_ids)
    if train.teacher_only:
        tr = taught(tr)
        n_taught = sum(d.kind == "taught" for d in tr)
        say(f"teacher_only: {n_taught} of {len(tr)} training frames learn from the teachers alone")
    fresh = not (resume and ckpt.exists())
    if fresh and train.init_recipe and init is None:
        raise GlareDetError(
            f"the recipe fine-tunes a trained {train.init_recipe!r} model: give the model it "
            "starts from (--init MODEL)"
        )
    if train.blend < 1.0 and init is None:
        raise GlareDetError(
            f"the recipe blends the fine-tuned weights with the model they started from "
            f"(blend {train.blend}): give that model (--init MODEL)"
        )
    parts = _network(model, train, fresh, say, init)
    state = (
        _fresh_state(model, train, held)
        if fresh
        else _resumed_state(ckpt, parts, model, train, held)
    )
    # the teachers are checked always, their maps computed only for epochs still to run
    remaining = state["epoch"] < train.epochs
    soft = _teachers(tr, model, train, teacher_dirs, progress, teacher_data, remaining)
    if soft is not None:
        n = len(teacher_dirs or [])
        say(f"distillation: {n} teachers' maps of {len(tr)} training images")
    aug = augmenter(train)
    bar = tqdm(
        total=train.epochs,
        initial=state["epoch"],
        desc="training",
        unit="epoch",
        disable=not progress,
    )
    extra = {**(extra_info or {}), **_init_record(init)}
    run = _Run(out, model, train, tr, va, held, soft, extra, teacher_dirs)
    for epoch in range(state["epoch"], train.epochs):
        rec = _run_epoch(run, parts, state, epoch, aug, progress)
        say(json.dumps(rec))
        bar.update(1)
        best = f"{state['best_val_f1']:.3f}@{state['best_epoch']}"
        bar.set_postfix(loss=f"{rec['loss']:.4f}", val_f1=f"{val_shown(rec):.3f}", best=best)
    bar.close()
    val_f1, decision = float(state["best_val_f1"]), DecisionConfig.from_dict(state["decision"])
    if train.blend < 1.0:
        val_f1, decision = _blend_with_init(run, init, say)
    scored = _with_frame_score(out, va, say) if train.frame_score else None
    return TrainResult(
        out, int(state["best_epoch"]), val_f1, scored or decision, list(state["history"])
    )


def _blend_with_init(
    run: _Run, init: str | os.PathLike[str] | None, say: Callable[[str], None]
) -> tuple[float, DecisionConfig]:
    """Replace the saved model by its blend with ``init`` (``TrainConfig.blend``, once:
    a finished blend is left as it is), with the floor tuned again on the validation
    frames; ``-> (validation F1, decision)`` of the blend."""
    files = read_model_files(run.out)
    done = files.training.get("blend")
    if isinstance(done, dict):
        recorded = files.training.get("val_f1")
        return (math.nan if recorded is None else float(recorded)), files.decision
    assert init is not None  # (train_prepared refuses a blend without it)
    network = load_network(files)
    start = load_network(read_model_files(init)).state_dict()
    network.load_state_dict(blend_weights(start, network.state_dict(), run.train.blend))
    val_f1, decision, table = _validate(network, run.va, run.model)
    info = {
        **files.training,
        "recipe": run.train.to_dict(),
        "val_f1": val_f1 if math.isfinite(val_f1) else None,
        "val_p_min_table": table,
        "blend": {
            "share": run.train.blend,
            "init": str(init),
            "tuned_val_f1": files.training.get("val_f1"),
        },
    }
    save_model(run.out, network, decision, info)
    say(
        f"blended {run.train.blend} of the fine-tuned weights with {init}: "
        f"validation F1 {val_f1:.4f}"
    )
    return val_f1, decision


def _init_record(init: str | os.PathLike[str] | None) -> dict[str, Any]:
    """What a model fine-tuned from ``init`` records of it: the folder, and what that model
    saw (:func:`glaredet.training.provenance.lineage`)."""
    if init is None:
        return {}
    return {"init": str(init), "init_training": lineage(read_model_files(init).training)}


def _with_frame_score(
    out: Path, va: Sequence[Prepared], say: Callable[[str], None]
) -> DecisionConfig | None:
    """Fit the saved model's frame score on the validation frames (when they hold frames
    with glare and without: a manifest's sources) and write it into its config."""
    files = read_model_files(out)
    decision = fit_frame_decision(load_network(files), va, files.model, files.decision)
    if decision is None:
        return None
    set_decision(out, decision)
    assert decision.frame_score is not None
    say(
        f"frame score fitted on {len(va)} validation frames "
        f"(threshold {decision.frame_score.threshold:.3f})"
    )
    return decision


def _load_data(
    data: str | os.PathLike[str],
    model: ModelConfig,
    train_config: TrainConfig,
    leave_out: Sequence[str],
    ids: Sequence[str] | None,
    progress: bool,
) -> tuple[list[Prepared], dict[str, Any]]:
    """The samples of a dataset folder's complete pairs, or of a manifest's training sources
    (less ``leave_out``), only those in ``ids`` when given, with what the model's config
    records of them."""
    wanted = set(ids) if ids is not None else None
    if is_manifest(data):
        reports = training_reports(data, leave_out)
        prepared = prepare_sources(
            reports,
            model.input_size,
            train_config.box_margin,
            train_config.glare_classes,
            progress=progress,
        )
        prepared = [p for p in prepared if wanted is None or p.id in wanted]
        kinds = {k: sum(p.kind == k for p in prepared) for k in ("mask", "boxes", "clear")}
        info = {
            "manifest": str(data),
            "sources": {r.name: len(r.frames) for r in reports},
            "left_out": sorted(leave_out),
            "frames_by_kind": kinds,
        }
        return prepared, info
    if leave_out:
        raise DatasetError("leaving out a source needs a manifest (--data NAME.toml)")
    samples = [s for s in find_samples(data) if s.complete and (wanted is None or s.id in wanted)]
    if not samples:
        raise DatasetError(f"{data}: no usable image/mask pair to train on")
    return prepare(samples, model.input_size, progress=progress), {}


def train(
    data_dir: str | os.PathLike[str],
    model: ModelConfig,
    train_config: TrainConfig,
    out_dir: str | os.PathLike[str],
    resume: bool = False,
    ids: Sequence[str] | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    extra: dict[str, Any] | None = None,
    val_ids: Sequence[str] | None = None,
    teacher_dirs: Sequence[str | os.PathLike[str]] | None = None,
    leave_out: Sequence[str] = (),
    init: str | os.PathLike[str] | None = None,
) -> TrainResult:
    """Train on the complete pairs of a dataset folder, or on the training sources of a
    manifest (``data_dir`` a ``.toml`` file: masks, boxes and glare-free frames,
    :mod:`glaredet.training.frames`) less those named in ``leave_out``; only the samples in
    ``ids`` when given (a manifest's ids are ``source/frame id``), validating on
    ``val_ids`` when given, distilling from ``teacher_dirs`` when the recipe does, starting
    from the weights of ``init`` when given (see :func:`train_prepared`)."""
    data, info = _load_data(data_dir, model, train_config, leave_out, ids, progress)

    def at_size(size: int) -> list[Prepared]:  # the same samples for a teacher of another size
        sized = replace(model, input_size=size)
        return _load_data(data_dir, sized, train_config, leave_out, ids, progress)[0]

    return train_prepared(
        data,
        model,
        train_config,
        out_dir,
        resume=resume,
        progress=progress,
        log=log,
        extra_info={
            "images": len(data),
            **info,
            **(extra or {}),
        },
        val_ids=val_ids,
        teacher_dirs=teacher_dirs,
        init=init,
        teacher_data=at_size,
    )
