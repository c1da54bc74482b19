"""glaredet: find glare in camera images.

Quick start::

    from glaredet import representations
    maps = representations.compute(image, ["rgb", "photometric"])  # (H, W, 6) float32
"""

from __future__ import annotations

from glaredet.errors import (
    DatasetError,
    GlareDetError,
    ImageReadError,
    InvalidImageError,
    ModelFileError,
    UnknownNameError,
)

__version__ = "0.1.0"

__all__ = [
    "DatasetError",
    "GlareDetError",
    "ImageReadError",
    "InvalidImageError",
    "ModelFileError",
    "UnknownNameError",
    "__version__",
]
