"""Training and fine-tuning one model from a recipe on a dataset.

One concern per module: :mod:`~glaredet.training.config` (the training config),
:mod:`~glaredet.training.recipes` (recipes as JSON files, the shipped ones by name),
:mod:`~glaredet.training.data` (samples at network scale, splits),
:mod:`~glaredet.training.augment` (the crops of a batch),
:mod:`~glaredet.training.validate` (validation and the tuned floor),
:mod:`~glaredet.training.checkpoints` (resume) and :mod:`~glaredet.training.loop` (the
loop, :func:`train`).
"""

from glaredet.training.augment import with_lookalike
from glaredet.training.checkpoints import CHECKPOINT_NAME, WeightAverage, checkpoint_progress
from glaredet.training.config import MAX_COLOR_JITTER, TrainConfig, recipe_identity
from glaredet.training.data import Prepared, held_out_ids, network_mask, prepare, share_of_ids
from glaredet.training.loop import TrainResult, lr_at, train, train_prepared
from glaredet.training.recipes import (
    RECIPE_DIR,
    RECIPES,
    SHIPPED_DEFAULT_RECIPE,
    read_recipe,
    recipe,
    write_recipe,
)
from glaredet.training.validate import TRAIN_DECISION, predict_probabilities, tune_decision

__all__ = [
    "CHECKPOINT_NAME",
    "MAX_COLOR_JITTER",
    "RECIPES",
    "RECIPE_DIR",
    "SHIPPED_DEFAULT_RECIPE",
    "TRAIN_DECISION",
    "Prepared",
    "TrainConfig",
    "TrainResult",
    "WeightAverage",
    "checkpoint_progress",
    "held_out_ids",
    "lr_at",
    "network_mask",
    "predict_probabilities",
    "prepare",
    "read_recipe",
    "recipe",
    "recipe_identity",
    "share_of_ids",
    "train",
    "train_prepared",
    "tune_decision",
    "with_lookalike",
    "write_recipe",
]
