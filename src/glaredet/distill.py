"""Teachers for distillation: the averaged maps of trained networks as soft targets.

An ensemble of networks scores higher than any one of them (docs/EXPERIMENTS.md) but costs
one network pass per member. Distillation trains one network towards the ensemble's
averaged probabilities as well as towards the masks (``TrainConfig.distill_weight``,
:func:`glaredet.losses.soft_bce`), so that one pass may keep some of the ensemble's gain.

The teachers' maps are computed once per training, on the training images, and then
cropped and warped with their masks by the augmentation. A teacher reads the images at its
own input size and computes its own representations: a student may be smaller in any way
(input size, width, depth, encoder) and read other representations. Where a teacher's
input size is the student's it reads the student's prepared images; otherwise the same
samples prepared at its size (``load_at``), and its maps are resized to the student's
(area-averaged when smaller). A teacher must not have trained on the student's test
images: the cross-validation takes the fold models of the same fold (the lab's
``lab.experiments.run_cv``), leave-source-out the teacher that left out the same sources.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from glaredet.errors import GlareDetError
from glaredet.model import ModelConfig
from glaredet.modelio import load_network, read_model_files

if TYPE_CHECKING:
    from glaredet.training.data import Prepared

__all__ = ["at_student_scale", "teacher_maps"]

# the samples of a training prepared at another input size (long side in pixels)
LoadAt = Callable[[int], Sequence["Prepared"]]


def at_student_scale(prob: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A teacher's map ``prob (h', w') float32`` at the student's image size ``shape[:2]``
    ``= (h, w)``: area-averaged where it shrinks, bilinear where it grows, clipped to
    [0, 1]. ``-> (h, w) float32``."""
    h, w = int(shape[0]), int(shape[1])
    if prob.shape == (h, w):
        return prob.astype(np.float32, copy=False)
    shrink = prob.shape[0] >= h and prob.shape[1] >= w
    method = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    out = cv2.resize(np.asarray(prob, np.float32), (w, h), interpolation=method)
    return np.clip(out, 0.0, 1.0).astype(np.float32, copy=False)


def _teacher_images(
    data: Sequence[Prepared],
    student: ModelConfig,
    teacher: ModelConfig,
    where: str | os.PathLike[str],
    load_at: LoadAt | None,
) -> list[np.ndarray]:
    """The images ``teacher`` reads for ``data``: the student's own where the input sizes
    match, else the same samples prepared at the teacher's size by ``load_at``."""
    if teacher.input_size == student.input_size:
        return [d.image for d in data]
    if load_at is None:
        raise GlareDetError(
            f"teacher {where}: its input_size is {teacher.input_size}, the student's "
            f"{student.input_size}, and this training cannot prepare its images at the "
            "teacher's size; train from a dataset folder or manifest (glaredet train), or "
            "give a teacher of the student's input size"
        )
    by_id = {p.id: p for p in load_at(teacher.input_size)}
    absent = [d.id for d in data if d.id not in by_id]
    if absent:
        raise GlareDetError(
            f"teacher {where}: {len(absent)} training images were not prepared at its input "
            f"size (e.g. {absent[0]}); the loader must give the training's own samples"
        )
    return [by_id[d.id].image for d in data]


def teacher_maps(
    data: Sequence[Prepared],
    student: ModelConfig,
    teacher_dirs: Sequence[str | os.PathLike[str]],
    progress: bool = True,
    load_at: LoadAt | None = None,
) -> dict[str, np.ndarray]:
    """The teachers' mean probability ``(h, w) float32`` in [0, 1] for every image of
    ``data`` (at the student's network scale, the size of its ``image``), by image id.

    ``load_at(size)``: the same samples prepared at long side ``size``, for a teacher
    whose input size is not the student's (:func:`_teacher_images`); its maps are brought
    to the student's scale by :func:`at_student_scale`.

    Raises :class:`GlareDetError` when there is no teacher or a teacher of another size
    without ``load_at``, and
    :class:`~glaredet.errors.ModelFileError` for a directory that holds no valid model.
    """
    from tqdm import tqdm

    from glaredet.training.validate import predict_probabilities

    if not teacher_dirs:
        raise GlareDetError("distillation needs at least one teacher model (--teacher DIR)")
    sums: dict[str, np.ndarray] = {}
    load_at = functools.cache(load_at) if load_at is not None else None  # once per size
    for path in teacher_dirs:
        files = read_model_files(path)
        network = load_network(files)
        images = tqdm(
            _teacher_images(data, student, files.model, path, load_at),
            desc=f"teacher {Path(path).name}",
            unit="img",
            leave=False,
            disable=not progress,
        )
        for d, p in zip(data, predict_probabilities(network, images, files.model), strict=True):
            p = at_student_scale(p, d.image.shape)
            sums[d.id] = sums[d.id] + p if d.id in sums else p
    n = float(len(teacher_dirs))
    return {k: np.clip(v / n, 0.0, 1.0).astype(np.float32) for k, v in sums.items()}
