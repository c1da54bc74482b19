"""ONNX files of a model: export, verification against torch, metadata and the cache.

``export_onnx(MODEL_DIR, OUT)`` writes the network (with its sigmoid) as ONNX with a
dynamic batch size, height and width, the graph taking ``(N, C, H, W) float32`` with H and
W multiples of ``2 ** depth`` (``glaredet`` pads; see :mod:`glaredet.backends`) and
returning ``(N, 1, H, W)`` probabilities. Its metadata holds the whole ``config.json``
(``glaredet_config``), the SHA-256 of the weights it came from (``weights_sha256``) and the
padding multiple (``pad_multiple``). After writing, it runs the torch model and the ONNX
file side by side on random inputs of several sizes (1x1 and odd sizes included) and on
real images, and refuses the file (no output left) if any probability differs by more
than ``tolerance`` (1e-4). Written into the model directory, the ONNX file holds the graph
only and reads its weights from ``model.safetensors`` beside it (ONNX external data at each
tensor's offset in that file: one copy of the weights per model); written elsewhere, it is
self-contained.

:func:`onnx_for` gives a detector a current ONNX file for a model directory: its
``model.onnx`` when that matches the weights, else one exported once (with torch) into the
model directory, or into ``~/.cache/glaredet`` when that is read-only.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.errors import GlareDetError, ModelFileError
from glaredet.modelconfig import ModelConfig

__all__ = [
    "ONNX_NAME",
    "ExportCheckError",
    "ExportReport",
    "export_onnx",
    "onnx_for",
    "open_current_onnx",
    "open_onnx",
    "read_onnx_metadata",
    "restamp_onnx",
    "share_weights",
    "verify_onnx",
    "weights_sha256",
]

ONNX_NAME = "model.onnx"
TOLERANCE = 1e-4


class ExportCheckError(GlareDetError):
    """The exported ONNX model does not reproduce the torch model's probabilities."""


@dataclass(frozen=True)
class ExportReport:
    """What :func:`export_onnx` wrote and how closely it matches torch."""

    path: Path
    max_abs_diff: float
    checks: int
    bytes: int


def weights_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file (the model's ``model.safetensors``)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# Constant folding during export stops at tensors of this many elements: shape arithmetic
# folds, the weights stay the state dict's own tensors (onnxruntime fuses batch norm into
# the convolutions when it loads the file), so that model.onnx can read them from
# model.safetensors instead of holding a second copy (:func:`share_weights`).
FOLD_LIMIT = 64


def _fold_small_constants(model: Any) -> None:
    """Simplify the exported graph in place without folding any weight tensor."""
    import onnxscript.optimizer

    onnxscript.optimizer.optimize_ir(
        model, input_size_limit=FOLD_LIMIT, output_size_limit=FOLD_LIMIT
    )


def _with_weights_by_name(proto: Any) -> None:
    """Name each initializer after its state-dict key (the exporter prefixes the wrapper's
    attribute, ``net.``)."""
    renamed = {}
    for init in proto.graph.initializer:
        if init.name.startswith("net."):
            new = init.name[4:]
            renamed[init.name] = new
            init.name = new
    for node in proto.graph.node:
        node.input[:] = [renamed.get(i, i) for i in node.input]


def _safetensors_layout(path: Path) -> tuple[int, dict[str, Any]]:
    """``(offset of the data, header)`` of a safetensors file: its tensors' dtypes, shapes
    and ``data_offsets`` (from the start of the data)."""
    import struct

    with open(path, "rb") as fh:
        (n,) = struct.unpack("<Q", fh.read(8))
        header = json.loads(fh.read(n))
    return 8 + n, header


_ONNX_DTYPES = {1: "F32", 7: "I64"}


def share_weights(blob: bytes, weights: Path) -> tuple[bytes, int]:
    """``blob`` (a self-contained ONNX model) with every initializer that equals a tensor
    of ``weights`` (the model's safetensors file, beside the ONNX file) read from that
    file instead: ONNX external data at the tensor's offset. Returns the new bytes and the
    number of bytes no longer stored twice. onnxruntime resolves ``location`` beside the
    ONNX file, so the pair must stay together (:func:`onnx_for` rebuilds a stale one)."""
    import onnx

    proto = onnx.load_from_string(blob)
    start, header = _safetensors_layout(weights)
    raw = weights.read_bytes()
    saved = 0
    for init in proto.graph.initializer:
        entry = header.get(init.name)
        if entry is None or not init.HasField("raw_data"):
            continue
        lo, hi = entry["data_offsets"]
        same_kind = _ONNX_DTYPES.get(init.data_type) == entry["dtype"]
        if not same_kind or list(init.dims) != entry["shape"]:
            continue
        if raw[start + lo : start + hi] != init.raw_data:
            continue
        init.ClearField("raw_data")
        del init.external_data[:]
        for key, value in (("location", weights.name), ("offset", start + lo), ("length", hi - lo)):
            item = init.external_data.add()
            item.key, item.value = key, str(value)
        init.data_location = onnx.TensorProto.EXTERNAL
        saved += hi - lo
    return proto.SerializeToString(), saved


def _onnx_bytes(network: Any, metadata: dict[str, str]) -> bytes:
    """Export ``sigmoid(network.core(x))`` to ONNX bytes with dynamic N, H, W."""
    import torch
    from torch.export import Dim

    cfg: ModelConfig = network.config
    m = 2**cfg.depth

    class Probability(torch.nn.Module):
        def __init__(self, net: Any) -> None:
            super().__init__()
            self.net = net

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.sigmoid(self.net.core(x))

    wrapper = Probability(network).eval()
    example = torch.zeros(2, sum(cfg.in_channels), 4 * m, 6 * m)
    hb, wb = Dim("h_blocks", min=1, max=4096), Dim("w_blocks", min=1, max=4096)
    shapes = {"x": {0: Dim("batch", min=1, max=1024), 2: m * hb, 3: m * wb}}
    quiet = [logging.getLogger(n) for n in ("torch.onnx", "torch.export", "torch._dynamo")]
    levels = [lg.level for lg in quiet]
    try:
        for lg in quiet:
            lg.setLevel(logging.ERROR)
        with warnings.catch_warnings(), torch.inference_mode(False):
            warnings.simplefilter("ignore")
            program = torch.onnx.export(
                wrapper,
                (example,),
                input_names=["input"],
                output_names=["probability"],
                dynamic_shapes=shapes,
                dynamo=True,
                optimize=False,
                verbose=False,
            )
    finally:
        for lg, lvl in zip(quiet, levels, strict=True):
            lg.setLevel(lvl)
    if program is None:  # pragma: no cover - torch returns None only for the legacy exporter
        raise ExportCheckError("torch.onnx.export returned no program")
    _fold_small_constants(program.model)
    proto = program.model_proto
    _with_weights_by_name(proto)
    for node in proto.graph.node:  # the exporter's trace of the Python source, per node
        node.doc_string = ""
        del node.metadata_props[:]
    del proto.graph.value_info[:]  # intermediate shapes: onnxruntime infers them again
    for k, v in metadata.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, v
    proto.doc_string = (
        "glaredet glare probabilities: input (N, C, H, W) float32 in [0, 1], H and W "
        f"multiples of {m}; output (N, 1, H, W) float32 in [0, 1]"
    )
    return bytes(proto.SerializeToString())


def read_onnx_metadata(path: str | os.PathLike[str] | bytes) -> dict[str, str]:
    """The ``glaredet`` metadata of an ONNX file (read with onnxruntime, no torch needed).

    Raises:
        ModelFileError: the file is missing, not ONNX, or has no glaredet metadata.
    """
    return open_onnx(path).metadata


def open_onnx(path: str | os.PathLike[str] | bytes, threads: int | None = None) -> Any:
    """An :class:`~glaredet.backends.OnnxBackend` for a glaredet ONNX file, its metadata
    checked (one session both reads the metadata and runs the model).

    Raises:
        ModelFileError: the file is missing, not ONNX, or has no glaredet metadata.
    """
    from glaredet.backends import OnnxBackend

    where: Any = "<in memory>" if isinstance(path, bytes) else path
    if not isinstance(path, bytes) and not Path(path).is_file():
        raise ModelFileError(path, "no such ONNX file")
    backend = OnnxBackend(path if isinstance(path, bytes) else Path(path), threads=threads)
    if "glaredet_config" not in backend.metadata or "pad_multiple" not in backend.metadata:
        raise ModelFileError(
            where, "an ONNX file without glaredet metadata; export it with `glaredet export`"
        )
    return backend


def verify_onnx(
    network: Any,
    onnx_model: bytes | Path,
    images: Iterable[np.ndarray] = (),
    tolerance: float = TOLERANCE,
    seed: int = 0,
) -> tuple[float, int]:
    """Max abs difference of probabilities, torch vs onnxruntime, and the number of inputs.

    Inputs: random maps at 1x1, 7x5, 37x53 and the model's 4:3 input size, plus the network
    input of every image in ``images`` (``(H, W, 3) uint8`` RGB, resized as in detection).

    Raises:
        ExportCheckError: a difference above ``tolerance``.
    """
    from glaredet.backends import OnnxBackend, TorchBackend
    from glaredet.preprocess import network_input

    cfg: ModelConfig = network.config
    tb = TorchBackend(network)
    ob = OnnxBackend(onnx_model, multiple=2**cfg.depth)
    rng = np.random.default_rng(seed)
    c = sum(cfg.in_channels)
    s = cfg.input_size
    inputs = [
        rng.random((c, h, w), dtype=np.float32)
        for h, w in ((1, 1), (7, 5), (37, 53), (max(1, s * 3 // 4), s))
    ]
    inputs += [network_input(im, cfg) for im in images]
    worst = 0.0
    for x in inputs:
        d = float(np.max(np.abs(tb.probability(x) - ob.probability(x))))
        worst = max(worst, d)
        if not d <= tolerance:
            raise ExportCheckError(
                f"ONNX export differs from torch by {d:.2e} (> {tolerance:g}) on an input of "
                f"shape {x.shape}; the file was not written"
            )
    return worst, len(inputs)


def export_onnx(
    model_dir: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    images: Iterable[np.ndarray] = (),
    tolerance: float = TOLERANCE,
) -> ExportReport:
    """Export a model directory to ONNX (default ``MODEL_DIR/model.onnx``), verified.

    ``images`` are real ``(H, W, 3) uint8`` RGB images to check on besides random inputs
    and the built-in example scene. Nothing is written if the check fails.
    """
    from glaredet.modelio import WEIGHTS_NAME, load_network, read_model_files
    from glaredet.synthetic import example_scene

    files = read_model_files(model_dir)
    network = load_network(files)
    meta = {
        "glaredet_config": _embedded_config(files.path),
        "weights_sha256": weights_sha256(files.path / WEIGHTS_NAME),
        "pad_multiple": str(2**files.model.depth),
    }
    blob = _onnx_bytes(network, meta)
    checks = [example_scene(640, 480, seed=1)[0], *images]
    worst, n = verify_onnx(network, blob, checks, tolerance=tolerance)
    target = Path(out) if out is not None else files.path / ONNX_NAME
    target.parent.mkdir(parents=True, exist_ok=True)
    weights = files.path / WEIGHTS_NAME
    if target.parent.resolve() == files.path.resolve():
        blob, _ = share_weights(blob, weights)
    # written beside the target (where its external weights resolve), checked as written,
    # then moved into place: a failed check leaves any previous file as it was
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(blob)
        verify_onnx(network, tmp, checks[:1], tolerance=tolerance)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return ExportReport(target, worst, n, len(blob))


def _embedded_config(model_dir: Path) -> str:
    """The ``glaredet_config`` metadata an ONNX file of ``model_dir`` holds: its whole
    ``config.json``, keys sorted."""
    doc = json.loads((model_dir / "config.json").read_text(encoding="utf-8"))
    return json.dumps(doc, sort_keys=True)


def restamp_onnx(model_dir: str | os.PathLike[str]) -> bool:
    """Give ``MODEL_DIR/model.onnx`` the ``config.json`` of its folder as it is now, without
    exporting again, where only what the graph does not hold has changed (the decision,
    the training record). The graph and its weights (read from ``model.safetensors``) are
    kept as they are; the file is replaced atomically.

    Returns False, and leaves the file alone, where there is no ``model.onnx`` or it is
    not current (other weights, another network: :func:`open_current_onnx` would export it
    again): then call :func:`export_onnx`. Needs onnx and onnxruntime, not torch.
    """
    import onnx

    from glaredet.modelio import WEIGHTS_NAME

    d = Path(model_dir)
    path = d / ONNX_NAME
    if not path.is_file():
        return False
    try:
        backend = open_onnx(path)
    except ModelFileError:
        return False
    if not _current(backend, d, weights_sha256(d / WEIGHTS_NAME)):
        return False
    proto = onnx.load(str(path), load_external_data=False)
    for entry in proto.metadata_props:
        if entry.key == "glaredet_config":
            entry.value = _embedded_config(d)
    # beside the file, where its external weights resolve; opened before it replaces it
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(proto.SerializeToString())
        open_onnx(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return True


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "glaredet"


def onnx_for(model_dir: str | os.PathLike[str]) -> Path:
    """A current ONNX file for a model directory, exporting it once if needed.

    Returns ``MODEL_DIR/model.onnx`` if its ``weights_sha256`` matches the weights;
    otherwise exports (needs torch) to that path, or to ``~/.cache/glaredet/<sha>.onnx``
    when the model directory is not writable.

    Raises:
        ModelFileError: no current ONNX file and torch is not installed to make one.
    """
    path: Path = open_current_onnx(model_dir).path
    return path


def _same_network(backend: Any, model_dir: Path) -> bool:
    """Whether an ONNX file was exported from the network ``model_dir``'s config.json
    describes now (its ``model`` section, which the weights alone do not pin: the same
    tensors under other representations or another input size give wrong masks) and takes
    that many input channels."""
    from glaredet.modelio import read_model_files

    try:
        stored = json.loads(backend.metadata["glaredet_config"]).get("model")
    except (KeyError, ValueError, RecursionError, AttributeError):
        return False
    current = read_model_files(model_dir).model
    shape = backend.session.get_inputs()[0].shape
    channels = shape[1] if len(shape) == 4 and isinstance(shape[1], int) else None
    wanted = sum(current.in_channels)
    return stored == current.to_dict() and channels in (None, wanted)


def _current(backend: Any, model_dir: Path, digest: str) -> bool:
    """Whether an opened ONNX file was made from ``model_dir``'s weights (SHA-256
    ``digest``) and the network its config.json describes now."""
    return backend.metadata.get("weights_sha256") == digest and _same_network(backend, model_dir)


def open_current_onnx(model_dir: str | os.PathLike[str], threads: int | None = None) -> Any:
    """:func:`onnx_for`, opened: the :class:`~glaredet.backends.OnnxBackend` of the current
    ONNX file (the session that checked the file is the one returned)."""
    from glaredet.backends import available_backends
    from glaredet.modelio import WEIGHTS_NAME

    d = Path(model_dir)
    digest = weights_sha256(d / WEIGHTS_NAME)
    local = d / ONNX_NAME
    cached = _cache_dir() / f"{digest}.onnx"
    for cand in (local, cached):
        if cand.is_file():
            try:
                backend = open_onnx(cand, threads)
            except ModelFileError:
                continue  # corrupt or foreign: rebuild below
            if _current(backend, d, digest):
                return backend
    if "torch" not in available_backends():
        why = "is stale (made from other weights)" if local.is_file() else "is missing"
        raise ModelFileError(
            local,
            f"{why} and torch is not installed to rebuild it; run `glaredet export {d}` "
            "where torch is installed, or use backend='torch'",
        )
    try:
        made = export_onnx(d, local).path
    except OSError:
        cached.parent.mkdir(parents=True, exist_ok=True)
        made = export_onnx(d, cached).path
    return open_onnx(made, threads)
