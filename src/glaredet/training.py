"""Training: recipe, augmentation, the loop, checkpoints and resume.

The loop is a few small functions (one epoch, evaluate, schedule, save). Every epoch
draws its shuffling and augmentation from a generator seeded by ``(seed, epoch)``, and the
checkpoint written after every epoch holds the weights, the optimizer state, the history
and the epoch in one safetensors file (written atomically), so ``resume`` continues an
interrupted run (``kill -9`` included) losing at most the epoch in progress, and 2 epochs
in one go give the same weights as 1 epoch + resume + 1 epoch.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.backbone import LiteEncoder, load_imagenet_weights
from glaredet.copypaste import paste_glare
from glaredet.dataset import Sample, find_samples, load_sample_and_style, mask_style
from glaredet.decision import P_MIN_GRID, DecisionConfig, decide, washed_out_map
from glaredet.distill import teacher_maps
from glaredet.errors import DatasetError, GlareDetError, ModelFileError, UnknownNameError
from glaredet.io import atomic_open
from glaredet.losses import LOSSES, soft_bce, training_loss
from glaredet.metrics import counts, scores
from glaredet.model import ModelConfig, build_model
from glaredet.modelio import read_model_files, save_model
from glaredet.preprocess import network_input, resize_long_side
from glaredet.synthetic import overexposed

__all__ = [
    "RECIPES",
    "SHIPPED_DEFAULT_RECIPE",
    "Prepared",
    "TrainConfig",
    "TrainResult",
    "held_out_ids",
    "network_mask",
    "predict_probabilities",
    "prepare",
    "recipe_identity",
    "train",
    "train_prepared",
    "tune_decision",
    "with_lookalike",
]

CHECKPOINT_NAME = "checkpoint.safetensors"
# min(R, G, B) from which a pixel of a candidate glare-free window counts as washed out
HARD_NEGATIVE_LEVEL = 235
# range of the exposure gain of an over-exposed crop (see TrainConfig.overexpose)
OVEREXPOSE_GAIN = (1.1, 1.6)
# the largest TrainConfig.color_jitter: brightness and contrast +-60%, gamma 40-160 (near
# 6.7 the lowest factor would reach 0)
MAX_COLOR_JITTER = 4.0


@dataclass(frozen=True)
class TrainConfig:
    """A training recipe.

    Attributes:
        epochs: passes over the training images.
        batch_size: crops per step.
        crop: side of the square training crops, in network-scale pixels.
        scale_min, scale_max: range of the random zoom applied (with a small rotation) to
            seven crops in ten before cropping; below 1 the frame shrinks and its borders
            are reflected to fill the crop, above 1 the glare grows past its size at
            inference.
        color_jitter: strength of the photometric changes of the crops, a factor on the
            ranges of brightness (+-15%), contrast (+-15%), saturation (+-20%), hue (+-2%
            of the circle) and gamma (85-115); at 2 the brightness change alone takes a
            clipped white anywhere from 178 to 255, as another camera's exposure or
            limited range would record it; 0 leaves them out (noise and compression stay).
        lr, weight_decay: AdamW; the learning rate follows a cosine schedule with a short
            linear warm-up.
        loss: ``"wce"`` (the paper's weighted cross-entropy), ``"wce+dice"`` (plus a soft
            Dice term) or ``"wce+lovasz"`` (plus a Lovasz hinge term), the added term with
            weight ``dice_weight`` (named before the Lovasz term existed); see
            :mod:`glaredet.losses`.
        pos_weight: weight of the glare class in the cross-entropy.
        thin_weight: extra weight in the cross-entropy of the glare pixels of thin
            structures (rays, streaks: :func:`glaredet.losses.thin_parts`), which the masks
            draw and the networks miss; 0 weighs them as any glare pixel.
        edge_weight: extra weight in the cross-entropy of the pixels within
            ``glaredet.losses.EDGE_RADIUS`` px of the mask's edge, inside and outside
            (:func:`glaredet.losses.edge_parts`): where the cut between glare and its
            surround is drawn, which decides most of a region's F1; 0 weighs them as any.
        negative_crops: share of crops drawn to contain no glare (the released images all
            contain glare; these teach the network that bright is not glare).
        hard_negatives: share of those glare-free crops taken as the most washed-out of
            several candidate windows (the most pixels with min(R, G, B) >=
            ``HARD_NEGATIVE_LEVEL``: clipped sky, white walls, lamps that are not glare),
            instead of any one window.
        lookalikes: share of the crops onto which one clipped white shape that is not a
            light source is painted away from the glare (a cloud-like blob, a flat plane
            from the bottom edge, or a panel), the mask unchanged.
        overexpose: share of the crops (glare or not) brightened by a gain drawn from
            ``OVEREXPOSE_GAIN`` and clipped at 255, as an over-exposed camera records
            them: white clouds, snow and white cars clip, and stay "not glare" in the
            mask, so that the network cannot take clipping alone for glare.
        paste_glare: share of the crops of an image (not the glare-free ones) onto which one
            glare region of another image of the batch is pasted, screen-blended, its mask
            added to the crop's (:func:`glaredet.copypaste.paste_glare`): the same kinds
            of light over other scenes.
        ema: decay per step of an exponential moving average of the weights (and batch-norm
            statistics); 0 turns it off. When on, validation, checkpoint selection and the
            saved model use the averaged weights, which vary less from epoch to epoch than
            the raw ones (a validation set of about 18 images picks among them).
        val_fraction: share of the training images held out for checkpoint selection and
            the decision floor (never the test images).
        channels_last: train with channels-last tensors (1.4-1.5x faster steps for the
            separable networks on CPU, ``benchmarks/bench_layout.py``). The outputs agree
            with channels-first to float rounding, but rounding compounds over a training
            run, so it is part of the recipe: the recipes whose results were stored
            before it existed keep channels-first and reproduce them.
        drop_red_masks: leave out of training and validation the images whose mask is
            drawn red (:func:`glaredet.dataset.mask_style`): in the release those draw only
            a light's core, where the others draw its bloom too, so the network learns one
            convention. Test images are scored whatever their mask. On the release it
            lowers F1 for every kind of mask (``default-r256-white``, README).
        train_share: share of the training images (after ``drop_red_masks``) that take part,
            validation included: a seeded subset, each smaller share's images among every
            larger share's (the same permutation's first images), for learning curves. 1.0
            (every image) is the usual.
        distill_weight: weight of the distillation term added to the loss
            (:func:`glaredet.losses.soft_bce`; :mod:`glaredet.distill`): its target is the
            teachers' mean probability on crops of an image as the teachers saw it, and the
            mask on glare-free, pasted, painted or brightened crops. 0 turns it off.
        teachers: the recipes whose trained networks teach, joined by ``+``
            (``"default-r256+default-r256-s2"``): the cross-validation takes each fold's
            models of those recipes; ``glaredet train`` needs their model directories
            (``--teacher DIR``). Empty when ``distill_weight`` is 0.
        encoder_lr: the learning rate of an ImageNet-pretrained encoder's weights
            (``ModelConfig.encoder`` ``"lite0"``) as a share of ``lr``; the rest of the
            network (the other branches, the decoder) learns at ``lr``. Unused by a network
            without one.
        seed: seeds the split, the shuffling, the augmentation and the initial weights.
        threads: torch CPU threads (None: torch's default).
    """

    epochs: int = 60
    batch_size: int = 8
    crop: int = 256
    scale_min: float = 0.7
    scale_max: float = 1.4
    color_jitter: float = 1.0
    lr: float = 2e-3
    weight_decay: float = 1e-4
    loss: str = "wce+dice"
    pos_weight: float = 3.0
    dice_weight: float = 1.0
    thin_weight: float = 0.0
    edge_weight: float = 0.0
    negative_crops: float = 0.3
    hard_negatives: float = 0.0
    overexpose: float = 0.0
    lookalikes: float = 0.0
    paste_glare: float = 0.0
    ema: float = 0.0
    val_fraction: float = 0.1
    channels_last: bool = False
    drop_red_masks: bool = False
    train_share: float = 1.0
    distill_weight: float = 0.0
    teachers: str = ""
    encoder_lr: float = 1.0
    seed: int = 0
    threads: int | None = None

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise UnknownNameError("loss", self.loss, tuple(LOSSES))
        if self.epochs < 1 or self.batch_size < 1 or self.crop < 16:
            raise ValueError("epochs and batch_size must be >= 1 and crop >= 16")
        shares = (
            self.negative_crops,
            self.hard_negatives,
            self.overexpose,
            self.lookalikes,
            self.paste_glare,
        )
        if not all(0.0 <= x <= 1.0 for x in shares):
            raise ValueError(
                "negative_crops, hard_negatives, overexpose, lookalikes and paste_glare must "
                "be in [0, 1]"
            )
        if not 0.0 < self.scale_min <= self.scale_max:
            raise ValueError(
                f"need 0 < scale_min <= scale_max, got {self.scale_min} and {self.scale_max}"
            )
        if not 0.0 <= self.color_jitter <= MAX_COLOR_JITTER:
            raise ValueError(
                f"color_jitter must be in [0, {MAX_COLOR_JITTER}], got {self.color_jitter}"
            )
        if self.thin_weight < 0:
            raise ValueError(f"thin_weight must be >= 0, got {self.thin_weight}")
        if self.edge_weight < 0:
            raise ValueError(f"edge_weight must be >= 0, got {self.edge_weight}")
        if not 0.0 <= self.ema < 1.0:
            raise ValueError(f"ema must be in [0, 1), got {self.ema}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if not 0.0 < self.train_share <= 1.0:
            raise ValueError(f"train_share must be in (0, 1], got {self.train_share}")
        if self.distill_weight < 0:
            raise ValueError(f"distill_weight must be >= 0, got {self.distill_weight}")
        if not 0.0 < self.encoder_lr <= 1.0:
            raise ValueError(f"encoder_lr must be in (0, 1], got {self.encoder_lr}")
        if (self.distill_weight > 0) != bool(self.teachers):
            raise ValueError(
                "distill_weight > 0 needs teachers (recipe names joined by '+'), and "
                "teachers need distill_weight > 0"
            )

    @property
    def teacher_recipes(self) -> list[str]:
        """The recipe names in :attr:`teachers` (empty without distillation)."""
        return [t for t in self.teachers.split("+") if t]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})

    def identity(self) -> dict[str, Any]:
        """What decides the results (:func:`recipe_identity` of :meth:`to_dict`)."""
        return recipe_identity(self.to_dict())


# Fields added after results were stored, with the value that means "as before".
_NEUTRAL = {
    "hard_negatives": 0.0,
    "overexpose": 0.0,
    "lookalikes": 0.0,
    "paste_glare": 0.0,
    "ema": 0.0,
    "channels_last": False,
    "thin_weight": 0.0,
    "edge_weight": 0.0,
    "drop_red_masks": False,
    "train_share": 1.0,
    "distill_weight": 0.0,
    "teachers": "",
    "scale_min": 0.7,
    "scale_max": 1.4,
    "color_jitter": 1.0,
    "encoder_lr": 1.0,
}


def recipe_identity(train: dict[str, Any]) -> dict[str, Any]:
    """A stored training config without what does not change results: ``threads``, and
    fields added later at their neutral value (so older checkpoints and results match)."""
    return {
        k: v
        for k, v in train.items()
        if k != "threads" and not (k in _NEUTRAL and v == _NEUTRAL[k])
    }


# The two networks the recipes use: depthwise-separable convolutions at width 16 (192-px
# input), and plain 3x3 convolutions at width 8 (256-px input).
_SEPARABLE_16 = ModelConfig(
    representations=("rgb", "photometric"), width=16, depth=4, input_size=192, separable=True
)
_PLAIN_8 = ModelConfig(representations=("rgb", "photometric"), width=8, depth=4, input_size=256)
# the separable network on a 160-pixel input (640x480 frames shrink by exactly 4)
_SEPARABLE_16_160 = replace(_SEPARABLE_16, input_size=160)

# The training of the shipped models: 40 epochs on 160-px crops for the 192-px network,
# 128-px crops for the 160-px one; the recipes below vary one thing on top of them.
_DEFAULT_TRAIN = TrainConfig(epochs=40, batch_size=8, crop=160)
_FAST_TRAIN = TrainConfig(epochs=40, batch_size=8, crop=128)

# the named recipe (RECIPES) that trained the shipped "default" model: what `glaredet train`
# trains unless told otherwise
SHIPPED_DEFAULT_RECIPE = "default-r256-lite0"

# the default-r256 family: the separable network on a 256-px input, 208-px crops,
# channels-last, seed 1; each recipe of it below varies the seed or one field
_SEPARABLE_16_256 = replace(_SEPARABLE_16, input_size=256)
_R256_TRAIN = replace(_DEFAULT_TRAIN, crop=208, seed=1, channels_last=True)
# the 256-px network with the ImageNet-pretrained EfficientNet-Lite0 RGB branch
_LITE0_256 = replace(_SEPARABLE_16_256, encoder="lite0")

# Named recipes: a model config and a training config. "default-r256" trains the shipped
# "default" model, "fast" the shipped "fast", "default-r256" and "default-r256-s2" the two
# members of "accurate"; "default" is the shipped default before default-r256 (its RGB + HSV
# and four-representation variants trained the three members of the accurate before).
RECIPES: dict[str, tuple[ModelConfig, TrainConfig]] = {
    # more accurate than "plain256" in 8-fold CV (results/cv_default vs results/cv_plain256)
    # at half its network time (width 16 runs faster on onnxruntime than width 12 and holds
    # 3x the parameters of width 8); see benchmarks/bench_speed.py
    "default": (_SEPARABLE_16, _DEFAULT_TRAIN),
    # the default's network on a 160-pixel input (640x480 frames shrink by exactly 4)
    "fast": (_SEPARABLE_16_160, _FAST_TRAIN),
    # half of the glare-free crops are the most washed-out of 10 windows (results/cv_fast_hn)
    "fast-hn": (_SEPARABLE_16_160, replace(_FAST_TRAIN, hard_negatives=0.5)),
    # the same on the default's network (results/cv_default_hn)
    "default-hn": (_SEPARABLE_16, replace(_DEFAULT_TRAIN, hard_negatives=0.5)),
    # a third of the crops over-exposed (clipped whites that are not glare); tried on fold 0
    # only (results/cv_default_oe/parts): no better on over-exposed scenes (README)
    "default-oe": (_SEPARABLE_16, replace(_DEFAULT_TRAIN, overexpose=0.3)),
    # a third of the crops carry a painted clipped look-alike (not glare); fold 0 only
    # (results/cv_default_la/parts): fewer over-exposed false alarms, lower F1 (README)
    "default-la": (_SEPARABLE_16, replace(_DEFAULT_TRAIN, lookalikes=0.3)),
    # the default with an exponential moving average of the weights (decay 0.99 a step,
    # about 5 epochs) judged and saved instead of the raw weights; fold 0 only
    # (results/cv_default_ema/parts): no better (README)
    "default-ema": (_SEPARABLE_16, replace(_DEFAULT_TRAIN, ema=0.99)),
    # the default trained again with another seed (and channels-last): how far apart two
    # trainings of one recipe land (results/cv_default_s1)
    "default-s1": (_SEPARABLE_16, replace(_DEFAULT_TRAIN, seed=1, channels_last=True)),
    # and a third (results/cv_default_s2); with default-s1, a two-seed ensemble of one
    # recipe (results/cv_ensemble)
    "default-s2": (_SEPARABLE_16, replace(_DEFAULT_TRAIN, seed=2, channels_last=True)),
    # the default at width 24 (2.2x the parameters): does capacity limit it? Folds 0-1
    # only (results/cv_default_w24/parts): within seed noise (README)
    "default-w24": (
        replace(_SEPARABLE_16, width=24),
        replace(_DEFAULT_TRAIN, channels_last=True),
    ),
    # default-s1 trained twice as long (80 epochs; its training loss still falls at epoch
    # 40); folds 0-3 only (results/cv_default_e80/parts): lower training loss, no better
    # test F1 (README)
    "default-e80": (
        _SEPARABLE_16,
        replace(_DEFAULT_TRAIN, epochs=80, seed=1, channels_last=True),
    ),
    # default-s1 with the Lovasz hinge (per crop, on the thresholded mask) in place of the
    # soft Dice term: does a loss that scores the cut mask per crop close the gap between
    # Otsu's cut and the best cut per image (results/study_decision_default-s1.json)? Fold 0
    # only (results/cv_default_lovasz/parts): no, far lower recall and F1 (README)
    "default-lovasz": (
        _SEPARABLE_16,
        replace(_DEFAULT_TRAIN, loss="wce+lovasz", seed=1, channels_last=True),
    ),
    # default-s1 on a 256-pixel input (crops 208 px, the same share of the image): does the
    # 192-pixel input lose the glare's thin parts and edges? (results/cv_default_r256: a
    # little better under every rule but the 5% budget, about one standard error; with the
    # out-of-fold floor and the white-clipping checks ahead on F1 and false alarms: the
    # shipped default; README)
    "default-r256": (
        _SEPARABLE_16_256,
        _R256_TRAIN,
    ),
    # the same with seed 2, to pair with default-s2: is the 256-pixel gain more than one
    # training's luck? On folds 0-3 (results/cv_default_r256_s2): +0.012 (se 0.009)
    "default-r256-s2": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, seed=2),
    ),
    # and a third seed: does a third network add to accurate's two? Alone as good as they
    # (results/cv_default_r256_s3); the mean of the three +0.004 (se 0.002) over the two
    # (results/cv_ensemble): not shipped (README, Ensembles)
    "default-r256-s3": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, seed=3),
    ),
    # default-r256 (seed 1) with the global-context path (ModelConfig.context): can a
    # feature of the whole frame set each image's output so that one cut suits every image
    # (the gap between Otsu + floor and the best cut per image)? (results/cv_default_r256_gc)
    "default-r256-gc": (
        replace(_SEPARABLE_16_256, context=True),
        _R256_TRAIN,
    ),
    # default-r256 (seed 1) with the rays and streaks of the masks (thin parts) weighted 5x
    # in the cross-entropy: out of fold the maps draw a flare's core as a blob and miss its
    # rays, worth +0.043 F1 (benchmarks/study_rays.py; results/cv_default_r256_thin)
    "default-r256-thin": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, thin_weight=4.0),
    ),
    # the same with seed 2 (as default-r256-s2): does the gain hold for another training?
    # Barely: +0.0014 against default-r256-s2 at the out-of-fold floor, where seed 1 gave
    # +0.0142 (results/cv_default_r256_thin_s2; README). Neither is shipped.
    "default-r256-thin-s2": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, seed=2, thin_weight=4.0),
    ),
    # and seed 3 (as default-r256-s3): a third training to settle whether the weight moves
    # the out-of-fold F1 at all: +0.0007 against default-r256-s3, and the three thin
    # networks averaged +0.0053 (se 0.0062) against the three plain seeds; plain Otsu lower
    # every time (results/cv_default_r256_thin_s3; README). Not shipped.
    "default-r256-thin-s3": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, seed=3, thin_weight=4.0),
    ),
    # default-r256 (seed 1) trained without the 15 images whose masks are drawn red: those
    # draw only a light's core where the rest draw its bloom too, and out of fold the
    # networks draw three times their area (results/study_annotations.json). Does one
    # convention help the other 184? Scored on all 199: no, -0.020 (se 0.007) at the
    # out-of-fold floor, lower on the white masks too (results/cv_default_r256_white; README)
    "default-r256-white": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, drop_red_masks=True),
    ),
    # default-r256 (seed 1) with no validation images (val_fraction 0): all 174 or so
    # training-fold images train, the last epoch is kept, and the floor comes out of fold
    # anyway. Leaving 11-15 images out cost 0.02 F1 (default-r256-white); does adding the 17
    # held-out ones gain as much? No: -0.0005 (se 0.0059) at the out-of-fold floor; the
    # last epoch is no better than the chosen one (results/cv_default_r256_all; README)
    "default-r256-all": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, val_fraction=0.0),
    ),
    # default-r256 (seed 1) with the soft Dice term weighted 3x (dice_weight 3): Dice is a
    # soft F1 per crop, the metric itself, so more of it should make each map's own cut
    # (Otsu + floor) closer to the image's best one, where the gap to 0.60 lies. No: on
    # folds 0-1 it is 0.02-0.045 lower at every floor; stopped there
    # (results/cv_default_r256_dice3/parts; docs/EXPERIMENTS.md)
    "default-r256-dice3": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, dice_weight=3.0),
    ),
    # default-r256 (seed 1) distilled from the three plain 256-px seeds averaged (0.5587 at
    # the out-of-fold floor against one network's 0.5432): trained towards their mean map as
    # well as the masks (glaredet.distill). Can one network keep the ensemble's gain at a
    # third of its cost? Not on the folds trained: -0.011 (se 0.009) at floor 0.6 on
    # folds 0-3, lower at every floor (results/cv_default_r256_distill/parts; docs)
    "default-r256-distill": (
        _SEPARABLE_16_256,
        replace(
            _R256_TRAIN,
            distill_weight=1.0,
            teachers="default-r256+default-r256-s2+default-r256-s3",
        ),
    ),
    # default-r256 (seed 1) with copy-paste: half the crops of an image get one glare
    # region of another training image screen-blended onto them (glaredet.copypaste), so
    # each kind of light is seen over more than its one background. No: -0.007 (se 0.008)
    # at the out-of-fold floor, plain Otsu -0.025, the shipped rule's checks +0.002 at 4.6%
    # false alarms against 2.9% (results/cv_default_r256_paste; docs/EXPERIMENTS.md)
    "default-r256-paste": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, paste_glare=0.5),
    ),
    # default-r256 (seed 1) with the glare class weighted as the rest in the
    # cross-entropy (pos_weight 1 instead of 3): out of fold the maps spread their
    # probability wider than the glare (small glare drawn about 6x too large, recall above
    # precision under Otsu + floor), and the 3x weight pushes a light's ambiguous halo
    # towards glare. Does an unweighted loss draw tighter regions? Under plain Otsu, yes
    # (precision +0.086, recall -0.096 against the three seeds; F1 +0.006), but over the 8
    # folds at the out-of-fold floor 0.5315 against the seeds' 0.5431 (-0.012, z -1.3):
    # the floor did that job already (results/cv_default_r256_pw1; docs/EXPERIMENTS.md)
    "default-r256-pw1": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, pos_weight=1.0),
    ),
    # and the other way, the glare class weighted 6x: pos_weight 1 cost recall far more
    # than it bought precision on the folds it ran, so does more weight than 3 buy recall
    # for little precision? No: on folds 0-2, each fold's own floor, -0.037 (se 0.014),
    # lower on all three; recall +0.023, precision -0.064; stopped there
    # (results/cv_default_r256_pw6/parts; docs/EXPERIMENTS.md)
    "default-r256-pw6": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, pos_weight=6.0),
    ),
    # default-r256 (seed 1) with the pixels at the mask's edge (1 px either side at network
    # scale) weighted 5x in the cross-entropy: the mask's extent moved by one network pixel
    # all round costs 0.06-0.09 F1 (study_resolution), so does weighting where the cut falls
    # place it better? No: on folds 0-2, each fold's own floor, -0.009 (se 0.013); the
    # regions grow (recall +0.045, precision -0.059); stopped there
    # (results/cv_default_r256_edge/parts; docs/EXPERIMENTS.md)
    "default-r256-edge": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, edge_weight=4.0),
    ),
    # default-r256 (seed 1) with the weighted cross-entropy alone (the paper's loss), no
    # Dice term: the Dice term weighted 3x cost 0.045 F1 on two folds (default-r256-dice3),
    # so does the term at weight 1 help at all? Yes: without it, on folds 0-2, each fold's
    # own floor, -0.034 (se 0.017); the maps spread (precision -0.117, recall +0.077);
    # stopped there (results/cv_default_r256_wce/parts; docs/EXPERIMENTS.md)
    "default-r256-wce": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, loss="wce", dice_weight=0.0),
    ),
    # default-r256 (seed 1) at half the learning rate (1e-3): every recipe since "default"
    # trains at 2e-3, and 80 epochs instead of 40 did not help (default-e80), so is the
    # rate too high for the last epochs to settle? No: on folds 0-2, each fold's own floor,
    # -0.021 (se 0.019), precision -0.063; stopped there (results/cv_default_r256_lr1/parts;
    # docs/EXPERIMENTS.md)
    "default-r256-lr1": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, lr=1e-3),
    ),
    # default-r256 (seed 1) at twice the learning rate (4e-3): half the rate lost
    # (default-r256-lr1), so does a higher one gain? No: all 8 folds, out-of-fold floor,
    # 0.5388 against the three seeds' 0.5431 (-0.004, 0.5 standard errors over trainings;
    # results/cv_default_r256_lr4, benchmarks/study_seeds.py, docs/EXPERIMENTS.md)
    "default-r256-lr4": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, lr=4e-3),
    ),
    # default-r256 (seed 1) with a fifth pooling (depth 5, the bottleneck at 8x8 of the
    # 256-px input): out of fold, large glare is drawn too small (recall 0.39-0.57 above 10%
    # of the frame) and a light's bloom spans more than depth 4's view, so does a wider
    # view draw it whole? No: on folds 0-1, each fold's own floor, -0.050 against the three
    # seeds of default-r256 (z -3.0), below every seed on both; stopped there
    # (results/cv_default_r256_d5/parts; docs/EXPERIMENTS.md)
    "default-r256-d5": (
        replace(_SEPARABLE_16_256, depth=5),
        _R256_TRAIN,
    ),
    # and the other way, three poolings (the bottleneck at 32x32, a quarter of the
    # parameters): the wider view spread the maps (precision -0.115, recall +0.056), so
    # does a narrower one, each pixel judged from its surround rather than the frame, draw
    # tighter regions? Over the 8 folds at the out-of-fold floor 0.5419 against the three
    # seeds' 0.5431 (-0.001, z -0.1): level, with a quarter of the parameters; each fold's
    # own floor -0.012 (z -1.4) (results/cv_default_r256_d3; docs/EXPERIMENTS.md)
    "default-r256-d3": (
        replace(_SEPARABLE_16_256, depth=3),
        _R256_TRAIN,
    ),
    # default-r256 with 4 crops a step instead of 8: the same crops per epoch in twice the
    # steps, each noisier (and batch-norm statistics from fewer crops). 80 epochs (twice
    # the steps at 8) gained nothing, so this asks whether the noise of the smaller batch,
    # not the number of steps, helps 174 training images. No: over the 8 folds at the
    # out-of-fold floor 0.5448 against the three seeds' 0.5431 (+0.002, z +0.2)
    # (results/cv_default_r256_b4; docs/EXPERIMENTS.md)
    "default-r256-b4": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, batch_size=4),
    ),
    # default-r256 with AdamW's weight decay at 1e-2 (its usual value) instead of 1e-4:
    # 0.68 M parameters learn from 174 images, so does a stronger pull towards small weights
    # give smoother maps whose Otsu cut sits nearer each image's best? No: over the 8 folds
    # at the out-of-fold floor 0.5442 against the three seeds' 0.5431 (+0.001, z +0.1), its
    # precision higher and recall lower by about as much (results/cv_default_r256_wd;
    # docs/EXPERIMENTS.md)
    "default-r256-wd": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, weight_decay=1e-2),
    ),
    # default-r256 with half the crops glare-free (negative_crops 0.5 instead of 0.3): more
    # bright scenes that are not glare, fewer glare crops; does it tighten the maps
    # (precision) without losing the regions (recall)? Level: at the out-of-fold floor
    # 0.5394 against the three seeds' 0.5431 (-0.004, z -0.4), precision up and recall down
    # a little; the shipped rule's false alarms as seed 1's (results/cv_default_r256_neg5;
    # docs/EXPERIMENTS.md)
    "default-r256-neg5": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, negative_crops=0.5),
    ),
    # default-r256 with crops as large as the input (256 px instead of 208): each crop holds
    # the whole frame (its short side reflected to 256) unless the random scaling enlarged
    # it, so the network sees every light with all of its surround, as at inference; does
    # the cut of each map land nearer the mask? About 1.5x the time a step. Level: 0.5444
    # against the three seeds' 0.5431 at the out-of-fold floor (+0.001, z +0.1); wider
    # maps, which that floor (0.7 on every fold) takes back (results/cv_default_r256_c256;
    # docs/EXPERIMENTS.md, "The crop size")
    "default-r256-c256": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, crop=256),
    ),
    # default-r256 with a wider random zoom (0.5-2x instead of 0.7-1.4x): out of fold, glare
    # above a tenth of the frame is drawn too small (recall 0.39-0.57, README); crops zoomed
    # in up to 2x show such regions larger and more often, zoomed out to 0.5x the small
    # lights smaller. Does the network then draw large glare whole? Level: 0.5411 against
    # the three seeds' 0.5431 at the out-of-fold floor (-0.002, z -0.2); wider maps under
    # each fold's own floor; large glare drawn no more whole (recall 0.572 against 0.563 at
    # 10-30% of the frame) (results/cv_default_r256_sc; docs/EXPERIMENTS.md, "The zoom range")
    "default-r256-sc": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, scale_min=0.5, scale_max=2.0),
    ),
    # default-r256 with twice the photometric changes (brightness and contrast +-30%,
    # saturation +-40%, hue +-4%, gamma 70-130): the glare of another camera, exposure or
    # white balance is not the release's; does a network that sees glare dimmed below 255
    # and tinted lose F1 on the release, and hold better on other cameras' output? Lower on
    # the release: 0.5349 against the three seeds' 0.5431 at the out-of-fold floor (-0.008,
    # z -0.9); under other cameras see benchmarks/study_camera.py (results/cv_default_r256_cj2;
    # docs/EXPERIMENTS.md, "The colour changes")
    "default-r256-cj2": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, color_jitter=2.0),
    ),
    # and the other way: no colour or gamma changes at all (noise and compression stay).
    # cj2 lowered precision and recall together on the release and held no better on other
    # cameras; does the release's own look, glare clipped at 255, score higher when the
    # crops keep it? (results/cv_default_r256_cj0: no, lower too, -0.009 against the three
    # seeds at the out-of-fold floor; docs/EXPERIMENTS.md)
    "default-r256-cj0": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, color_jitter=0.0),
    ),
    # default-r256 with the three changes that each read a little above the seeds at the
    # out-of-fold floor over all 8 folds: the thin parts weighted (thin: +0.005 over three
    # seeds), 4 crops a step (b4: +0.002) and weight decay 1e-2 (wd: +0.001). Each alone is
    # within one training's spread (0.008); do they add up when trained together? No:
    # 0.5428 against the three seeds' 0.5431 at the out-of-fold floor (-0.000, z -0.0),
    # 0.006 below the three rays-weighted seeds (results/cv_default_r256_tbw;
    # docs/EXPERIMENTS.md, "The small gains together")
    "default-r256-tbw": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, thin_weight=4.0, batch_size=4, weight_decay=1e-2),
    ),
    # default-r256 (seed 1) trained on half of each fold's training images (validation
    # included: about 87 of 175), for twice the epochs so that it takes as many steps: a
    # second point of the learning curve. How much does a doubling of the annotated images
    # buy, and is 0.60 a matter of more images rather than of the recipe? 0.5098 against
    # the three seeds' 0.5431 at the out-of-fold floor (-0.033, z -3.6), nearly all recall;
    # with its second training (-half-s2) -0.036 a halving: at that gain 0.60 takes ~520
    # training images a fold (results/cv_default_r256_half, results/study_data.json;
    # docs/EXPERIMENTS.md)
    "default-r256-half": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, train_share=0.5, epochs=80),
    ),
    # and on a quarter of them (about 44: among the half's), for four times the epochs: a
    # third point, to see whether the curve is straight on a log scale of the images.
    # 0.4981 (-0.045, z -4.9), only 0.012 below the half: steeper toward more images, not
    # flatter, on this one training (with its second, -quarter-s2, straight under each
    # fold's own floor); by the line through the three points (the half as two trainings,
    # below) 0.60 takes ~880 a fold
    # (results/cv_default_r256_quarter, results/study_data.json; docs/EXPERIMENTS.md)
    "default-r256-quarter": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, train_share=0.25, epochs=160),
    ),
    # the half again with seed 2 (as default-r256-s2): another network on another seeded
    # half (share_of_ids follows the seed), so that the half's point, and the gain per
    # doubling read from it, count two trainings' spread instead of one. 0.5046, 0.005
    # below the first half: the two halves' mean -0.036 (se 0.007); the line through the
    # three points takes 0.60 to ~880 images a fold (results/cv_default_r256_half_s2)
    "default-r256-half-s2": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, seed=2, train_share=0.5, epochs=80),
    ),
    # and the quarter with seed 2 (its own seeded quarter, among its half's): a second
    # training of the first segment of the curve, which reads flatter than the second.
    # Each fold's own floor (its CV file waits for its fold models): 0.4386, 0.018 below
    # the first quarter; the two quarters 0.025 below the two halves, a straight curve
    # under that rule (+0.026, +0.028 a doubling), and one training's spread 0.017 on a
    # quarter of the images against 0.008 on all (results/cv_default_r256_quarter_s2/parts,
    # results/study_data.json; docs/EXPERIMENTS.md)
    "default-r256-quarter-s2": (
        _SEPARABLE_16_256,
        replace(_R256_TRAIN, seed=2, train_share=0.25, epochs=160),
    ),
    # default-r256 with an ImageNet-pretrained RGB encoder: EfficientNet-Lite0's blocks to
    # stride 16 (glaredet.backbone) in place of the RGB branch's from-scratch one, learning
    # at a tenth of the rate (the photometric branch and the decoder as before). Data is
    # the one large effect found (the learning curve); features learnt on a million
    # ImageNet photos are the nearest thing to more images here. All 8 folds
    # (results/cv_default_r256_lite0): Otsu + out-of-fold floor F1 0.6334 against
    # default-r256's 0.5432, higher on every fold, +0.090 on its three seeds (z +9.9): the
    # first probe above them (docs/EXPERIMENTS.md); the shipped default since (with its
    # found regions grown for recall: F1 0.6179, precision 0.5768, recall 0.7753)
    "default-r256-lite0": (
        _LITE0_256,
        replace(_R256_TRAIN, encoder_lr=0.1),
    ),
    # the same, seed 2: a second training of the shipped default's recipe, for an accurate
    # ensemble of two pretrained-encoder networks (its 8-fold CV first, started in session 40)
    "default-r256-lite0-s2": (
        _LITE0_256,
        replace(_R256_TRAIN, encoder_lr=0.1, seed=2),
    ),
    # default-s1 on a 320-pixel input (crops 256 px), after default-r256's 256: does the
    # trend go on? Folds 0-1 only (results/cv_default_r320/parts): no, below default-r256
    # and default-s1 (README)
    "default-r320": (
        replace(_SEPARABLE_16, input_size=320),
        replace(_DEFAULT_TRAIN, crop=256, seed=1, channels_last=True),
    ),
    # the first default
    "plain256": (_PLAIN_8, TrainConfig(epochs=40, batch_size=8, crop=192)),
    "ablation": (_PLAIN_8, TrainConfig(epochs=12, batch_size=8, crop=192)),
    # a stronger ablation recipe: the fast model's network and input, 25 epochs (about
    # 21 minutes per single-representation combination here; two branches cost more)
    "ablation-sep160": (
        _SEPARABLE_16_160,
        TrainConfig(epochs=25, batch_size=8, crop=128),
    ),
    "paper-loss": (
        _PLAIN_8,
        TrainConfig(epochs=40, batch_size=8, crop=192, loss="wce", dice_weight=0.0),
    ),
    "tiny": (
        ModelConfig(representations=("rgb",), width=4, depth=2, input_size=48),
        TrainConfig(epochs=1, batch_size=2, crop=32, val_fraction=0.25),
    ),
}


def recipe(
    name: str, representations: Sequence[str] | None = None
) -> tuple[ModelConfig, TrainConfig]:
    """The model and training configs of a named recipe, optionally with other representations."""
    if name not in RECIPES:
        raise UnknownNameError("recipe", name, tuple(RECIPES))
    m, t = RECIPES[name]
    if representations is not None:
        from glaredet.representations import canonical

        m = replace(m, representations=canonical(representations))
    return m, t


@dataclass
class Prepared:
    """A sample at network scale: ``image (h, w, 3) uint8`` and ``mask (h, w) bool``;
    ``white_share`` in [0, 1] is its mask file's :func:`glaredet.dataset.mask_white_share`
    (which :attr:`TrainConfig.drop_red_masks` reads)."""

    id: str
    image: np.ndarray
    mask: np.ndarray
    white_share: float = 1.0


def network_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``mask (H, W) bool`` brought to network scale ``size`` = ``(w, h)`` as training
    learns it: area-averaged, then > 0.5. ``-> (h, w) bool``."""
    m = cv2.resize(mask.astype(np.float32), tuple(size), interpolation=cv2.INTER_AREA)
    return np.asarray(m > 0.5)


def prepare(samples: Sequence[Sample], long_side: int, progress: bool = True) -> list[Prepared]:
    """Load complete samples and bring them to network scale (:func:`network_mask`), with
    the share of each mask's glare drawn white."""
    from tqdm import tqdm

    out = []
    for s in tqdm(samples, desc="loading", unit="img", disable=not progress, leave=False):
        image, mask, share = load_sample_and_style(s)
        small = resize_long_side(image, long_side)
        small_mask = network_mask(mask, (small.shape[1], small.shape[0]))
        out.append(Prepared(s.id, small, small_mask, share))
    return out


# ------------------------------------------------------------------ augmentation
def _augmenter(train: TrainConfig) -> Any:
    """The crop augmentation of ``train``: a random zoom in ``scale_min..scale_max`` with a
    small rotation, a flip, padding and a ``crop`` x ``crop`` window, then photometric
    changes (``color_jitter`` times the base ranges) and noise and compression."""
    import albumentations as A

    j = train.color_jitter
    photometric = []
    if j > 0:
        photometric = [
            A.ColorJitter(
                brightness=0.15 * j, contrast=0.15 * j, saturation=0.2 * j, hue=0.02 * j, p=0.6
            ),
            A.RandomGamma(gamma_limit=(100 - 15 * j, 100 + 15 * j), p=0.3),
        ]
    return A.Compose(
        [
            A.Affine(
                scale=(train.scale_min, train.scale_max),
                rotate=(-10, 10),
                border_mode=cv2.BORDER_REFLECT_101,
                p=0.7,
            ),
            A.HorizontalFlip(p=0.5),
            A.PadIfNeeded(train.crop, train.crop, border_mode=cv2.BORDER_REFLECT_101),
            A.RandomCrop(train.crop, train.crop),
            *photometric,
            A.GaussNoise(std_range=(0.01, 0.04), p=0.3),
            A.ImageCompression(quality_range=(50, 95), p=0.3),
        ],
        seed=0,
    )


def _near_glare(mask: np.ndarray) -> np.ndarray:
    """``(h, w) bool`` glare mask grown by 4 px: where a glare-free crop or a painted
    look-alike must not reach."""
    return np.asarray(cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0)


def _negative_crop(
    s: Prepared, crop: int, rng: np.random.Generator, hard: bool = False
) -> tuple[np.ndarray, np.ndarray] | None:
    """A glare-free window of ``s`` (no glare pixel within 4 px), zoomed to ``crop x crop``.

    The window side is 35-100% of ``crop`` (so bright sky, clouds or walls are also seen
    enlarged, as in a close-up frame); None if no such window is found in a few tries.
    ``hard``: of the glare-free windows among the tries, the one with the most washed-out
    pixels (min(R, G, B) >= ``HARD_NEGATIVE_LEVEL``), the look-alikes a detector must learn
    to refuse.
    """
    h, w = s.mask.shape
    side = int(min(h, w, crop) * rng.uniform(0.35, 1.0))
    if side < 16:
        return None
    grown = _near_glare(s.mask)
    best, best_white = None, -1
    for _ in range(10):
        y = int(rng.integers(0, h - side + 1))
        x = int(rng.integers(0, w - side + 1))
        if grown[y : y + side, x : x + side].any():
            continue
        win = s.image[y : y + side, x : x + side]
        if not hard:
            best = win
            break
        white = int(np.count_nonzero(washed_out_map(win, "min") >= HARD_NEGATIVE_LEVEL))
        if white > best_white:
            best, best_white = win, white
    if best is None:
        return None
    zoomed = cv2.resize(best, (crop, crop), interpolation=cv2.INTER_LINEAR)
    return zoomed, np.zeros((crop, crop), bool)


def with_lookalike(image: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``image (h, w, 3) uint8`` with one clipped white shape painted where ``mask (h, w)
    bool`` (the glare) is not, within 4 px: a blob of overlapping ellipses (a clipped
    cloud), a plane from the bottom edge (a snow field, a white floor) or a
    rectangle (a panel, a wall); edges softened by a blur of 0.5-3 px."""
    h, w = mask.shape
    shape = np.zeros((h, w), np.uint8)
    kind = int(rng.integers(0, 3))
    if kind == 0:
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        for _ in range(int(rng.integers(3, 8))):
            c = (int(cx + rng.normal(0, w * 0.12)), int(cy + rng.normal(0, h * 0.06)))
            ax = (
                max(1, int(rng.uniform(0.08, 0.25) * w)),
                max(1, int(rng.uniform(0.05, 0.15) * h)),
            )
            cv2.ellipse(shape, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    elif kind == 1:
        top = rng.uniform(0.4, 0.85) * h
        xs = np.linspace(0, w, 6)
        ys = top + rng.normal(0, h * 0.04, xs.size)
        poly = np.array([*zip(xs, ys, strict=True), (w, h), (0, h)], np.int32)
        cv2.fillPoly(shape, [poly], 1)
    else:
        x0, y0 = rng.uniform(0, 0.8) * w, rng.uniform(0, 0.8) * h
        x1, y1 = x0 + rng.uniform(0.1, 0.5) * w, y0 + rng.uniform(0.05, 0.3) * h
        cv2.rectangle(shape, (int(x0), int(y0)), (int(x1), int(y1)), 1, -1)
    grown = _near_glare(mask)
    sigma = float(rng.uniform(0.5, 3.0))
    alpha = np.asarray(cv2.GaussianBlur(shape.astype(np.float32), (0, 0), sigma), np.float32)
    alpha[grown] = 0.0
    level = float(rng.uniform(250, 255))
    out = image.astype(np.float32) * (1 - alpha[..., None]) + level * alpha[..., None]
    return np.asarray(np.clip(out, 0, 255).round(), np.uint8)


def _batch(
    items: Sequence[Prepared],
    model: ModelConfig,
    train: TrainConfig,
    aug: Any,
    rng: np.random.Generator,
    soft: Mapping[str, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Network inputs ``(B, C, crop, crop) float32``, masks ``(B, 1, crop, crop) float32``
    in {0, 1} and, with ``soft`` (the teachers' maps by image id, :mod:`glaredet.distill`),
    soft targets of the same shape in [0, 1]: the teachers' map warped and cropped with the
    mask, or the mask itself on glare-free, pasted, painted and brightened crops (the teachers saw
    none of those)."""
    xs, ys, qs = [], [], []
    for i, s in enumerate(items):
        image, mask = s.image, s.mask
        own = True  # the crop is the image itself, as the teachers saw it
        if rng.random() < train.negative_crops:
            hard = train.hard_negatives > 0 and rng.random() < train.hard_negatives
            neg = _negative_crop(s, train.crop, rng, hard)
            if neg is not None:
                image, mask = neg
                own = False
        if soft is not None and own:
            out = aug(image=image, mask=mask.astype(np.uint8), masks=[soft[s.id]])
        else:
            out = aug(image=image, mask=mask.astype(np.uint8))
        if own and train.paste_glare > 0 and rng.random() < train.paste_glare:
            others = [d for j, d in enumerate(items) if j != i] or [s]
            donor = others[int(rng.integers(len(others)))]
            pasted, pmask = paste_glare(out["image"], out["mask"] > 0, donor.image, donor.mask, rng)
            out["image"], out["mask"] = pasted, pmask.astype(np.uint8)
            own = False
        if train.lookalikes > 0 and rng.random() < train.lookalikes:
            out["image"] = with_lookalike(out["image"], out["mask"] > 0, rng)
            own = False
        if train.overexpose > 0 and rng.random() < train.overexpose:
            out["image"] = overexposed(out["image"], float(rng.uniform(*OVEREXPOSE_GAIN)))
            own = False
        xs.append(network_input(out["image"], model, resize=False))
        ys.append(out["mask"][None].astype(np.float32))
        if soft is not None:
            q = out["masks"][0] if own else out["mask"]
            qs.append(np.asarray(q, np.float32)[None])
    return np.stack(xs), np.stack(ys), (np.stack(qs) if soft is not None else None)


# ------------------------------------------------------------------ loss, schedule
def _loss(logits: Any, target: Any, train: TrainConfig, soft: Any = None) -> Any:
    value = training_loss(
        logits,
        target,
        train.loss,
        train.pos_weight,
        train.dice_weight,
        train.thin_weight,
        train.edge_weight,
    )
    if soft is not None and train.distill_weight > 0:
        value = value + train.distill_weight * soft_bce(logits, soft)
    return value


def _start_pretrained(network: Any) -> int:
    """Fill every ImageNet-pretrained encoder of ``network`` (:class:`LiteEncoder`) with
    its ImageNet weights; the number of tensors copied (0 for a network without one)."""
    return sum(load_imagenet_weights(m) for m in network.modules() if isinstance(m, LiteEncoder))


def _optimizer(network: Any, train: TrainConfig) -> Any:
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


# ------------------------------------------------------------------ evaluation
def predict_probabilities(
    network: Any, images: Sequence[np.ndarray], model: ModelConfig
) -> list[np.ndarray]:
    """Probabilities ``(h, w) float32`` for images already at network scale."""
    import torch

    network.eval()
    out = []
    with torch.inference_mode():
        for img in images:
            x = torch.from_numpy(network_input(img, model, resize=False))[None]
            out.append(torch.sigmoid(network(x))[0, 0].numpy())
    return out


def _mean_f1(
    probs: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    decision: DecisionConfig,
    images: Sequence[np.ndarray | None],
) -> float:
    f1 = [
        scores(counts(decide(p, decision, with_regions=False, image=v).mask, m))["f1"]
        for p, m, v in zip(probs, masks, images, strict=True)
    ]
    return float(np.mean(f1)) if f1 else 0.0


# The decision p_min is tuned under during training (and that a trained model's config
# starts with): V >= 250 on 0.5% of a region, 1% minimum area. Kept fixed so that training
# results do not depend on later changes of the decision's defaults; the shipped models'
# checks are then chosen by nested cross-validation (glaredet.selection).
TRAIN_DECISION = DecisionConfig(
    p_min=0.5, min_area=0.01, saturation_level=250, min_saturated=0.005, saturation_channel="max"
)


def tune_decision(
    probs: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    base: DecisionConfig | None = None,
    images: Sequence[np.ndarray] | None = None,
) -> tuple[DecisionConfig, dict[str, float]]:
    """Pick ``p_min`` from :data:`P_MIN_GRID` by mean per-image F1 on validation images.

    ``images`` are the validation images at network scale (for the washed-out check).
    """
    base = base or TRAIN_DECISION
    vals: Sequence[np.ndarray | None] = images if images is not None else [None] * len(probs)
    table = {str(p): _mean_f1(probs, masks, replace(base, p_min=p), vals) for p in P_MIN_GRID}
    best = max(P_MIN_GRID, key=lambda p: (table[str(p)], -abs(p - 0.5)))
    return replace(base, p_min=best), table


# ------------------------------------------------------------------ weight averaging
class WeightAverage:
    """An exponential moving average of a network's state: ``avg = decay * avg + (1 -
    decay) * current`` after every optimiser step, for every floating-point tensor
    (weights and batch-norm running statistics); integer buffers (batch-norm step
    counters) are copied. :attr:`network` is a second network holding the average."""

    def __init__(self, network: Any, decay: float) -> None:
        import copy

        if not 0.0 < decay < 1.0:
            raise ValueError(f"decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.network = copy.deepcopy(network)
        self.network.eval()
        for p in self.network.parameters():
            p.requires_grad_(False)

    def update(self, network: Any) -> None:
        import torch

        with torch.no_grad():
            current = network.state_dict()
            for k, avg in self.network.state_dict().items():
                if avg.is_floating_point():
                    avg.mul_(self.decay).add_(current[k], alpha=1.0 - self.decay)
                else:
                    avg.copy_(current[k])


# ------------------------------------------------------------------ checkpoints
def _save_checkpoint(
    path: Path,
    network: Any,
    optimizer: Any,
    state: dict[str, Any],
    average: WeightAverage | None = None,
) -> None:
    from safetensors.torch import save

    tensors = {f"model.{k}": v.detach().contiguous() for k, v in network.state_dict().items()}
    if average is not None:
        for k, v in average.network.state_dict().items():
            tensors[f"ema.{k}"] = v.detach().contiguous()
    opt = optimizer.state_dict()
    for idx, st in opt["state"].items():
        for k, v in st.items():
            tensors[f"opt.{idx}.{k}"] = v.detach().contiguous()
    meta = {"state": json.dumps(state), "param_groups": json.dumps(opt["param_groups"])}
    blob = save(tensors, metadata=meta)
    with atomic_open(path, "wb") as fh:
        fh.write(blob)


def _unreadable_checkpoint(path: Path, exc: Exception) -> GlareDetError:
    return GlareDetError(f"{path}: unreadable checkpoint ({exc}); delete it to start over")


def checkpoint_progress(out_dir: str | os.PathLike[str]) -> tuple[int, int] | None:
    """``(epochs done, epochs of the recipe)`` read from the training checkpoint under
    ``out_dir`` (its header only), or None where there is none. A training stopped part of
    the way leaves its best model so far beside a checkpoint short of its epochs. Raises
    :class:`GlareDetError` for an unreadable checkpoint."""
    from safetensors import SafetensorError, safe_open

    path = Path(out_dir) / CHECKPOINT_NAME
    if not path.is_file():
        return None
    try:
        with safe_open(str(path), framework="pt") as f:
            state = json.loads(f.metadata()["state"])
        return int(state["epoch"]), int(state["train_config"]["epochs"])
    except (SafetensorError, OSError, KeyError, TypeError, ValueError) as exc:
        raise _unreadable_checkpoint(path, exc) from exc


def _load_checkpoint(
    path: Path, network: Any, optimizer: Any, average: WeightAverage | None = None
) -> dict[str, Any]:
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata()
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError) as exc:
        raise _unreadable_checkpoint(path, exc) from exc
    network.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
    if average is not None:
        ema = {k[4:]: v for k, v in tensors.items() if k.startswith("ema.")}
        if not ema:
            raise GlareDetError(f"{path}: checkpoint without weight average; use another --out")
        average.network.load_state_dict(ema)
    opt_state: dict[int, dict[str, Any]] = {}
    for k, v in tensors.items():
        if k.startswith("opt."):
            _, idx, name = k.split(".", 2)
            opt_state.setdefault(int(idx), {})[name] = v
    optimizer.load_state_dict(
        {"state": opt_state, "param_groups": json.loads(meta["param_groups"])}
    )
    return dict(json.loads(meta["state"]))


# ------------------------------------------------------------------ the loop
@dataclass
class TrainResult:
    """Where the model went and how training went."""

    out_dir: Path
    best_epoch: int
    best_val_f1: float
    decision: DecisionConfig
    history: list[dict[str, float]] = field(default_factory=list)


def share_of_ids(ids: Sequence[str], share: float, seed: int) -> list[str]:
    """The seeded ``share`` of ``ids`` that :attr:`TrainConfig.train_share` keeps, sorted.

    ``round(len(ids) * share)`` ids, at least 2 (training needs two images) and at most all
    of them: the first of one permutation of the sorted ids, seeded by ``seed`` alone, so
    that a smaller share's ids are always among a larger share's.
    """
    order = sorted(ids)
    n = min(len(order), max(2, round(len(order) * share)))
    perm = np.random.default_rng([seed, 11]).permutation(len(order))
    return sorted(order[i] for i in perm[:n])


def _split(ids: Sequence[str], fraction: float, seed: int) -> tuple[list[str], list[str]]:
    order = sorted(ids)
    n_val = round(len(order) * fraction) if fraction > 0 else 0
    if fraction > 0 and len(order) > 1:
        n_val = min(max(1, n_val), len(order) - 1)
    perm = np.random.default_rng([seed, 7]).permutation(len(order))
    val = sorted(order[i] for i in perm[:n_val])
    return [i for i in order if i not in set(val)], val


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
    order = rng.permutation(len(data))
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
        x, y, q = _batch([data[i] for i in idx], model, train, aug, rng, soft)
        for g in optimizer.param_groups:
            g["lr"] = lr_at(epoch * steps + b, total, train) * g.get("lr_scale", 1.0)
        optimizer.zero_grad(set_to_none=True)
        xt = torch.from_numpy(x)
        if train.channels_last:
            xt = xt.contiguous(memory_format=torch.channels_last)
        qt = torch.from_numpy(q) if q is not None else None
        loss = _loss(network(xt), torch.from_numpy(y), train, qt)
        loss.backward()
        optimizer.step()
        if average is not None:
            average.update(network)
        losses.append(float(loss.detach()))
        bar.set_postfix(loss=f"{np.mean(losses):.4f}")
    return float(np.mean(losses))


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
) -> TrainResult:
    """Train on prepared samples; write the best model (by validation F1) to ``out_dir``.

    The validation images (checkpoint selection and the floor) are a seeded
    ``train.val_fraction`` of ``data``, or exactly ``val_ids`` when given (e.g. another
    model's, :func:`held_out_ids`, so that an ensemble of the two keeps a common held-out
    set). ``out_dir`` receives ``config.json`` + ``model.safetensors`` (the model, updated when
    validation F1 improves) and ``checkpoint.safetensors`` (after every epoch, for
    ``resume``). Without ``resume`` an existing checkpoint is an error.

    ``teacher_dirs``: the trained models that teach when ``train.distill_weight > 0`` (one
    per recipe of ``train.teachers``, trained without this training's test images); their
    maps of the training images are computed once, before the first epoch.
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
    if train.drop_red_masks:
        red = {d.id for d in data if mask_style(d.white_share) == "red"}
        data = [d for d in data if d.id not in red]
        if val_ids is not None:
            val_ids = [i for i in val_ids if i not in red]
        say(f"drop_red_masks: left out {len(red)} images with red masks: {', '.join(sorted(red))}")
    if train.train_share < 1.0:
        kept = set(share_of_ids([d.id for d in data], train.train_share, train.seed))
        left = len(data) - len(kept)
        data = [d for d in data if d.id in kept]
        if val_ids is not None:
            val_ids = [i for i in val_ids if i in kept]
        say(f"train_share {train.train_share:g}: {len(data)} images take part, {left} left out")
    if len(data) < 2:
        raise DatasetError(f"need at least 2 training images, got {len(data)}")
    if train.threads:
        torch.set_num_threads(train.threads)
        cv2.setNumThreads(train.threads)
    by_id = {d.id: d for d in data}
    if val_ids is None:
        train_ids, val_ids = _split(list(by_id), train.val_fraction, train.seed)
    else:
        val_ids = sorted(set(val_ids))
        absent = [i for i in val_ids if i not in by_id]
        if absent:
            raise DatasetError(
                f"validation ids not among the training images: {absent[:5]}; "
                "hold out only images of this dataset"
            )
        held = set(val_ids)
        train_ids = [i for i in sorted(by_id) if i not in held]
        if not train_ids:
            raise DatasetError("every image is a validation image; nothing left to train on")
    tr = [by_id[i] for i in train_ids]
    va = [by_id[i] for i in val_ids]
    soft = None
    if train.distill_weight > 0:
        if not teacher_dirs:
            raise GlareDetError(
                f"the recipe learns from teachers ({', '.join(train.teacher_recipes)}): give "
                "their trained models (glaredet train --teacher DIR, one per teacher)"
            )
        if len(teacher_dirs) != len(train.teacher_recipes):
            raise GlareDetError(
                f"the recipe learns from {len(train.teacher_recipes)} teachers "
                f"({', '.join(train.teacher_recipes)}) but {len(teacher_dirs)} were given; "
                "give one trained model per teacher"
            )
        soft = teacher_maps(tr, model, teacher_dirs, progress=progress)
        say(f"distillation: {len(teacher_dirs)} teachers' maps of {len(tr)} training images")
    elif teacher_dirs:
        raise GlareDetError(
            "teacher models were given but the recipe does not distil (distill_weight 0); "
            "use a recipe with teachers"
        )
    torch.manual_seed(train.seed)
    network = build_model(model)
    if not (resume and ckpt.exists()):  # a resumed run takes every weight from its checkpoint
        pretrained = _start_pretrained(network)
        if pretrained:
            say(f"the RGB encoder starts from ImageNet weights ({pretrained} tensors)")
    if train.channels_last:
        network = network.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    optimizer = _optimizer(network, train)
    state: dict[str, Any] = {
        "epoch": 0,
        "history": [],
        "best_val_f1": -1.0,
        "best_epoch": -1,
        "decision": TRAIN_DECISION.to_dict(),
        "train_config": train.to_dict(),
        "model_config": model.to_dict(),
        "val_ids": val_ids,
    }
    average = WeightAverage(network, train.ema) if train.ema > 0 else None
    if resume and ckpt.exists():
        state = _load_checkpoint(ckpt, network, optimizer, average)
        if (
            recipe_identity(state["train_config"]) != train.identity()
            or state["model_config"] != model.to_dict()
        ):
            raise GlareDetError(f"{ckpt} was made with another recipe; use another --out")
        if state["val_ids"] != val_ids:
            raise GlareDetError(
                f"{ckpt} held out other validation images; resume with the same --val-like "
                "(or none) as the run that made it, or use another --out"
            )
    aug = _augmenter(train)
    bar = tqdm(
        total=train.epochs,
        initial=state["epoch"],
        desc="training",
        unit="epoch",
        disable=not progress,
    )
    for epoch in range(state["epoch"], train.epochs):
        t0 = time.perf_counter()
        loss = _one_epoch(network, optimizer, tr, model, train, epoch, aug, progress, average, soft)
        judged = average.network if average is not None else network
        val_f1, decision = float("nan"), TRAIN_DECISION
        table: dict[str, float] = {}
        if va:
            probs = predict_probabilities(judged, [s.image for s in va], model)
            decision, table = tune_decision(
                probs, [s.mask for s in va], images=[s.image for s in va]
            )
            val_f1 = table[str(decision.p_min)]
        rec = {
            "epoch": epoch + 1,
            "loss": loss,
            "val_f1": val_f1 if va else None,  # strict JSON: no NaN without a validation set
            "p_min": decision.p_min,
            "seconds": time.perf_counter() - t0,
        }
        state["history"].append(rec)
        improved = not va or val_f1 > state["best_val_f1"]
        if improved:
            state["best_val_f1"] = val_f1 if va else float("nan")
            state["best_epoch"] = epoch + 1
            state["decision"] = decision.to_dict()
            info = {
                "recipe": train.to_dict(),
                "epoch": epoch + 1,
                "val_f1": rec["val_f1"],
                "val_p_min_table": table,
                "train_ids": len(tr),
                "val_ids": val_ids,
                **(
                    {"teacher_dirs": [str(t) for t in teacher_dirs or []]}
                    if soft is not None
                    else {}
                ),
                **(extra_info or {}),
            }
            save_model(out, judged, decision, info)
        state["epoch"] = epoch + 1
        _save_checkpoint(ckpt, network, optimizer, state, average)
        say(json.dumps(rec))
        bar.update(1)
        bar.set_postfix(
            loss=f"{loss:.4f}",
            val_f1=f"{val_f1:.3f}",
            best=f"{state['best_val_f1']:.3f}@{state['best_epoch']}",
        )
    bar.close()
    return TrainResult(
        out,
        int(state["best_epoch"]),
        float(state["best_val_f1"]),
        DecisionConfig.from_dict(state["decision"]),
        list(state["history"]),
    )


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
) -> TrainResult:
    """Train on the complete pairs of a dataset folder (or only those in ``ids``),
    validating on ``val_ids`` when given, distilling from ``teacher_dirs`` when the recipe
    does (see :func:`train_prepared`)."""
    samples = [s for s in find_samples(data_dir) if s.complete]
    if ids is not None:
        wanted = set(ids)
        samples = [s for s in samples if s.id in wanted]
    if not samples:
        raise DatasetError(f"{data_dir}: no usable image/mask pair to train on")
    data = prepare(samples, model.input_size, progress=progress)
    return train_prepared(
        data,
        model,
        train_config,
        out_dir,
        resume=resume,
        progress=progress,
        log=log,
        extra_info={"images": len(data), **(extra or {})},
        val_ids=val_ids,
        teacher_dirs=teacher_dirs,
    )


def held_out_ids(model_dir: str | os.PathLike[str]) -> list[str]:
    """The validation images a trained model held out (``val_ids`` of its config.json)."""
    files = read_model_files(model_dir)
    ids = files.training.get("val_ids")
    if not ids:
        raise ModelFileError(
            model_dir,
            "its config.json records no held-out validation images (val_ids); "
            "give a model trained by glaredet train",
        )
    return [str(i) for i in ids]
