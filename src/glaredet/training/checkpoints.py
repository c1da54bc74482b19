"""Checkpoints of a training in progress (one safetensors file, written atomically after
every epoch: weights, optimizer state, weight average, history) and the weight average."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from glaredet.errors import GlareDetError
from glaredet.io import atomic_open

__all__ = [
    "CHECKPOINT_NAME",
    "WeightAverage",
    "checkpoint_progress",
    "load_checkpoint",
    "save_checkpoint",
]

CHECKPOINT_NAME = "checkpoint.safetensors"


class WeightAverage:
    """An exponential moving average of a network's state: ``avg = decay * avg + (1 -
    decay) * current`` after every optimiser step, for every floating-point tensor
    (weights and batch-norm running statistics); integer buffers (batch-norm step
    counters) are copied. :attr:`network` is a second network holding the average."""

    def __init__(self, network: Any, decay: float) -> None:
        import copy

        if not 0.0 < decay < 1.0:
            raise ValueError(f"decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.network = copy.deepcopy(network)
        self.network.eval()
        for p in self.network.parameters():
            p.requires_grad_(False)

    def update(self, network: Any) -> None:
        import torch

        with torch.no_grad():
            current = network.state_dict()
            for k, avg in self.network.state_dict().items():
                if avg.is_floating_point():
                    avg.mul_(self.decay).add_(current[k], alpha=1.0 - self.decay)
                else:
                    avg.copy_(current[k])


def save_checkpoint(
    path: Path,
    network: Any,
    optimizer: Any,
    state: dict[str, Any],
    average: WeightAverage | None = None,
) -> None:
    from safetensors.torch import save

    tensors = {f"model.{k}": v.detach().contiguous() for k, v in network.state_dict().items()}
    if average is not None:
        for k, v in average.network.state_dict().items():
            tensors[f"ema.{k}"] = v.detach().contiguous()
    opt = optimizer.state_dict()
    for idx, st in opt["state"].items():
        for k, v in st.items():
            tensors[f"opt.{idx}.{k}"] = v.detach().contiguous()
    meta = {"state": json.dumps(state), "param_groups": json.dumps(opt["param_groups"])}
    blob = save(tensors, metadata=meta)
    with atomic_open(path, "wb") as fh:
        fh.write(blob)


def _unreadable_checkpoint(path: Path, exc: Exception) -> GlareDetError:
    return GlareDetError(f"{path}: unreadable checkpoint ({exc}); delete it to start over")


def checkpoint_progress(out_dir: str | os.PathLike[str]) -> tuple[int, int] | None:
    """``(epochs done, epochs of the recipe)`` read from the training checkpoint under
    ``out_dir`` (its header only), or None where there is none. A training stopped part of
    the way leaves its best model so far beside a checkpoint short of its epochs. Raises
    :class:`GlareDetError` for an unreadable checkpoint."""
    from safetensors import SafetensorError, safe_open

    path = Path(out_dir) / CHECKPOINT_NAME
    if not path.is_file():
        return None
    try:
        with safe_open(str(path), framework="pt") as f:
            state = json.loads(f.metadata()["state"])
        return int(state["epoch"]), int(state["train_config"]["epochs"])
    except (SafetensorError, OSError, KeyError, TypeError, ValueError) as exc:
        raise _unreadable_checkpoint(path, exc) from exc


def load_checkpoint(
    path: Path, network: Any, optimizer: Any, average: WeightAverage | None = None
) -> dict[str, Any]:
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata()
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError) as exc:
        raise _unreadable_checkpoint(path, exc) from exc
    network.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
    if average is not None:
        ema = {k[4:]: v for k, v in tensors.items() if k.startswith("ema.")}
        if not ema:
            raise GlareDetError(f"{path}: checkpoint without weight average; use another --out")
        average.network.load_state_dict(ema)
    opt_state: dict[int, dict[str, Any]] = {}
    for k, v in tensors.items():
        if k.startswith("opt."):
            _, idx, name = k.split(".", 2)
            opt_state.setdefault(int(idx), {})[name] = v
    optimizer.load_state_dict(
        {"state": opt_state, "param_groups": json.loads(meta["param_groups"])}
    )
    return dict(json.loads(meta["state"]))
