"""The input-size policy shared by detection and training.

An image of any size is resized so that its **long side** equals the model's
``input_size`` (area interpolation when shrinking, bilinear when enlarging; the short side
is rounded and at least 1 px). The representations are computed on the resized image,
the network pads it to a multiple of ``2 ** depth`` internally, the decision runs on the
network's map, and only its final mask and the probabilities are brought back to the
input's size (:mod:`glaredet.decision`). Working at a fixed
scale keeps the cost per frame constant (a 5184x3456 photo costs what a 640x480 frame
does, plus decoding and the final upsampling) and matches how the network was trained.
"""

from __future__ import annotations

import cv2
import numpy as np

from glaredet import representations as reps
from glaredet.checks import check_rgb_image
from glaredet.modelconfig import ModelConfig
from glaredet.representations import value_channel

__all__ = ["network_input", "resize_long_side", "scaled_size", "value_channel"]


def scaled_size(width: int, height: int, long_side: int) -> tuple[int, int]:
    """``(width, height)`` scaled so that the longer one is ``long_side`` (each >= 1)."""
    s = long_side / max(width, height)
    return max(1, round(width * s)), max(1, round(height * s))


def resize_long_side(image: np.ndarray, long_side: int) -> np.ndarray:
    """``(H, W, 3) uint8 -> (h, w, 3) uint8`` with ``max(h, w) == long_side``."""
    image = check_rgb_image(image)
    h, w = image.shape[:2]
    nw, nh = scaled_size(w, h, long_side)
    if (nw, nh) == (w, h):
        return image
    interp = cv2.INTER_AREA if nw * nh < w * h else cv2.INTER_LINEAR
    return cv2.resize(image, (nw, nh), interpolation=interp)


def network_input(image: np.ndarray, config: ModelConfig, resize: bool = True) -> np.ndarray:
    """The network's input for one image: ``(H, W, 3) uint8 -> (C, h, w) float32`` in [0, 1].

    With ``resize`` (detection) the image is first brought to ``config.input_size``;
    training passes crops that are already at network scale.
    """
    small = resize_long_side(image, config.input_size) if resize else check_rgb_image(image)
    return reps.compute(small, config.representations, window=config.window, channels_first=True)
