"""The frames of a manifest's sources as training samples at network scale.

Every source kind but video trains (:func:`training_reports`): a mask source's frames
are ``"mask"`` samples, a glare-free frame (or a box frame without a glare box) is a
``"clear"`` sample (its mask all False), and a frame with glare boxes is a ``"boxes"``
sample whose boxes are drawn into an id map (:func:`box_maps`), for the box term of the
loss (:func:`glaredet.losses.box_peak_loss`). Sample ids are ``source/frame id``, so two
sources may hold the same file names.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from glaredet.dataset import Sample, load_sample_and_style
from glaredet.errors import DatasetError
from glaredet.io import read_image
from glaredet.preprocess import resize_long_side
from glaredet.sources.items import Box, Frame, SourceReport
from glaredet.sources.manifest import read_manifest, usable_source
from glaredet.training.data import Prepared, network_mask

__all__ = [
    "MAX_BOXES",
    "box_maps",
    "prepare_frame",
    "prepare_sources",
    "training_reports",
]

# the most glare boxes one frame's id map holds (uint8 ids; the smallest boxes are kept)
MAX_BOXES = 255


def training_reports(
    manifest: str | os.PathLike[str], leave_out: Sequence[str] = ()
) -> list[SourceReport]:
    """The sources of ``manifest`` that training reads (role ``train`` or ``both``, any
    kind but video), read and checked, less the sources named in ``leave_out``.

    Raises:
        DatasetError: ``leave_out`` names no such source, a source is unusable
            (:func:`glaredet.sources.usable_source`), or none is left to train on.
    """
    specs = read_manifest(manifest)
    unknown = sorted(set(leave_out) - {s.name for s in specs})
    if unknown:
        raise DatasetError(f"{manifest}: no source named {unknown} to leave out")
    chosen = [
        s
        for s in specs
        if s.role in ("train", "both") and s.kind != "video" and s.name not in leave_out
    ]
    if not chosen:
        raise DatasetError(
            f"{manifest}: no source to train on (role train or both, not a video, not left out)"
        )
    return [usable_source(s, manifest) for s in chosen]


def box_maps(
    boxes: Sequence[Box], width: int, height: int, margin: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(ids (height, width) uint8, ignore (height, width) bool)`` of a frame's glare boxes.

    ``ids`` numbers each box's pixels 1, 2, ... from the largest box to the smallest, so a
    small box drawn inside a large one keeps its own pixels (at most :data:`MAX_BOXES`, the
    smallest); ``ignore`` is every box grown by ``margin`` of its width and height on each
    side, clipped to the frame.
    """
    ids = np.zeros((height, width), np.uint8)
    ignore = np.zeros((height, width), bool)
    rects = [b.pixels(width, height) for b in boxes]
    rects.sort(key=lambda r: (r[2] - r[0]) * (r[3] - r[1]), reverse=True)
    for k, (x0, y0, x1, y1) in enumerate(rects[-MAX_BOXES:], 1):
        ids[y0:y1, x0:x1] = k
        mx, my = round(margin * (x1 - x0)), round(margin * (y1 - y0))
        ignore[max(0, y0 - my) : y1 + my, max(0, x0 - mx) : x1 + mx] = True
    return ids, ignore


def _is_glare(box: Box, classes: set[str] | None) -> bool:
    return box.glare if classes is None else box.cls in classes


def prepare_frame(
    frame: Frame, long_side: int, margin: float = 0.25, classes: set[str] | None = None
) -> Prepared | None:
    """One frame at network scale (long side ``long_side``), or None for a frame whose
    labels say nothing (no mask, no boxes, glare unknown). ``classes``: the box classes
    that are glare, in place of the source's class map (None: the map's)."""
    fid = f"{frame.source}/{frame.id}"
    if frame.mask is not None:
        image, mask, share = load_sample_and_style(Sample(fid, frame.path, frame.mask))
        small = resize_long_side(image, long_side)
        return Prepared(fid, small, network_mask(mask, (small.shape[1], small.shape[0])), share)
    glare_boxes = [b for b in frame.boxes if _is_glare(b, classes)]
    labelled = bool(frame.boxes) or frame.glare is not None
    if not labelled:
        return None
    if frame.glare and not glare_boxes and classes is None:
        return None  # glare somewhere, but no box says where
    small = resize_long_side(read_image(frame.path), long_side)
    h, w = small.shape[:2]
    empty = np.zeros((h, w), bool)
    if not glare_boxes:
        return Prepared(fid, small, empty, kind="clear")
    ids, ignore = box_maps(glare_boxes, w, h, margin)
    return Prepared(fid, small, empty, kind="boxes", boxes=ids, ignore=ignore)


def prepare_sources(
    reports: Sequence[SourceReport],
    long_side: int,
    margin: float = 0.25,
    classes: set[str] | None = None,
    progress: bool = True,
) -> list[Prepared]:
    """Every labelled frame of ``reports`` at network scale (:func:`prepare_frame`), each
    with its group (``source/group``, from the report's groups)."""
    from tqdm import tqdm

    frames = [(r, f) for r in reports for f in r.frames]
    out = []
    for r, f in tqdm(frames, desc="loading", unit="frame", disable=not progress, leave=False):
        p = prepare_frame(f, long_side, margin, classes)
        if p is not None:
            p.group = f"{r.name}/{r.groups.get(f.id, f.id)}"
            out.append(p)
    if len(out) < 2:
        names = ", ".join(r.name for r in reports)
        raise DatasetError(f"{names}: need at least 2 labelled frames to train on, got {len(out)}")
    return out
