"""Ensembles: several trained models as one, their glare probabilities averaged.

Models trained on different representations see glare differently; the mean of their
probabilities is better than any one of them (out of fold: ``python -m lab cv-ensemble``,
``results/cv_ensemble/``). :func:`build_ensemble` joins trained model directories into
one model directory — a :class:`glaredet.modelconfig.ModelConfig` with ``members`` and
one safetensors file holding every member's weights — that loads, detects, exports to
ONNX and benchmarks like any other model.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from glaredet.decision import ensemble_decision
from glaredet.modelconfig import ModelConfig
from glaredet.modelio import load_network, read_model_files, save_model

__all__ = ["build_ensemble"]

# what an ensemble's config.json keeps of each member's training record
MEMBER_KEYS = ("recipe_name", "recipe", "epoch", "val_f1", "dataset_version")


def build_ensemble(
    model_dirs: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str]
) -> Path:
    """Write the ensemble of the models in ``model_dirs`` to ``out_dir``.

    The members must share ``input_size``, ``window`` and ``depth`` and not be ensembles
    themselves (ValueError otherwise). The decision is
    :func:`glaredet.decision.ensemble_decision` of the members' (as ``glaredet
    cv-ensemble`` scores it); ``python -m lab set-decision`` can then set the checks chosen for
    the ensemble. ``val_ids`` are the
    images that every member held out of its training.
    """
    if not model_dirs:
        raise ValueError("an ensemble needs at least one model directory")
    files = [read_model_files(d) for d in model_dirs]
    config = ModelConfig.ensemble([f.model for f in files])
    from glaredet.model import EnsembleNet

    net = EnsembleNet(config)
    for member, f in zip(net.members, files, strict=True):
        member.load_state_dict(load_network(f).state_dict(), strict=True)
    decision = ensemble_decision([f.decision for f in files])
    held_out = set.intersection(*(set(f.training.get("val_ids", [])) for f in files))
    training: dict[str, Any] = {
        "ensemble_of": [
            {"path": str(f.path), **{k: f.training[k] for k in MEMBER_KEYS if k in f.training}}
            for f in files
        ],
        "val_ids": sorted(held_out),
    }
    return save_model(out_dir, net.eval(), decision, training)
