"""Inference backends: the same network run by torch or by onnxruntime.

A backend turns the network input of one image into glare probabilities:
``(C, h, w) float32 -> (h, w) float32`` in [0, 1], for any ``h, w >= 1``. Both backends
pad the input to a multiple of ``2 ** depth`` the same way (reflect, or replicate when the
image is too small to reflect) and crop the output back, so they give the same
probabilities to within float rounding (checked at export, see :mod:`glaredet.onnxexport`).

``"auto"`` picks onnxruntime when it is installed (it is about twice as fast on a CPU and
needs no torch), else torch. The ONNX file of a model is ``model.onnx`` beside its
``model.safetensors``; it records the SHA-256 of the weights it was made from, so a stale
file is noticed and rebuilt (with torch) instead of silently used.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from glaredet.errors import GlareDetError, ModelFileError, UnknownNameError

__all__ = [
    "BACKENDS",
    "Backend",
    "BackendUnavailableError",
    "OnnxBackend",
    "TorchBackend",
    "available_backends",
    "pad_to_multiple",
    "resolve_backend",
]

BACKENDS = ("auto", "torch", "onnxruntime")


class BackendUnavailableError(GlareDetError):
    """A backend was asked for whose package is not installed."""

    def __init__(self, backend: str, install: str) -> None:
        self.backend = backend
        super().__init__(f"backend {backend!r} is not installed; {install}")


def _installed(module: str) -> bool:
    import sys

    if module in sys.modules:
        return sys.modules[module] is not None
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def available_backends() -> tuple[str, ...]:
    """The concrete backends whose package is importable, fastest first."""
    return tuple(
        name
        for name, mod in (("onnxruntime", "onnxruntime"), ("torch", "torch"))
        if _installed(mod)
    )


def resolve_backend(name: str) -> str:
    """``"auto" | "torch" | "onnxruntime"`` -> the concrete backend to use.

    Raises:
        UnknownNameError: ``name`` is not a backend.
        BackendUnavailableError: its package is not installed.
    """
    if name not in BACKENDS:
        raise UnknownNameError("backend", name, BACKENDS)
    have = available_backends()
    if name == "auto":
        if not have:
            raise BackendUnavailableError(
                "auto", "install onnxruntime (pip install 'glaredet[onnx]') or torch"
            )
        return have[0]
    if name not in have:
        hint = (
            "pip install 'glaredet[onnx]' (or use backend='torch')"
            if name == "onnxruntime"
            else "pip install 'glaredet[train]' (or use backend='onnxruntime')"
        )
        raise BackendUnavailableError(name, hint)
    return name


def pad_to_multiple(x: np.ndarray, multiple: int) -> np.ndarray:
    """Pad ``(C, h, w)`` at the bottom and right to multiples of ``multiple``.

    The rule of :class:`glaredet.model.MultiBranchUNet`: reflect, or replicate when a side
    is not longer than its padding.
    """
    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if not (ph or pw):
        return x
    widths = ((0, 0), (0, int(ph)), (0, int(pw)))
    if h > ph and w > pw:
        return np.pad(x, widths, mode="reflect")
    return np.pad(x, widths, mode="edge")


class Backend(Protocol):
    """What :class:`glaredet.GlareDetector` needs from a backend."""

    name: str
    threads: int | None

    def probability(self, x: np.ndarray) -> np.ndarray:
        """``(C, h, w) float32 -> (h, w) float32`` glare probabilities in [0, 1]."""
        ...


class TorchBackend:
    """The network in PyTorch. ``threads`` sets torch's (process-wide) CPU threads.

    ``channels_last`` (default) runs it on channels-last tensors, about 1.6x faster on
    CPU for the shipped networks (``benchmarks/bench_layout.py``), the probabilities
    equal to float rounding; it puts ``network``'s own parameters in that layout (their
    values do not change)."""

    name = "torch"

    def __init__(self, network: Any, threads: int | None = None, channels_last: bool = True):
        import torch

        self.network = network.eval()
        self.channels_last = channels_last
        if channels_last:
            self.network.to(memory_format=torch.channels_last)
        self.threads = threads
        if threads is not None:
            torch.set_num_threads(max(1, int(threads)))

    def probability(self, x: np.ndarray) -> np.ndarray:
        import torch

        t = torch.from_numpy(np.ascontiguousarray(x))[None]
        if self.channels_last:
            t = t.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            logits = self.network(t)
        return torch.sigmoid(logits)[0, 0].numpy().astype(np.float32)


class OnnxBackend:
    """The network's ONNX file in onnxruntime (CPU).

    The ONNX graph takes ``(N, C, H, W) float32`` with H and W multiples of
    ``multiple`` (default: the file's ``pad_multiple`` metadata) and returns
    ``(N, 1, H, W)`` probabilities; this class pads and crops.
    """

    name = "onnxruntime"

    def __init__(
        self, model: bytes | str | Path, multiple: int | None = None, threads: int | None = None
    ):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        # idle threads sleep instead of spinning: whole frames no slower either way in
        # benchmarks/bench_lean.py (within 10%, either sign), and the cores between
        # frames stay free for the work beside the detector (odometry, decoding)
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        if threads is not None:
            opts.intra_op_num_threads = max(1, int(threads))
        opts.log_severity_level = 3
        src = model if isinstance(model, bytes) else str(model)
        try:
            self.session = ort.InferenceSession(src, opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            where = "<in memory>" if isinstance(model, bytes) else model
            if "External data path" in str(exc):
                raise ModelFileError(
                    where,
                    "reads its weights from the model.safetensors beside it, which is not "
                    "there; keep the model directory together, or write a self-contained "
                    "file with `glaredet export MODEL_DIR --onnx FILE`",
                ) from exc
            raise ModelFileError(
                where, f"not a valid ONNX model ({str(exc).splitlines()[0][:200]})"
            ) from exc
        self.path = None if isinstance(model, bytes) else Path(model)
        #: the file's metadata (``glaredet_config``, ``weights_sha256``, ``pad_multiple``)
        self.metadata: dict[str, str] = dict(self.session.get_modelmeta().custom_metadata_map)
        self.input_name = self.session.get_inputs()[0].name
        self.multiple = (
            multiple if multiple is not None else int(self.metadata.get("pad_multiple", 1))
        )
        self.threads = threads

    def probability(self, x: np.ndarray) -> np.ndarray:
        h, w = x.shape[-2:]
        xp = pad_to_multiple(np.asarray(x, np.float32), self.multiple)
        out = self.session.run(None, {self.input_name: xp[None]})[0]
        return np.ascontiguousarray(out[0, 0, :h, :w], dtype=np.float32)
