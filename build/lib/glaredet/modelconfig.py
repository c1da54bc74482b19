"""What defines a network: :class:`ModelConfig` (JSON-serialisable, no torch needed).

Kept apart from :mod:`glaredet.model` so that inference with onnxruntime reads a model's
config without importing torch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from glaredet import representations as reps

__all__ = ["ModelConfig"]


@dataclass(frozen=True)
class ModelConfig:
    """What defines a network. All fields are JSON-serialisable.

    Attributes:
        representations: non-empty subset of ``rgb, hsv, contrast, photometric``,
            stored in canonical order.
        width: channels of the first level of each branch (doubling per level).
        depth: number of 2x2 poolings (the paper's U-Net uses 4).
        input_size: long side, in pixels, the image is resized to before the network.
        window: contrast window of the representations.
        separable: depthwise-separable 3x3 convolutions (cheaper) instead of full ones.
    """

    representations: tuple[str, ...] = ("rgb", "photometric")
    width: int = 16
    depth: int = 4
    input_size: int = 320
    window: int = reps.DEFAULT_WINDOW
    separable: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "representations", reps.canonical(self.representations))
        if self.width < 1:
            raise ValueError(f"width must be >= 1, got {self.width}")
        if not 1 <= self.depth <= 6:
            raise ValueError(f"depth must be in 1..6, got {self.depth}")
        if self.input_size < 2**self.depth:
            raise ValueError(f"input_size must be >= {2**self.depth}, got {self.input_size}")

    @property
    def in_channels(self) -> tuple[int, ...]:
        return tuple(reps.CHANNELS[n] for n in self.representations)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["representations"] = list(self.representations)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown model config keys {sorted(unknown)}; known: {sorted(known)}")
        kw = dict(d)
        if "representations" in kw:
            kw["representations"] = tuple(kw["representations"])
        return cls(**kw)
