"""Decode one unit (:mod:`glaredet.fleet.units`) into frame rows: what a fleet job's
decoding tasks run. Plain Python, no Ray: each row is a dict with the same keys.

Every row has ``unit`` (the unit's key), ``path``, ``frame`` (the frame's index in the
video, the log topic or 0 for an image), ``time_s`` (video: ``frame / fps``; log: since the
topic's first stamp; image: NaN), ``topic`` and ``stamp_ns`` (logs only: "" and -1
elsewhere), ``image`` (``(H, W, 3) uint8`` RGB; ``(0, 0, 3)`` when there is none) and
``error`` ("" or why the frame or the file could not be read). The unit's last row is its
end marker: ``end`` is the number of rows before it (-1 on every other row), so whoever
collects rows knows when a unit is complete.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from glaredet.fleet.units import Unit

__all__ = ["NO_IMAGE", "decode_unit"]

NO_IMAGE = np.zeros((0, 0, 3), np.uint8)
# consecutive failed reads after which a video is taken to have ended (as glaredet video)
MAX_FAILURES = 30


def _row(unit: Unit, key: str, **values: Any) -> dict[str, Any]:
    row: dict[str, Any] = {
        "unit": key,
        "path": unit.path,
        "frame": 0,
        "time_s": math.nan,
        "topic": "",
        "stamp_ns": -1,
        "image": NO_IMAGE,
        "error": "",
        "end": -1,
    }
    row.update(values)
    return row


def _message(exc: BaseException) -> str:
    from glaredet.batch import error_message

    return error_message(exc)


def _image(unit: Unit, key: str, max_pixels: int | None) -> Iterator[dict[str, Any]]:
    from glaredet.io import read_image

    try:
        yield _row(unit, key, image=read_image(unit.path, max_pixels))
    except Exception as exc:  # one input, one fate: its error row
        yield _row(unit, key, error=_message(exc))


def _video(unit: Unit, key: str) -> Iterator[dict[str, Any]]:
    """The rows of a video unit's frames ``start <= i < stop`` (all from ``start`` when
    ``stop`` < 0) every ``stride``-th, read by :class:`glaredet.video.FrameReader` (bad
    frames skipped, a run of ``MAX_FAILURES`` failed reads ends it)."""
    from glaredet.video import FrameReader, VideoError, open_source

    try:
        cap = open_source(unit.path)
    except VideoError as exc:
        yield _row(unit, key, error=str(exc).removeprefix(f"{unit.path}: "))
        return
    import cv2

    try:
        reader = FrameReader(cap, MAX_FAILURES)
        if unit.start:
            cap.set(cv2.CAP_PROP_POS_FRAMES, unit.start)
        for i, rgb in enumerate(reader, start=unit.start):
            if 0 <= unit.stop <= i:
                return
            if i % unit.stride == 0:
                yield _row(unit, key, frame=i, time_s=i / reader.fps, image=rgb)
    finally:
        cap.release()


def _log(unit: Unit, key: str) -> Iterator[dict[str, Any]]:
    from glaredet.rosbag.reader import LogReader
    from glaredet.rosbag.run import BagProblem, _decoded

    try:
        reader = LogReader(unit.path)
        messages = reader.messages(list(reader.topics))
    except Exception as exc:
        yield _row(unit, key, error=_message(exc))
        return
    counts: dict[str, int] = {}
    first: dict[str, int] = {}
    for m in messages:
        n = counts.get(m.topic, 0)
        counts[m.topic] = n + 1
        if n % unit.stride:
            continue
        _, stamp, rgb = _decoded(m)
        t0 = first.setdefault(m.topic, stamp)
        common = {"frame": n, "topic": m.topic, "stamp_ns": stamp, "time_s": (stamp - t0) / 1e9}
        if isinstance(rgb, BagProblem):
            yield _row(unit, key, error=rgb.reason, **common)
        else:
            yield _row(unit, key, image=rgb, **common)


def decode_unit(unit: Unit, max_pixels: int | None = None) -> Iterator[dict[str, Any]]:
    """The rows of ``unit``, its end marker last (see the module docstring)."""
    key = unit.key
    if unit.kind == "missing":
        rows: Iterator[dict[str, Any]] = iter([_row(unit, key, error=unit.error)])
    elif unit.kind == "video":
        rows = _video(unit, key)
    elif unit.kind == "log":
        rows = _log(unit, key)
    else:
        rows = _image(unit, key, max_pixels)
    n = 0
    for row in rows:
        n += 1
        yield row
    if n == 0 and unit.start == 0:  # a video with no readable frame still leaves a row
        n = 1
        yield _row(unit, key, frame=unit.start, error="no frame could be read")
    yield _row(unit, key, end=n)
