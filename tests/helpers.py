"""Test helpers: a small synthetic dataset in the released layout, and tiny sources of
every kind with a manifest."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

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


def flat_image(path: Path, bright: tuple[slice, slice] | None = None) -> Path:
    """A 64x64 RGB PNG of grey 40, white (255) in ``bright``."""
    a = np.full((64, 64, 3), 40, np.uint8)
    if bright is not None:
        a[bright] = 255
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(a).save(path)
    return path


def mixed_sources(root: Path) -> Path:
    """A box source (a 16x16 sun boxed exactly, a headlight boxed on dark road; a dark
    frame with no box), a glare-free frame that is bright, and a mask pair."""
    b = root / "boxes"
    (b / "data.yaml").parent.mkdir(parents=True)
    (b / "data.yaml").write_text("names: [headlights, sun]\n")
    flat_image(b / "images" / "sun.png", (slice(8, 24), slice(8, 24)))
    (b / "labels").mkdir()
    # sun: x, y 8..24 -> cx = cy = 16/64, w = h = 16/64; headlight on the dark bottom left
    (b / "labels" / "sun.txt").write_text("1 0.25 0.25 0.25 0.25\n0 0.125 0.875 0.125 0.125\n")
    flat_image(b / "images" / "dark.png")
    (b / "labels" / "dark.txt").write_text("")
    flat_image(root / "free" / "white_wall.png", (slice(0, 64), slice(0, 32)))
    m = root / "masks"
    flat_image(m / "images" / "a.png", (slice(8, 24), slice(8, 24)))  # predicted: 16 x 16
    mask = np.zeros((64, 64), np.uint8)
    mask[8:16, 8:24] = 255  # the true glare: the upper half of it
    (m / "masks").mkdir()
    Image.fromarray(mask).save(m / "masks" / "a.png")
    manifest = root / "m.toml"
    manifest.write_text(
        '[[source]]\nname = "boxes"\nkind = "boxes"\npath = "boxes"\n'
        "classes = { sun = true, headlights = true }\n"
        '[[source]]\nname = "free"\nkind = "frames"\npath = "free"\n'
        '[[source]]\nname = "masks"\nkind = "masks"\npath = "masks"\n'
        '[[source]]\nname = "train-only"\nkind = "frames"\npath = "free"\nrole = "train"\n'
    )
    return manifest


def header_only_png(path: Path, w: int, h: int) -> Path:
    """A PNG of 57 bytes whose header claims ``w`` x ``h`` pixels and that holds no pixel
    data: a decompression bomb's header, to be refused before decoding."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + data))
        return struct.pack(">I", len(data)) + kind + data + crc

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b""))
    return path


# Chromium's flags for the browser tests: as root, on a machine with no network (no
# sandbox, and none of Chromium's own calls out)
BROWSER_FLAGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
