"""GlareDetector: load a model once, detect glare in any number of images."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.checks import check_rgb_image
from glaredet.decision import DecisionConfig, GlareResult, decide
from glaredet.errors import UnknownNameError
from glaredet.model import ModelConfig
from glaredet.modelio import ModelFiles, load_network, read_model_files
from glaredet.preprocess import network_input, resize_long_side, value_channel

__all__ = ["PRETRAINED", "GlareDetector", "pretrained_dir"]

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
PRETRAINED = ("default",)


def pretrained_dir(name: str = "default") -> Path:
    """Folder of a model shipped inside the package."""
    if name not in PRETRAINED:
        raise UnknownNameError("pretrained model", name, PRETRAINED)
    return WEIGHTS_DIR / name


class GlareDetector:
    """Detect glare with a trained multi-branch U-Net.

    Example:
        >>> from glaredet import GlareDetector
        >>> from glaredet.synthetic import example_scene
        >>> det = GlareDetector.from_pretrained()
        >>> image, _ = example_scene()
        >>> result = det.detect(image)          # (480, 640, 3) uint8 RGB in
        >>> result.mask.shape, result.has_glare
        ((480, 640), True)
    """

    def __init__(
        self,
        network: Any,
        decision: DecisionConfig | None = None,
        info: dict[str, Any] | None = None,
        threads: int | None = None,
    ) -> None:
        import torch

        self.network = network.eval()
        self.config: ModelConfig = network.config
        self.decision = decision or DecisionConfig()
        self.info = info or {}
        if threads is not None:
            torch.set_num_threads(max(1, int(threads)))

    # ------------------------------------------------------------ loading
    @classmethod
    def from_files(cls, files: ModelFiles, threads: int | None = None) -> GlareDetector:
        return cls(load_network(files), files.decision, files.training, threads=threads)

    @classmethod
    def load(cls, path: str | os.PathLike[str], threads: int | None = None) -> GlareDetector:
        """Load a model directory (``config.json`` + ``model.safetensors``)."""
        return cls.from_files(read_model_files(path), threads=threads)

    @classmethod
    def from_pretrained(cls, name: str = "default", threads: int | None = None) -> GlareDetector:
        """Load a model shipped with the package (``"default"``)."""
        return cls.load(pretrained_dir(name), threads=threads)

    # ------------------------------------------------------------ inference
    def probability(self, image: np.ndarray) -> np.ndarray:
        """Glare probability at network resolution: ``(H, W, 3) uint8 -> (h, w) float32``.

        ``max(h, w)`` is the model's ``input_size`` (see :mod:`glaredet.preprocess`).
        """
        return self._probability(resize_long_side(image, self.config.input_size))

    def _probability(self, small: np.ndarray) -> np.ndarray:
        import torch

        x = torch.from_numpy(network_input(small, self.config, resize=False))[None]
        with torch.inference_mode():
            logits = self.network(x)
        return torch.sigmoid(logits)[0, 0].numpy().astype(np.float32)

    def detect(
        self,
        image: np.ndarray,
        decision: DecisionConfig | None = None,
        with_regions: bool = True,
    ) -> GlareResult:
        """Detect glare in one image.

        Args:
            image: ``(H, W, 3) uint8`` RGB, any size from 1x1 up (use
                :func:`glaredet.io.to_rgb8` for grayscale, RGBA or 16-bit arrays).
            decision: override the model's decision parameters.

        Returns:
            :class:`GlareResult` at the input's size: ``mask`` ``(H, W) bool``,
            ``probability`` ``(H, W) float32`` in [0, 1], ``has_glare``, ``glare_fraction``,
            ``threshold``, ``regions`` and ``feature_mask(margin)``.
        """
        image = check_rgb_image(image)
        small = resize_long_side(image, self.config.input_size)
        prob = self._probability(small)
        h, w = image.shape[:2]
        return decide(
            prob,
            decision or self.decision,
            out_size=(w, h),
            with_regions=with_regions,
            value=value_channel(small),
        )
