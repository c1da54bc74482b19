"""glaredet: find glare in camera images.

Quick start::

    from glaredet import GlareDetector
    from glaredet.io import read_image

    det = GlareDetector.from_pretrained()
    result = det.detect(read_image("frame.jpg"))   # (H, W, 3) uint8 RGB in
    result.has_glare, result.mask                 # bool, (H, W) bool
"""

from __future__ import annotations

import os

# OpenCV's decoders refuse images over this many pixels (glaredet.io.MAX_PIXELS); it is
# read when cv2 is first imported, so it is set before any glaredet module imports it
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", "100000000")
# and OpenCV's own messages (a TIFF decoder's complaints) stay off stderr, where each
# failure is one line of ours
os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")

from glaredet.errors import (
    DatasetError,
    GlareDetError,
    ImageReadError,
    InvalidImageError,
    ModelFileError,
    OutputPathError,
    UnknownNameError,
)

__version__ = "0.1.0"


def __getattr__(name: str) -> object:
    # loaded on first use, so that `import glaredet` stays light
    if name == "GlareDetector":
        from glaredet.detector import GlareDetector

        return GlareDetector
    if name == "GlareResult":
        from glaredet.decision import GlareResult

        return GlareResult
    raise AttributeError(f"module 'glaredet' has no attribute {name!r}")


__all__ = [
    "DatasetError",
    "GlareDetError",
    "GlareDetector",
    "GlareResult",
    "ImageReadError",
    "InvalidImageError",
    "ModelFileError",
    "OutputPathError",
    "UnknownNameError",
    "__version__",
]
