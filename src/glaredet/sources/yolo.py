"""Box sources in YOLO format: ``images/`` and ``labels/`` (per split or alone), class
names from ``data.yaml``.

Layout (a Roboflow or Ultralytics export)::

    ROOT/data.yaml                      names: [headlights, sun]   (a list, or id: name)
    ROOT/{train,valid,val,test}/images/NAME.jpg   ROOT/.../labels/NAME.txt
    (or ROOT/images/ and ROOT/labels/)

A label line is ``class cx cy w h``, normalised to the image. A class map (the manifest's
``classes``) says which class names are glare; without one every class is. A frame whose
label file is empty has no labelled glare (``glare=False``).
"""

from __future__ import annotations

import os
import re
from collections import Counter
from collections.abc import Mapping
from pathlib import Path

from glaredet.errors import DatasetError
from glaredet.io import IMAGE_EXTENSIONS
from glaredet.sources.items import Box, Frame, Problem, SourceReport

__all__ = ["parse_label_line", "read_class_names", "read_yolo"]

SPLITS = ("train", "valid", "val", "test")
# how far past the image's edge a box may reach before it is reported (then clipped)
EDGE_TOLERANCE = 1e-3


def read_class_names(data_yaml: Path) -> list[str]:
    """The class names of a ``data.yaml``: ``names: [a, b]``, a block list ``- a``, or a
    mapping ``0: a`` under ``names:``. Raises :class:`DatasetError` when there are none."""
    try:
        text = data_yaml.read_text(encoding="utf-8")
    except OSError as exc:
        raise DatasetError(f"{data_yaml}: cannot read the class names ({exc})") from exc
    names: list[str] = []
    lines = text.splitlines()
    for i, line in enumerate(lines):
        m = re.match(r"^names:\s*(.*)$", line)
        if not m:
            continue
        inline = m.group(1).strip()
        if inline.startswith("["):
            names = [n.strip().strip("'\"") for n in inline.strip("[]").split(",") if n.strip()]
            break
        for item in lines[i + 1 :]:
            block = re.match(r"^\s*-\s*(.+?)\s*$", item) or re.match(
                r"^\s+\d+\s*:\s*(.+?)\s*$", item
            )
            if not block:
                break
            names.append(block.group(1).strip("'\""))
        break
    if not names:
        raise DatasetError(f"{data_yaml}: no class names (expected 'names:' with a list)")
    return names


def parse_label_line(line: str, names: list[str]) -> tuple[str, float, float, float, float]:
    """``(class name, cx, cy, w, h)`` of one label line. Raises ValueError with what is
    wrong: not 5 fields, not numbers, a class id outside ``names``, a size not above 0."""
    fields = line.split()
    if len(fields) != 5:
        raise ValueError(f"{len(fields)} fields, expected 5 (class cx cy w h)")
    try:
        cid = int(fields[0])
        cx, cy, w, h = (float(f) for f in fields[1:])
    except ValueError:
        raise ValueError(f"not numbers: {line.strip()!r}") from None
    if not 0 <= cid < len(names):
        raise ValueError(f"class id {cid} is not in data.yaml ({len(names)} names)")
    if not (w > 0 and h > 0):
        raise ValueError(f"box size {w} x {h}: width and height must be above 0")
    return names[cid], cx, cy, w, h


def _image_folders(root: Path) -> list[Path]:
    found = [root / s / "images" for s in SPLITS if (root / s / "images").is_dir()]
    if (root / "images").is_dir():
        found.append(root / "images")
    return found


def _read_labels(
    frame_id: str, label: Path, names: list[str], glare_classes: Mapping[str, bool]
) -> tuple[list[Box] | None, list[Problem]]:
    """The boxes of one label file (None: the frame is unusable) and its problems."""
    problems = []
    boxes = []
    for n, line in enumerate(label.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            cls, cx, cy, w, h = parse_label_line(line, names)
        except ValueError as exc:
            problems.append(Problem(frame_id, "bad label", f"{label.name}:{n}: {exc}", False))
            return None, problems
        out = (
            min(cx - w / 2, cy - h / 2) < -EDGE_TOLERANCE
            or max(cx + w / 2, cy + h / 2) > 1 + EDGE_TOLERANCE
        )
        if out:
            problems.append(
                Problem(frame_id, "box outside the image", f"{label.name}:{n}: clipped", True)
            )
        boxes.append(Box(cls, cx, cy, w, h, glare=bool(glare_classes.get(cls, True))))
    return boxes, problems


def read_yolo(
    root: str | os.PathLike[str],
    classes: Mapping[str, bool] | None = None,
    name: str = "boxes",
) -> SourceReport:
    """Every image of a YOLO folder with its boxes, and every problem (a missing or bad
    label file leaves its image out; a box past the edge is clipped; an empty label file
    is counted). ``classes``: class name -> whether it is glare (names absent: glare).

    Raises:
        DatasetError: ``root`` is not a folder, has no ``data.yaml``, or no image folder;
            ``classes`` names a class that ``data.yaml`` does not.
    """
    r = Path(root)
    if not r.is_dir():
        raise DatasetError(f"{r}: no such folder (a YOLO export: data.yaml, images/, labels/)")
    names = read_class_names(r / "data.yaml")
    unknown = sorted(set(classes or {}) - set(names))
    if unknown:
        raise DatasetError(f"{r}: the class map names {unknown}, not in data.yaml's {names}")
    folders = _image_folders(r)
    if not folders:
        raise DatasetError(f"{r}: no images/ folder (looked in {', '.join(SPLITS)} and ROOT)")
    report = SourceReport(name, "boxes", str(r))
    per_class: Counter[str] = Counter()
    files = empty = 0
    for folder in folders:
        labels = folder.parent / "labels"
        stems = set()
        for image in sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS):
            files += 1
            fid = f"{folder.parent.name}/{image.stem}" if folder.parent != r else image.stem
            stems.add(image.stem)
            label = labels / f"{image.stem}.txt"
            if not label.is_file():
                report.problems.append(Problem(fid, "missing label", f"no {label}", False))
                continue
            boxes, problems = _read_labels(fid, label, names, classes or {})
            report.problems += problems
            if boxes is None:
                continue
            if not boxes:
                empty += 1
                report.problems.append(Problem(fid, "empty label", "no box: no glare", True))
            per_class.update(b.cls for b in boxes)
            glare = any(b.glare for b in boxes)
            report.frames.append(Frame(fid, image, name, glare, boxes=tuple(boxes)))
        for orphan in sorted(labels.glob("*.txt")) if labels.is_dir() else []:
            if orphan.stem not in stems:
                report.problems.append(
                    Problem(orphan.stem, "label without image", str(orphan), True)
                )
    report.counts = {"files": files, "empty labels": empty}
    report.counts.update({f"{c} boxes": per_class[c] for c in names})
    return report
