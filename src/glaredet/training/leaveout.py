"""Leave-source-out: for every judged source of a manifest, a model that never saw it.

What a new camera looks like is a source the detector did not learn from. For each source
that ``glaredet eval --leave-source-out`` scores (role ``eval`` or ``both``):

- a source that trains (role ``train`` or ``both``, not a video) is scored by a model
  trained on the manifest's other training sources (``WORK/without-<name>``);
- a source that never trains (role ``eval``, or a video) by the model trained on every
  training source (``WORK/all``), which saw none of its frames either.

The models are trained with one recipe, each at most once: a finished model under
``WORK`` is reused, an interrupted one resumed, and one made with another recipe or from
other sources refused (:func:`plan`, :func:`ensure_trained`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from glaredet.errors import GlareDetError
from glaredet.model import ModelConfig
from glaredet.modelio import CONFIG_NAME, read_model_files
from glaredet.sources.manifest import read_manifest
from glaredet.training.config import TrainConfig, recipe_identity

__all__ = ["HeldOut", "ensure_trained", "plan"]


@dataclass(frozen=True)
class HeldOut:
    """The model that scores ``source``: its folder, and the sources left out of it."""

    source: str
    model_dir: Path
    left_out: tuple[str, ...]


def plan(manifest: str | os.PathLike[str], work: str | os.PathLike[str]) -> list[HeldOut]:
    """For each judged source of ``manifest`` (in its order), the model that scores it."""
    specs = read_manifest(manifest)
    trains = {s.name for s in specs if s.role in ("train", "both") and s.kind != "video"}
    out = []
    for s in specs:
        if s.role not in ("eval", "both"):
            continue
        if s.name in trains:
            out.append(HeldOut(s.name, Path(work) / f"without-{s.name}", (s.name,)))
        else:
            out.append(HeldOut(s.name, Path(work) / "all", ()))
    return out


def _refuse_foreign(held: HeldOut, model: ModelConfig, train: TrainConfig) -> None:
    """Refuse a model under ``held.model_dir`` of another recipe or other sources."""
    if not (held.model_dir / CONFIG_NAME).is_file():
        return
    files = read_model_files(held.model_dir)
    same = (
        recipe_identity(files.training.get("recipe", {})) == train.identity()
        and files.model == model
        and files.training.get("left_out") == sorted(held.left_out)
    )
    if not same:
        raise GlareDetError(
            f"{held.model_dir} holds a model of another recipe or other sources; "
            "use another --work folder"
        )


def ensure_trained(
    manifest: str | os.PathLike[str],
    held: HeldOut,
    model: ModelConfig,
    train: TrainConfig,
    recipe_name: str,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> Path:
    """``held.model_dir``, trained there first unless its finished model is already there
    (an interrupted training is resumed; a finished one only has its frame score fitted
    again, which gives the same score)."""
    from glaredet.training.loop import train as train_model

    _refuse_foreign(held, model, train)
    train_model(
        manifest,
        model,
        train,
        held.model_dir,
        resume=True,
        progress=progress,
        log=log,
        extra={"recipe_name": recipe_name},
        leave_out=held.left_out,
    )
    return held.model_dir
