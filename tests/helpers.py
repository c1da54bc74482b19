"""Test helpers: a small synthetic dataset in the released layout."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from glaredet.io import write_image
from glaredet.synthetic import example_scene


def make_synthetic_dataset(root: Path, n: int = 6, size: tuple[int, int] = (64, 48)) -> Path:
    for i in range(n):
        image, mask = example_scene(*size, seed=i)
        d = root / "RGB" / f"try_{i:03d}"
        write_image(d / "images" / f"try_{i:03d}.jpg", image)
        write_image(d / "masks" / f"try_{i:03d}_GT.jpg", mask.astype(np.uint8) * 255)
    return root


def train_stopped_after_first_epoch(data: Path, model: Any, train_config: Any, out: Path) -> None:
    """Train into ``out`` and stop as a Ctrl-C would, right after epoch 1's checkpoint."""
    import pytest

    from glaredet.training import train

    def stop_after_first_epoch(msg: str) -> None:
        if '"epoch": 1' in msg:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(data, model, train_config, out, progress=False, log=stop_after_first_epoch)
