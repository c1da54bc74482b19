"""Validation during training: probabilities at network scale, the tuned floor, and the
frame score fitted on the validation frames of every kind."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from glaredet.decision import P_MIN_GRID, DecisionConfig, decide
from glaredet.framescore import fit_frame_score, frame_features
from glaredet.metrics import counts, scores
from glaredet.model import ModelConfig
from glaredet.preprocess import network_input

__all__ = [
    "TRAIN_DECISION",
    "fit_frame_decision",
    "frame_labels",
    "predict_probabilities",
    "tune_decision",
]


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
# checks are then chosen by nested cross-validation (the lab's nested selection, lab.selection).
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


def frame_labels(samples: Sequence[Any]) -> list[bool]:
    """Whether each :class:`~glaredet.training.data.Prepared` frame has glare: a mask frame
    with a glare pixel or a box frame (a clear frame has none)."""
    return [s.kind == "boxes" or (s.kind == "mask" and bool(s.mask.any())) for s in samples]


def fit_frame_decision(
    network: Any, samples: Sequence[Any], model: ModelConfig, decision: DecisionConfig
) -> DecisionConfig | None:
    """``decision`` with a frame score (:func:`glaredet.framescore.fit_frame_score`) fitted
    on ``samples`` (validation frames at network scale) as ``network`` sees them; None
    unless they hold frames with glare and frames without."""
    labels = frame_labels(samples)
    if all(labels) or not any(labels):
        return None
    probs = predict_probabilities(network, [s.image for s in samples], model)
    features = [frame_features(p, s.image) for p, s in zip(probs, samples, strict=True)]
    return replace(decision, frame_score=fit_frame_score(features, labels))
