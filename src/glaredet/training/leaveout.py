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

A recipe that fine-tunes (``TrainConfig.init_recipe``, or any recipe given ``init``) starts
each held-out model from the ``init`` model, which must not have seen the source that
model is scored on (:func:`glaredet.training.provenance.refuse_init_that_saw`).

A recipe that distils (a smaller student of a larger teacher) learns, for each held-out
model, from the teachers' models of the same name under their own work folders
(:func:`held_out_teachers`): each left out the same sources, so no teacher saw the source
its student is scored on.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from glaredet.errors import GlareDetError
from glaredet.model import ModelConfig
from glaredet.modelio import CONFIG_NAME, read_model_files
from glaredet.sources.manifest import read_manifest
from glaredet.training.config import TrainConfig, recipe_identity, recipe_trajectory
from glaredet.training.provenance import refuse_init_that_saw

__all__ = ["HeldOut", "ensure_trained", "held_out_teachers", "plan"]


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


def _refuse_foreign(
    held: HeldOut, model: ModelConfig, train: TrainConfig, init: Path | None
) -> None:
    """Refuse a model under ``held.model_dir`` of another recipe, other sources or another
    starting model. One of the same recipe but another ``blend`` is refused once blended;
    a fine-tuned model not yet blended is blended when its training is resumed."""
    if not (held.model_dir / CONFIG_NAME).is_file():
        return
    files = read_model_files(held.model_dir)
    stored = recipe_identity(files.training.get("recipe", {}))
    blended = files.training.get("blend")
    same = (
        recipe_trajectory(files.training.get("recipe", {})) == train.trajectory()
        and (stored.get("blend", 1.0) == train.blend or not isinstance(blended, dict))
        and files.model == model
        and files.training.get("left_out") == sorted(held.left_out)
        and files.training.get("init") == (None if init is None else str(init))
    )
    if not same:
        raise GlareDetError(
            f"{held.model_dir} holds a model of another recipe, other sources or another "
            "--init; use another --work folder"
        )


def _refuse_init_that_saw(manifest: str | os.PathLike[str], held: HeldOut, init: Path) -> None:
    """Refuse ``init`` when it saw a source that ``held``'s model is scored on."""
    from glaredet.dataset import dataset_version
    from glaredet.sources.manifest import usable_source

    for spec in read_manifest(manifest):
        if spec.name not in held.left_out:
            continue
        report = usable_source(spec, manifest)
        version = dataset_version(spec.path) if spec.kind == "release" else None
        refuse_init_that_saw(init, spec.name, (f.id for f in report.frames), version)


def held_out_teachers(held: HeldOut, teacher_work: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The teachers of ``held``'s model: ``WORK/<its folder name>`` for each teacher work
    folder, each a finished model that left out exactly ``held.left_out``. Raises
    :class:`GlareDetError` for a missing one, or one that saw the held-out sources."""
    out = []
    for work in teacher_work:
        d = Path(work) / held.model_dir.name
        if not (d / CONFIG_NAME).is_file():
            raise GlareDetError(
                f"no teacher model at {d}: train the teachers first (glaredet eval "
                f"--leave-source-out --recipe TEACHER --work {work})"
            )
        left = read_model_files(d).training.get("left_out")
        if left != sorted(held.left_out):
            raise GlareDetError(
                f"teacher {d} left out {left}, its student {sorted(held.left_out)}: a teacher "
                "must not have seen the source its student is scored on"
            )
        out.append(d)
    return out


def ensure_trained(
    manifest: str | os.PathLike[str],
    held: HeldOut,
    model: ModelConfig,
    train: TrainConfig,
    recipe_name: str,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    teacher_work: Sequence[str | os.PathLike[str]] = (),
    init: str | os.PathLike[str] | None = None,
) -> Path:
    """``held.model_dir``, trained there first unless its finished model is already there
    (an interrupted training is resumed; a finished one only has its frame score fitted
    again, which gives the same score). ``teacher_work``: one folder per teacher of a
    distilling recipe (:func:`held_out_teachers`); ``init``: the model each training starts
    from, refused where it saw the held-out sources."""
    from glaredet.training.loop import train as train_model

    start = None if init is None else Path(init)
    _refuse_foreign(held, model, train, start)
    if start is not None:
        _refuse_init_that_saw(manifest, held, start)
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
        teacher_dirs=held_out_teachers(held, teacher_work) if teacher_work else None,
        init=start,
    )
    return held.model_dir
