"""Folder sources: frames with no glare, and image + mask folder pairs.

- ``frames``: every image under a folder (recursively) is a frame with no glare
  (``glare=False``), for training and for measuring false alarms.
- ``masks``: ``ROOT/images/NAME.ext`` with ``ROOT/masks/NAME.ext`` (the same stem, any
  image extension); a mask pixel is glare where the maximum over its channels is > 127, as
  in the release (docs/DESIGN.md, Data).
- ``release``: the paper's release layout (:mod:`glaredet.dataset`);
- ``video``: a video file, labelled as a whole (``glare = false``: no frame holds glare) or
  not at all.
"""

from __future__ import annotations

import os
from pathlib import Path

from PIL import Image, UnidentifiedImageError

from glaredet.dataset import check_dataset, find_samples
from glaredet.errors import DatasetError
from glaredet.io import IMAGE_EXTENSIONS
from glaredet.sources.items import Frame, Problem, SourceReport

__all__ = ["read_frames", "read_mask_pairs", "read_release", "read_video"]


def _images(folder: Path, recursive: bool = False) -> list[Path]:
    pattern = "**/*" if recursive else "*"
    return sorted(
        p for p in folder.glob(pattern) if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS
    )


def _size(path: Path) -> tuple[int, int] | None:
    """``(width, height)`` from the file's header, or None when it is not an image."""
    try:
        with Image.open(path) as im:
            return im.size
    except (UnidentifiedImageError, OSError):
        return None


def _folder(root: str | os.PathLike[str], what: str) -> Path:
    r = Path(root)
    if not r.is_dir():
        raise DatasetError(f"{r}: no such folder ({what})")
    return r


def read_frames(root: str | os.PathLike[str], name: str = "frames") -> SourceReport:
    """Every image under ``root`` as a frame with no glare; an unreadable file is reported
    and left out."""
    r = _folder(root, "a folder of glare-free frames")
    report = SourceReport(name, "frames", str(r))
    for p in _images(r, recursive=True):
        fid = p.relative_to(r).with_suffix("").as_posix()
        if _size(p) is None:
            report.problems.append(Problem(fid, "unreadable image", str(p), False))
            continue
        report.frames.append(Frame(fid, p, name, glare=False))
    report.counts = {"files": len(report.frames) + len(report.problems)}
    return report


def read_mask_pairs(root: str | os.PathLike[str], name: str = "masks") -> SourceReport:
    """``images/`` + ``masks/`` of the same stems: a frame per complete pair; an image
    without mask is left out, a mask without image noted, a mask of another size than its
    image noted (it is resized with nearest-neighbour when read)."""
    r = _folder(root, "images/ and masks/ of the same stems")
    if not (r / "images").is_dir() or not (r / "masks").is_dir():
        raise DatasetError(f"{r}: expected images/ and masks/ folders")
    masks = {p.stem: p for p in _images(r / "masks")}
    report = SourceReport(name, "masks", str(r))
    seen = set()
    for image in _images(r / "images"):
        seen.add(image.stem)
        mask = masks.get(image.stem)
        if mask is None:
            report.problems.append(
                Problem(image.stem, "missing mask", f"no masks/{image.stem}.*", False)
            )
            continue
        size, msize = _size(image), _size(mask)
        if size is None or msize is None:
            bad = image if size is None else mask
            report.problems.append(Problem(image.stem, "unreadable image", str(bad), False))
            continue
        if size != msize:
            why = f"mask is {msize[0]}x{msize[1]}, image {size[0]}x{size[1]}; resized"
            report.problems.append(Problem(image.stem, "mask size differs", why, True))
        report.frames.append(Frame(image.stem, image, name, glare=None, mask=mask))
    for stem in sorted(set(masks) - seen):
        report.problems.append(Problem(stem, "mask without image", str(masks[stem]), True))
    report.counts = {"pairs": len(report.frames)}
    return report


def read_release(root: str | os.PathLike[str], name: str = "release") -> SourceReport:
    """The paper's release (:func:`glaredet.dataset.check_dataset`) as a mask source."""
    checked = check_dataset(root)
    report = SourceReport(name, "release", str(root))
    by_id = {s.id: s for s in find_samples(root)}
    for i in checked.usable:
        s = by_id[i]
        assert s.image is not None and s.mask is not None  # usable pairs are complete
        report.frames.append(Frame(i, s.image, name, glare=None, mask=s.mask))
    report.problems = [Problem(p.id, p.kind, p.message, p.usable) for p in checked.problems]
    report.counts = {"folders": checked.folders, "pairs": len(checked.usable)}
    return report


def read_ranges(path: Path) -> tuple[list[tuple[int, int, bool]], list[Problem]]:
    """The labelled frame ranges of a CSV file ``start,end,glare`` (a header line, then one
    range a line: frame indices from 0, ``end`` exclusive, ``glare`` true/false or 1/0) and
    the problems of its lines (a bad line is left out and reported)."""
    import csv

    ranges: list[tuple[int, int, bool]] = []
    problems = []
    truth = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    for n, row in enumerate(rows[1:], 2):
        try:
            start, end, glare = int(row[0]), int(row[1]), truth[row[2].strip().lower()]
            if not 0 <= start < end:
                raise ValueError(f"need 0 <= start < end, got {start}, {end}")
            if any(s < end and start < e for s, e, _ in ranges):
                raise ValueError(f"frames {start}-{end} overlap another range")
        except (ValueError, IndexError, KeyError) as exc:
            why = f"{path.name}:{n}: {exc} (expected start,end,glare)"
            problems.append(Problem(path.name, "bad video label", why, False))
            continue
        ranges.append((start, end, glare))
    return ranges, problems


def read_video(
    path: str | os.PathLike[str],
    glare: bool | None = None,
    name: str = "video",
    labels: str | os.PathLike[str] | None = None,
) -> SourceReport:
    """A video file as a source: its frame count and rate (read from the container, then
    checked by decoding its first frame); ``glare`` labels every frame, ``labels`` (a CSV
    of frame ranges, :func:`read_ranges`) the frames it covers."""
    import cv2

    from glaredet.video import open_source

    p = Path(path)
    cap = open_source(str(p))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        ok, _ = cap.read()
    finally:
        cap.release()
    report = SourceReport(name, "video", str(p), video=p, video_glare=glare)
    if not ok:
        report.problems.append(Problem(p.name, "undecodable video", "no frame decodes", False))
        n = 0
    if labels is not None:
        report.video_ranges, bad = read_ranges(Path(labels))
        report.problems += bad
    report.counts = {"frames": n, "fps": round(fps), "labelled ranges": len(report.video_ranges)}
    return report
