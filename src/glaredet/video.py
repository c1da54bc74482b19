"""``glaredet video``: glare status over a video file or a camera, frame by frame.

Reads frames with OpenCV (any file it can open, or a camera index), runs
:meth:`glaredet.GlareDetector.stream` (detection plus hysteresis), and writes

- ``out``: the annotated video (glare tinted and outlined, a status banner), same size
  and frame rate as the input (mp4v for ``.mp4``/``.mov``/``.m4v``, MJPG for ``.avi``);
- ``jsonl``: one JSON object per processed frame (:meth:`FrameResult.to_dict`);
- ``feature_dir``: the feature mask of every frame as ``frame_000000.png`` (255 where a
  feature detector may look).

Robustness: a frame that fails to decode is skipped and counted (the video goes on); after
``max_failures`` consecutive failures the input is taken to have ended (a truncated file,
an unplugged camera). Outputs are written to temporary files and renamed at the end, also
when the run is stopped with Ctrl-C or the input breaks, so ``out`` is always a complete,
playable video and ``jsonl`` complete up to the last frame processed; a run that fails
before its first frame leaves no output.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from glaredet.errors import GlareDetError
from glaredet.io import MAX_PIXELS, usual_permissions, write_image
from glaredet.smoothing import HysteresisConfig
from glaredet.stopping import requested
from glaredet.visualize import annotate_frame

if TYPE_CHECKING:
    from glaredet.detector import GlareDetector

__all__ = ["FrameReader", "VideoError", "VideoSummary", "open_source", "run_video"]

FOURCC = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG", ".mkv": "MJPG"}


class VideoError(GlareDetError):
    """A video input that cannot be opened, or an output that cannot be written."""


def open_source(source: str | int) -> cv2.VideoCapture:
    """Open a video file or a camera (an int, or a string of digits that is not a file).

    Raises:
        VideoError: missing file, or nothing OpenCV can decode.
    """
    if isinstance(source, str) and source.isdigit() and not Path(source).exists():
        source = int(source)
    if isinstance(source, int):
        cap = cv2.VideoCapture(source)
        if not cap.isOpened():
            raise VideoError(f"camera {source}: cannot be opened; check the index and permissions")
        return cap
    p = Path(source)
    if not p.exists():
        raise VideoError(f"{p}: no such video file; check the path")
    if p.is_dir():
        raise VideoError(f"{p}: is a folder; give a video file (use `glaredet detect` for images)")
    cap = cv2.VideoCapture(str(p))
    if not cap.isOpened():
        raise VideoError(f"{p}: not a video OpenCV can read (corrupt, or an unsupported codec)")
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    if w * h > MAX_PIXELS:
        cap.release()
        raise VideoError(f"{p}: frames of {w}x{h} are over the limit of {MAX_PIXELS:,} pixels")
    return cap


class FrameReader:
    """Iterate over a capture's frames as ``(H, W, 3) uint8`` RGB, skipping bad ones.

    Attributes (valid after or during iteration):
        read: frames decoded.
        skipped: failed reads followed by a good frame (corrupt frames in the middle).
        ended_early: the input stopped with failing reads (truncated file, lost camera).
        expected: the frame count the container claims (0 when unknown, e.g. a camera).
    """

    def __init__(self, cap: cv2.VideoCapture, max_failures: int = 30) -> None:
        self.cap = cap
        self.max_failures = max_failures
        self.read = 0
        self.skipped = 0
        self.ended_early = False
        n = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self.expected = int(n) if n and n > 0 else 0
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and 0 < fps < 1000 else 30.0

    def __iter__(self) -> Iterator[np.ndarray]:
        failures = 0
        while True:
            try:
                ok, frame = self.cap.read()
            except cv2.error:
                ok, frame = False, None
            if ok and frame is not None and frame.ndim == 3 and frame.size:
                self.skipped += failures
                failures = 0
                self.read += 1
                yield np.ascontiguousarray(frame[..., ::-1])
                continue
            failures += 1
            consumed = self.read + self.skipped
            if self.expected and consumed >= self.expected:
                return  # the normal end of a file
            if failures >= self.max_failures:
                missing = self.expected - consumed
                # containers often estimate their frame count: allow 1% slack
                self.ended_early = not self.expected or missing > max(1, self.expected // 100)
                return


# a video whose brightest value stays in this range (at white_level 255) looks like a
# camera that clips below 255 (limited-range video: 235), whose glare never reaches the
# shipped clipping checks (a channel at 254 or more): the summary suggests --white-level
CLIPPED_HINT = (192, 254)


@dataclass
class VideoSummary:
    """What a :func:`run_video` call did (``peak``: the brightest value of any channel in
    any frame; ``white_level``: the detector's, see ``DecisionConfig``)."""

    frames: int = 0
    skipped: int = 0
    ended_early: bool = False
    interrupted: bool = False
    glare_frames: int = 0
    peak: int = 0
    white_level: int = 255
    fps: float = 0.0
    seconds: float = 0.0
    outputs: list[str] = field(default_factory=list)

    def to_text(self) -> str:
        bits = [
            f"{self.frames} frame(s) processed at {self.fps:.1f} frames/s",
            f"glare in {self.glare_frames}",
        ]
        if self.skipped:
            bits.append(f"{self.skipped} unreadable frame(s) skipped")
        if self.ended_early:
            bits.append("the input ended early (truncated or lost)")
        if self.interrupted:
            bits.append("stopped by the user")
        low, high = (v * self.white_level / 255 for v in CLIPPED_HINT)
        if self.frames and low <= self.peak < high:
            bits.append(
                f"no pixel brighter than {self.peak}: if this camera clips below "
                f"{self.white_level} (limited-range video clips at 235), pass --white-level"
            )
        return ", ".join(bits)


class _AtomicVideo:
    """A cv2.VideoWriter to a temporary file, renamed to ``path`` by :meth:`close`."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path = path
        self.fps = fps
        ext = path.suffix.lower()
        if ext not in FOURCC:
            raise VideoError(
                f"{path}: unsupported video extension {ext!r}; use one of {', '.join(FOURCC)}"
            )
        self.fourcc = cv2.VideoWriter.fourcc(*FOURCC[ext])
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=ext, dir=path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        self.writer: cv2.VideoWriter | None = None
        self.size: tuple[int, int] | None = None
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        h, w = rgb.shape[:2]
        if self.writer is None:
            self.size = (w, h)
            self.writer = cv2.VideoWriter(str(self.tmp), self.fourcc, self.fps, self.size)
            if not self.writer.isOpened():
                raise VideoError(f"{self.path}: OpenCV cannot write this video format here")
        if (w, h) != self.size:
            rgb = cv2.resize(rgb, self.size, interpolation=cv2.INTER_AREA)
        self.writer.write(np.ascontiguousarray(rgb[..., ::-1]))
        self.frames += 1

    def close(self, keep: bool) -> None:
        if self.writer is not None:
            self.writer.release()
        if keep and self.frames:
            usual_permissions(self.tmp)
            os.replace(self.tmp, self.path)
        else:
            with contextlib.suppress(FileNotFoundError):
                self.tmp.unlink()


class _AtomicLines:
    """A text file of lines written to a temporary file, renamed by :meth:`close`."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        self.tmp = Path(tmp)
        self.fh = os.fdopen(fd, "w", encoding="utf-8")
        self.lines = 0

    def write(self, obj: dict[str, Any]) -> None:
        self.fh.write(json.dumps(obj, allow_nan=False) + "\n")
        self.lines += 1

    def close(self, keep: bool) -> None:
        self.fh.close()
        if keep and self.lines:
            usual_permissions(self.tmp)
            os.replace(self.tmp, self.path)
        else:
            with contextlib.suppress(FileNotFoundError):
                self.tmp.unlink()


def run_video(
    detector: GlareDetector,
    source: str | int,
    out: str | os.PathLike[str] | None = None,
    jsonl: str | os.PathLike[str] | None = None,
    feature_dir: str | os.PathLike[str] | None = None,
    margin: int = 8,
    smoothing: HysteresisConfig | None = None,
    max_frames: int | None = None,
    progress: bool = False,
    max_failures: int = 30,
) -> VideoSummary:
    """Process a video file or camera; see the module docstring for what is written.

    Raises:
        VideoError: the input cannot be opened, no frame could be read, or an output
            cannot be written (nothing is left behind then).
    """
    import time

    from tqdm import tqdm

    if out is not None and Path(out).suffix.lower() not in FOURCC:
        raise VideoError(
            f"{out}: unsupported video extension {Path(out).suffix!r}; use one of "
            f"{', '.join(FOURCC)}"
        )
    cap = open_source(source)
    reader = FrameReader(cap, max_failures=max_failures)
    video: _AtomicVideo | None = None
    lines: _AtomicLines | None = None
    try:
        video = _AtomicVideo(Path(out), reader.fps) if out is not None else None
        lines = _AtomicLines(Path(jsonl)) if jsonl is not None else None
    except BaseException:
        cap.release()
        if video is not None:
            video.close(keep=False)
        raise
    fdir = Path(feature_dir) if feature_dir is not None else None
    summary = VideoSummary(white_level=detector.decision.white_level)
    total = reader.expected or None
    if max_frames is not None and total is not None:
        total = min(total, max_frames)
    bar = tqdm(total=total, desc="video", unit="frame", disable=not progress)
    start = time.perf_counter()
    ok = False
    try:
        frames = reader if max_frames is None else _take(reader, max_frames)
        try:
            for r in detector.stream(frames, smoothing, fps=reader.fps):
                if video is not None:
                    text = f"{r.glare_fraction:.1%}  frame {r.frame}  {r.latency_ms:.0f} ms"
                    video.write(annotate_frame(r.image, r.mask, r.has_glare, text))
                if lines is not None:
                    lines.write(r.to_dict())
                if fdir is not None:
                    write_image(fdir / f"frame_{r.frame:06d}.png", r.feature_mask(margin))
                summary.frames += 1
                summary.glare_frames += int(r.has_glare)
                summary.peak = max(summary.peak, int(r.image.max()))
                bar.update(1)
                bar.set_postfix(glare=summary.glare_frames)
                if requested() is not None:  # SIGINT/SIGTERM: stop after this frame
                    summary.interrupted = True
                    break
        except KeyboardInterrupt:
            summary.interrupted = True
        ok = summary.frames > 0
    finally:
        bar.close()
        cap.release()
        for w in (video, lines):
            if w is not None:
                w.close(keep=ok)
    summary.seconds = time.perf_counter() - start
    summary.fps = summary.frames / summary.seconds if summary.seconds > 0 else 0.0
    summary.skipped = reader.skipped
    summary.ended_early = reader.ended_early
    if not ok and not summary.interrupted:
        raise VideoError(f"{source}: no frame could be read; is it a valid video?")
    summary.outputs = [str(p) for p in (out, jsonl, feature_dir) if p is not None]
    return summary


def _take(frames: Iterator[np.ndarray] | FrameReader, n: int) -> Iterator[np.ndarray]:
    for i, f in enumerate(frames):
        if i >= n:
            return
        yield f
