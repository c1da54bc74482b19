"""Named input checks shared by the public functions.

- :func:`check_rgb_image`: an image array as the detector takes it;
- :func:`check_fields`: the fields of a config read from a file (``config.json``, ONNX
  metadata, a recipe) hold whatever the file says, so every field is checked when the
  config is made, a type and a range each: a wrong one fails at load with one line
  naming it, not later per image or silently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from glaredet.errors import InvalidImageError

__all__ = ["Field", "check_fields", "check_rgb_image"]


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


@dataclass(frozen=True)
class Field:
    """What one field must be: ``kind`` ``"int"``, ``"number"``, ``"bool"`` or ``"str"``,
    for numbers the closed range ``[lo, hi]`` (None: unbounded), and a ``note`` that the
    range's message adds (what the field means)."""

    kind: str
    lo: float | None = None
    hi: float | None = None
    note: str = ""

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not such a field, or None."""
        if self.kind == "bool":
            return None if isinstance(value, bool) else "true or false"
        if self.kind == "str":
            return None if isinstance(value, str) else "a string"
        is_int = isinstance(value, int) and not isinstance(value, bool)
        if self.kind == "int" and not is_int:
            return "an integer"
        if self.kind == "number" and not (is_int or isinstance(value, float)):
            return "a number"
        if not math.isfinite(value):
            return "a finite number"
        low = self.lo is not None and value < self.lo
        high = self.hi is not None and value > self.hi
        if low or high:
            return self._range()
        return None

    def _range(self) -> str:
        if self.lo is not None and self.hi is not None:
            text = f"in [{self.lo:g}, {self.hi:g}]"
        else:
            text = f">= {self.lo:g}" if self.lo is not None else f"<= {self.hi:g}"
        return f"{text} ({self.note})" if self.note else text


def check_fields(obj: Any, rules: dict[str, Field]) -> None:
    """Check every field of ``obj`` named in ``rules``.

    Raises:
        ValueError: ``"<field> must be <what>, got <value>"`` for the first wrong field.
    """
    for name, rule in rules.items():
        value = getattr(obj, name)
        why = rule.problem(value)
        if why is not None:
            raise ValueError(f"{name} must be {why}, got {value!r}")
