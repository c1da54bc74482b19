"""Weight-space ensembling: a fine-tuned model blended with the model it started from.

Fine-tuning the shipped default on other cameras teaches it their glare and their clear
frames but moves its masks of the release (``TrainConfig.blend``, docs/RESULTS.md).
Averaging the two models' weights, ``(1 - share) * start + share * tuned``, keeps most of
both (weight-space ensembling, as in WiSE-FT: Wortsman et al., "Robust fine-tuning of
zero-shot models", 2022). Both networks must be the same architecture; the batch-norm
statistics are blended like every other floating tensor, and integer buffers (batch
counters) are the fine-tuned model's.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from glaredet.errors import GlareDetError

__all__ = ["blend_weights"]


def blend_weights(
    start: Mapping[str, Any], tuned: Mapping[str, Any], share: float
) -> dict[str, Any]:
    """``(1 - share) * start + share * tuned`` of each floating tensor of two state dicts
    of one network (torch tensors, same keys and shapes); ``share`` in [0, 1]. Integer
    tensors are ``tuned``'s.

    Raises:
        GlareDetError: the two state dicts are not of one network.
    """
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"share must be in [0, 1], got {share}")
    if start.keys() != tuned.keys():
        raise GlareDetError("the models to blend are not of one network (their tensors differ)")
    out = {}
    for k, t in tuned.items():
        s = start[k]
        if tuple(s.shape) != tuple(t.shape):
            raise GlareDetError(
                f"the models to blend differ in {k}: {tuple(s.shape)} against {tuple(t.shape)}"
            )
        out[k] = (
            (s.double() * (1.0 - share) + t.double() * share).to(t.dtype)
            if t.is_floating_point()
            else t.clone()
        )
    return out
