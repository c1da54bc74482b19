"""What a trained model saw: the frames and datasets its config records, its init's too.

A model fine-tuned from another (``glaredet train --init``) has seen everything that one
saw. So a training with ``init`` nests the init's own record (:func:`lineage`) in its
config as ``init_training``, and :func:`seen_by` walks the chain. Leave-source-out
fine-tuning (``glaredet eval --leave-source-out --init``) uses it to refuse an init that
saw the source its held-out model is scored on (:func:`refuse_init_that_saw`).

A level of the record names what it saw by:

- ``trained_on`` and ``val_ids``: frame ids, bare (a dataset folder's) or
  ``source/id`` (a manifest's);
- ``dataset_version``: the release a dataset folder is (:func:`glaredet.dataset.dataset_version`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from glaredet.errors import GlareDetError
from glaredet.modelio import read_model_files

__all__ = ["Seen", "lineage", "refuse_init_that_saw", "seen_by"]

# the keys of a training record that say what it saw (and the chain above it)
_KEPT = ("trained_on", "val_ids", "dataset_version", "sources", "left_out", "init_training")


@dataclass(frozen=True)
class Seen:
    """The frame ids and dataset versions a model's chain saw; ``complete`` is False when
    some level of the chain records neither."""

    frames: frozenset[str]
    datasets: frozenset[str]
    complete: bool


def lineage(training: Mapping[str, Any]) -> dict[str, Any]:
    """The part of a model's training record that says what it saw, to nest as
    ``init_training`` in a model fine-tuned from it."""
    return {k: training[k] for k in _KEPT if k in training}


def seen_by(training: Mapping[str, Any]) -> Seen:
    """What a model with this training record saw, its init chain included."""
    frames: set[str] = set()
    datasets: set[str] = set()
    complete = True
    level: Mapping[str, Any] | None = training
    while level is not None:
        ids = [*level.get("trained_on", []), *level.get("val_ids", [])]
        frames.update(str(i) for i in ids)
        version = level.get("dataset_version")
        if isinstance(version, str) and version != "unknown":
            datasets.add(version)
        if "trained_on" not in level and version in (None, "unknown"):
            complete = False
        nested = level.get("init_training")
        level = nested if isinstance(nested, Mapping) else None
    return Seen(frozenset(frames), frozenset(datasets), complete)


def refuse_init_that_saw(
    init: str | os.PathLike[str],
    source: str,
    frame_ids: Iterable[str],
    dataset: str | None = None,
) -> None:
    """Raise :class:`GlareDetError` when the model at ``init`` (or one it was fine-tuned
    from) saw a frame of ``source`` (its ids ``frame_ids``, matched bare or as
    ``source/id``) or its dataset version ``dataset``, or does not record what it saw."""
    seen = seen_by(read_model_files(init).training)
    hit = next((f for f in frame_ids if f in seen.frames or f"{source}/{f}" in seen.frames), None)
    if hit is None and dataset is not None and dataset in seen.datasets:
        hit = dataset
    if hit is not None:
        raise GlareDetError(
            f"{init} trained on {source} ({hit}): a model scored on {source} cannot start "
            f"from it; leave {source} out of the held-out scoring (--sources) and score it "
            "out of fold (--fold-models)"
        )
    if not seen.complete:
        raise GlareDetError(
            f"{init}: its config.json does not record the frames it trained on, so it cannot "
            f"be shown never to have seen {source}; start from a model that records them"
        )
