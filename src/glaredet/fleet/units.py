"""What a fleet job works on: every input file as one or more units.

A unit is what one decoding task reads: an image file, a stretch of a video (at most
:data:`SEGMENT` frames, so a long drive is decoded by many tasks at once), or a robot log.
Its ``key`` names it in the output (``part-<key>.parquet``): the path, the stretch, the
stride and the file's size and modification time, so a rerun skips exactly the units whose
results are there, and redoes a file that changed.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from glaredet.io import IMAGE_EXTENSIONS

__all__ = [
    "LOG_EXTENSIONS",
    "SEGMENT",
    "VIDEO_EXTENSIONS",
    "Unit",
    "plan_units",
    "read_listing",
]

VIDEO_EXTENSIONS = frozenset({".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm"})
LOG_EXTENSIONS = frozenset({".bag", ".mcap", ".db3"})
# the most frames one task decodes: a one-hour drive at 30 frames/s is 180 tasks
SEGMENT = 600


@dataclass(frozen=True)
class Unit:
    """One decoding task's input.

    Attributes:
        path: the file.
        kind: ``"image"``, ``"video"``, ``"log"`` or ``"missing"`` (a row of its own
            with the error).
        start, stop: the video's frames ``[start, stop)`` (stop -1: to its end).
        stride: every ``stride``-th frame of a video or log topic.
        error: why the input cannot be read at all (``kind == "missing"``).
    """

    path: str
    kind: str
    start: int = 0
    stop: int = -1
    stride: int = 1
    error: str = ""

    @property
    def key(self) -> str:
        """A stable name of this unit and of the file's state (size, mtime)."""
        try:
            st = os.stat(self.path)
            state = f"{st.st_size}:{st.st_mtime_ns}"
        except OSError:
            state = "missing"
        text = f"{self.path}|{self.kind}|{self.start}|{self.stop}|{self.stride}|{state}"
        return hashlib.sha1(text.encode("utf-8", "surrogateescape")).hexdigest()[:20]

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def _kind(path: Path) -> str:
    ext = path.suffix.lower()
    if ext in VIDEO_EXTENSIONS:
        return "video"
    if ext in LOG_EXTENSIONS:
        return "log"
    return "image"


def _frame_count(path: Path) -> int:
    """The frame count a video's container claims (0: unknown)."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        n = cap.get(cv2.CAP_PROP_FRAME_COUNT) if cap.isOpened() else 0
    finally:
        cap.release()
    return int(n) if n and n > 0 else 0


def _video_units(path: str, stride: int) -> Iterator[Unit]:
    n = _frame_count(Path(path))
    if n <= SEGMENT:
        yield Unit(path, "video", 0, -1, stride)
        return
    step = SEGMENT - SEGMENT % stride  # segments start on the stride's grid
    for start in range(0, n, step):
        stop = start + step if start + step < n else -1
        yield Unit(path, "video", start, stop, stride)


def read_listing(path: str | os.PathLike[str]) -> list[str]:
    """The ``path`` column of a Parquet or CSV listing (relative paths are taken from the
    listing's folder).

    Raises:
        ValueError: not a listing, or no ``path`` column.
    """
    p = Path(path)
    if p.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        table = pq.read_table(p, columns=None)
        if "path" not in table.column_names:
            raise ValueError(f"{p}: a listing needs a 'path' column; it has {table.column_names}")
        values = [str(v) for v in table.column("path").to_pylist() if v is not None]
    else:
        import csv

        with open(p, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames is None or "path" not in reader.fieldnames:
                raise ValueError(
                    f"{p}: a listing needs a 'path' column; it has {reader.fieldnames}"
                )
            values = [row["path"] for row in reader if row.get("path")]
    return [v if Path(v).is_absolute() else str(p.parent / v) for v in values]


def plan_units(inputs: Sequence[str], stride: int = 1) -> list[Unit]:
    """Every unit of ``inputs``: files, folders (images, videos and logs inside, recursive),
    globs, and ``.csv`` / ``.parquet`` listings with a ``path`` column."""
    from glaredet.batch import expand_inputs

    if stride < 1:
        raise ValueError(f"the stride must be >= 1, got {stride}")
    items: list[str] = []
    for item in inputs:
        if Path(item).suffix.lower() in (".csv", ".parquet") and Path(item).is_file():
            items.extend(read_listing(item))
        else:
            items.append(item)
    wanted = IMAGE_EXTENSIONS | VIDEO_EXTENSIONS | LOG_EXTENSIONS
    units: list[Unit] = []
    seen: set[str] = set()
    for path, error in expand_inputs(items, wanted):
        name = os.path.abspath(path)  # the workers' working folder may not be ours
        if name in seen:
            continue
        seen.add(name)
        if error is not None:
            units.append(Unit(name, "missing", error=error))
        elif _kind(path) == "video":
            units.extend(_video_units(name, stride))
        else:
            units.append(Unit(name, _kind(path), stride=stride))
    return units
