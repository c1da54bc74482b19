"""Named input checks shared by the public functions."""

from __future__ import annotations

import numpy as np

from glaredet.errors import InvalidImageError

__all__ = ["check_rgb_image"]


def check_rgb_image(image: object, name: str = "image") -> np.ndarray:
    """Check that ``image`` is an ``(H, W, 3) uint8`` RGB array with H, W >= 1.

    Returns the array unchanged (made C-contiguous). Raises InvalidImageError otherwise,
    saying what came and how to convert it (``glaredet.io.to_rgb8`` turns grayscale,
    RGBA, 16-bit and float arrays into this form).
    """
    if not isinstance(image, np.ndarray):
        raise InvalidImageError(
            f"{name} must be a numpy array (H, W, 3) uint8 RGB, got {type(image).__name__}"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        raise InvalidImageError(
            f"{name} must have shape (H, W, 3), got {image.shape}; "
            "use glaredet.io.to_rgb8 for grayscale or RGBA arrays"
        )
    if image.dtype != np.uint8:
        raise InvalidImageError(
            f"{name} must be uint8, got {image.dtype}; use glaredet.io.to_rgb8 to convert"
        )
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise InvalidImageError(f"{name} is empty: shape {image.shape}")
    return np.ascontiguousarray(image)
