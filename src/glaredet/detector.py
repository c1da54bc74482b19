"""GlareDetector: load a model once, detect glare in any number of images."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from glaredet.backends import Backend, resolve_backend
from glaredet.checks import check_rgb_image
from glaredet.decision import DecisionConfig, GlareResult, decide
from glaredet.errors import ModelFileError, ModelOutputError, UnknownNameError
from glaredet.modelconfig import ModelConfig
from glaredet.modelio import ModelFiles, load_network, read_model_files
from glaredet.preprocess import network_input, resize_long_side

if TYPE_CHECKING:
    from glaredet.smoothing import HysteresisConfig
    from glaredet.stream import FrameResult

__all__ = ["PRETRAINED", "GlareDetector", "pretrained_dir"]

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
PRETRAINED = ("default", "fast")


def pretrained_dir(name: str = "default") -> Path:
    """Folder of a model shipped inside the package."""
    if name not in PRETRAINED:
        raise UnknownNameError("pretrained model", name, PRETRAINED)
    return WEIGHTS_DIR / name


class GlareDetector:
    """Detect glare with a trained multi-branch U-Net, on onnxruntime or torch.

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
        backend: Backend,
        config: ModelConfig,
        decision: DecisionConfig | None = None,
        info: dict[str, Any] | None = None,
    ) -> None:
        self.backend = backend
        self.config = config
        self.decision = decision or DecisionConfig()
        self.info = info or {}

    @classmethod
    def from_network(
        cls,
        network: Any,
        decision: DecisionConfig | None = None,
        info: dict[str, Any] | None = None,
        threads: int | None = None,
    ) -> GlareDetector:
        """A torch-backed detector for an in-memory network (as training returns it)."""
        from glaredet.backends import TorchBackend

        return cls(TorchBackend(network, threads), network.config, decision, info)

    # ------------------------------------------------------------ loading
    @classmethod
    def from_files(
        cls, files: ModelFiles, backend: str = "auto", threads: int | None = None
    ) -> GlareDetector:
        """A detector for a model directory read by :func:`glaredet.modelio.read_model_files`."""
        name = resolve_backend(backend)
        if name == "torch":
            return cls.from_network(load_network(files), files.decision, files.training, threads)
        from glaredet.onnxexport import open_current_onnx

        b = open_current_onnx(files.path, threads)
        return cls(b, files.model, files.decision, files.training)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        backend: str = "auto",
        threads: int | None = None,
    ) -> GlareDetector:
        """Load a model directory (``config.json`` + ``model.safetensors``) or an ``.onnx``.

        Args:
            path: a model directory, or an ONNX file written by ``glaredet export``
                (onnxruntime only; its config is read from the file's metadata).
            backend: ``"auto"`` (onnxruntime if installed, else torch), ``"torch"`` or
                ``"onnxruntime"``.
            threads: CPU threads for inference (None: the backend's default).
        """
        p = Path(path)
        if p.suffix.lower() == ".onnx":
            return cls._from_onnx_file(p, backend, threads)
        return cls.from_files(read_model_files(p), backend=backend, threads=threads)

    @classmethod
    def _from_onnx_file(cls, path: Path, backend: str, threads: int | None) -> GlareDetector:
        from glaredet.modelio import parse_config
        from glaredet.onnxexport import open_onnx

        if backend == "torch":
            raise ModelFileError(path, "an ONNX file runs on onnxruntime, not torch")
        resolve_backend("onnxruntime")
        b = open_onnx(path, threads)
        try:
            doc = json.loads(b.metadata["glaredet_config"])
        except RecursionError as exc:
            raise ModelFileError(path, "its glaredet_config metadata is nested too deeply") from exc
        except json.JSONDecodeError as exc:
            raise ModelFileError(path, f"its glaredet_config metadata is not JSON ({exc})") from exc
        files = parse_config(doc, path, path.parent)
        shape = b.session.get_inputs()[0].shape
        wanted = sum(files.model.in_channels)
        if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != wanted):
            raise ModelFileError(
                path,
                f"its graph takes input {shape} but its metadata describes a network of "
                f"{wanted} input channels: metadata copied from another model; re-export it",
            )
        return cls(b, files.model, files.decision, files.training)

    @classmethod
    def from_pretrained(
        cls, name: str = "default", backend: str = "auto", threads: int | None = None
    ) -> GlareDetector:
        """Load a model shipped with the package: ``"default"`` (RGB + G, 256-px input, an
        ImageNet-pretrained RGB encoder; the best out of fold), ``"fast"`` (a from-scratch
        network on a 160-px input: more frames per second, lower F1; docs/RESULTS.md)."""
        return cls.load(pretrained_dir(name), backend=backend, threads=threads)

    @property
    def backend_name(self) -> str:
        """``"torch"`` or ``"onnxruntime"``."""
        return self.backend.name

    # ------------------------------------------------------------ inference
    def probability(self, image: np.ndarray) -> np.ndarray:
        """Glare probability at network resolution: ``(H, W, 3) uint8 -> (h, w) float32``.

        ``max(h, w)`` is the model's ``input_size`` (see :mod:`glaredet.preprocess`).
        """
        return self._probability(resize_long_side(image, self.config.input_size))

    def _probability(self, small: np.ndarray) -> np.ndarray:
        """The network's map of an image at network scale; refuses a map that is not finite
        (a model with broken weights must fail closed: glare unknown, not absent)."""
        prob = self.backend.probability(network_input(small, self.config, resize=False))
        if not np.isfinite(prob).all():
            raise ModelOutputError(
                "the model gave non-finite glare probabilities (NaN or inf): its weights are "
                "broken; retrain it or use a shipped model (glare is unknown, not absent)"
            )
        return prob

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
            image=small,
        )

    def stream(
        self,
        frames: Iterable[np.ndarray],
        smoothing: HysteresisConfig | None = None,
        fps: float | None = None,
    ) -> Iterator[FrameResult]:
        """Detect glare frame by frame with a stable, smoothed status.

        ``for r in det.stream(frames): r.has_glare, r.raw_has_glare, r.feature_mask(8)``;
        see :mod:`glaredet.stream` and :mod:`glaredet.smoothing`.

        Args:
            frames: any iterable of ``(H, W, 3) uint8`` RGB frames.
            smoothing: hysteresis parameters (default: on at the model's ``min_area`` for
                3 frames, off below half of it for 5 frames).
            fps: the frame rate, for ``time_s`` (None: wall-clock time).
        """
        from glaredet.stream import stream

        return stream(self, frames, smoothing, fps)
