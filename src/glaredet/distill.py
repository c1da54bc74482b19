"""Teachers for distillation: the averaged maps of trained networks as soft targets.

An ensemble of networks scores higher than any one of them (docs/EXPERIMENTS.md) but costs
one network pass per member. Distillation trains one network towards the ensemble's
averaged probabilities as well as towards the masks (``TrainConfig.distill_weight``,
:func:`glaredet.losses.soft_bce`), so that one pass may keep some of the ensemble's gain.

The teachers' maps are computed once per training, on the training images at network
scale, and then cropped and warped with their masks by the augmentation. A teacher must
read the same input as the student (representations, contrast window, input size), and
must not have trained on the student's test images: the cross-validation takes the fold
models of the same fold (the lab's ``lab.experiments.run_cv``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from glaredet.errors import GlareDetError
from glaredet.model import ModelConfig
from glaredet.modelio import load_network, read_model_files

if TYPE_CHECKING:
    from glaredet.training.data import Prepared

__all__ = ["check_teacher", "teacher_maps"]


def check_teacher(
    teacher: ModelConfig, student: ModelConfig, where: str | os.PathLike[str]
) -> None:
    """Raise :class:`GlareDetError` unless ``teacher`` reads the input ``student`` does
    (the same representations, contrast window and input size; width, depth and the kind
    of convolution may differ)."""
    for name in ("representations", "window", "input_size"):
        a, b = getattr(teacher, name), getattr(student, name)
        if a != b:
            raise GlareDetError(
                f"teacher {where}: its {name} is {a}, the student's {b}; give a teacher "
                "trained on the same input (representations, window and input size)"
            )


def teacher_maps(
    data: Sequence[Prepared],
    student: ModelConfig,
    teacher_dirs: Sequence[str | os.PathLike[str]],
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """The teachers' mean probability ``(h, w) float32`` in [0, 1] for every image of
    ``data`` (at network scale), by image id.

    Raises :class:`GlareDetError` when there is no teacher, and
    :class:`~glaredet.errors.ModelFileError` for a directory that holds no valid model.
    """
    from tqdm import tqdm

    from glaredet.training.validate import predict_probabilities

    if not teacher_dirs:
        raise GlareDetError("distillation needs at least one teacher model (--teacher DIR)")
    sums: dict[str, np.ndarray] = {}
    for path in teacher_dirs:
        files = read_model_files(path)
        check_teacher(files.model, student, path)
        network = load_network(files)
        images = tqdm(
            [d.image for d in data],
            desc=f"teacher {Path(path).name}",
            unit="img",
            leave=False,
            disable=not progress,
        )
        for d, p in zip(data, predict_probabilities(network, images, files.model), strict=True):
            sums[d.id] = sums[d.id] + p if d.id in sums else p.astype(np.float32)
    n = float(len(teacher_dirs))
    return {k: np.clip(v / n, 0.0, 1.0).astype(np.float32) for k, v in sums.items()}
