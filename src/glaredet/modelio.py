"""A model on disk: ``config.json`` plus ``model.safetensors``, never a pickle.

``config.json`` holds ``{"format": "glaredet-model", "version": 1, "model": ModelConfig,
"decision": DecisionConfig, "training": {...recipe, dataset, metrics...}}``. The network is
rebuilt from ``model`` and the weights are loaded strictly (every tensor present, no extra
one, every shape right); anything wrong raises :class:`~glaredet.errors.ModelFileError`
naming the file and what is wrong.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from glaredet.decision import DecisionConfig
from glaredet.errors import ModelFileError
from glaredet.io import atomic_open, write_json
from glaredet.modelconfig import ModelConfig

__all__ = [
    "CONFIG_NAME",
    "WEIGHTS_NAME",
    "ModelFiles",
    "load_network",
    "model_version",
    "parse_config",
    "read_model_files",
    "save_model",
    "set_decision",
]

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
FORMAT = "glaredet-model"


@dataclass
class ModelFiles:
    """A model directory read from disk: configs and the raw state dict (torch tensors)."""

    path: Path
    model: ModelConfig
    decision: DecisionConfig
    training: dict[str, Any] = field(default_factory=dict)


def save_model(
    out_dir: str | os.PathLike[str],
    network: Any,
    decision: DecisionConfig,
    training: dict[str, Any] | None = None,
) -> Path:
    """Write ``config.json`` and ``model.safetensors`` into ``out_dir`` (atomically each)."""
    from safetensors.torch import save

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in network.state_dict().items()}
    blob = save(state, metadata={"format": FORMAT})
    with atomic_open(out / WEIGHTS_NAME, "wb") as fh:
        fh.write(blob)
    doc = {
        "format": FORMAT,
        "version": 1,
        "model": network.config.to_dict(),
        "decision": decision.to_dict(),
        "training": training or {},
    }
    write_json(out / CONFIG_NAME, doc)
    return out


def set_decision(model_dir: str | os.PathLike[str], decision: DecisionConfig) -> Path:
    """Rewrite the ``decision`` of a model directory's ``config.json`` (atomically).

    The weights are untouched; afterwards give the ONNX file the new config
    (:func:`glaredet.onnxexport.restamp_onnx`, or ``glaredet export``) so that its
    embedded config matches.
    """
    files = read_model_files(model_dir)
    cfg_path = files.path / CONFIG_NAME
    doc = json.loads(cfg_path.read_text(encoding="utf-8"))
    doc["decision"] = decision.to_dict()
    write_json(cfg_path, doc)
    return cfg_path


def read_model_files(path: str | os.PathLike[str]) -> ModelFiles:
    """Read and validate a model directory's ``config.json`` (weights are checked on load)."""
    p = Path(path)
    if not p.exists():
        raise ModelFileError(p, "no such model directory")
    if p.is_file():
        if p.name in (CONFIG_NAME, WEIGHTS_NAME):
            p = p.parent
        else:
            raise ModelFileError(
                p, f"expected a model directory holding {CONFIG_NAME} and {WEIGHTS_NAME}"
            )
    cfg_path = p / CONFIG_NAME
    if not cfg_path.is_file():
        raise ModelFileError(cfg_path, "missing; a model directory needs config.json")
    if not (p / WEIGHTS_NAME).is_file():
        raise ModelFileError(p / WEIGHTS_NAME, "missing; a model directory needs its weights")
    try:
        doc = json.loads(cfg_path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(cfg_path, f"not valid JSON ({exc})") from exc
    except RecursionError as exc:
        raise ModelFileError(cfg_path, "JSON nested too deeply to be a model config") from exc
    return parse_config(doc, cfg_path, p)


def parse_config(doc: Any, where: str | os.PathLike[str], model_dir: Path) -> ModelFiles:
    """Validate a parsed ``config.json`` document (from a file or ONNX metadata)."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ModelFileError(where, f'not a glaredet model config (no "format": "{FORMAT}")')
    try:
        if not isinstance(doc["model"], dict) or not isinstance(doc.get("decision", {}), dict):
            raise ValueError("model and decision must be JSON objects")
        model = ModelConfig.from_dict(doc["model"])
        decision = DecisionConfig.from_dict(doc.get("decision", {}))
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(where, f"invalid model config: {exc}") from exc
    return ModelFiles(model_dir, model, decision, dict(doc.get("training", {})))


def load_network(files: ModelFiles) -> Any:
    """Build the network of ``files.model`` and load its weights strictly, in eval mode."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from glaredet.model import build_model

    wpath = files.path / WEIGHTS_NAME
    try:
        state = load_file(str(wpath))
    except (SafetensorError, OSError, ValueError) as exc:
        raise ModelFileError(wpath, f"corrupt or truncated weights file ({exc})") from exc
    net = build_model(files.model)
    expected = net.state_dict()
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise ModelFileError(
            wpath,
            f"weights do not match config.json ({len(missing)} missing, {len(extra)} unexpected"
            f" tensors, e.g. {(missing or extra)[0]}); was it saved with another config?",
        )
    for k, v in expected.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise ModelFileError(
                wpath,
                f"tensor {k} has shape {tuple(state[k].shape)} but config.json needs "
                f"{tuple(v.shape)}; weights and config are from different models",
            )
    broken = [k for k, v in state.items() if v.is_floating_point() and not v.isfinite().all()]
    if broken:
        raise ModelFileError(
            wpath,
            f"{len(broken)} tensors hold NaN or inf (e.g. {broken[0]}): the model would "
            "give no answer; retrain it or use a shipped model",
        )
    net.load_state_dict(state, strict=True)
    return net.eval()


def model_version(path: str | os.PathLike[str]) -> str:
    """``glaredet <version>+<first 12 hex of the weights' SHA-256>`` of a model folder (its
    ``model.safetensors``) or ``.onnx`` file: results of two models, or of one model
    retrained, never pass for one another."""
    import hashlib

    from glaredet import __version__

    where = Path(path)
    weights = where / WEIGHTS_NAME if where.is_dir() else where
    h = hashlib.sha256()
    with open(weights, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return f"glaredet {__version__}+{h.hexdigest()[:12]}"
