"""Glare status over a stream of frames: per-frame detection plus hysteresis smoothing.

``detector.stream(frames)`` yields one :class:`FrameResult` per frame. Each frame is
detected with the model's decision except the minimum area (every kept glare region is
reported, however small, so that a feature mask covers it and the hysteresis sees the
fraction rise and fall); ``raw_has_glare`` is that frame's own verdict (fraction >= the
model's ``min_area``) and ``has_glare`` the smoothed status of :mod:`glaredet.smoothing`.
A model with a learned frame score (``DecisionConfig.frame_score``) decides each frame by
its score, and the status is smoothed on the score; with the hand-set checks on top
(``DecisionConfig.score_checks``), on the score and the checked fraction together.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from glaredet.decision import GlareResult, Region
from glaredet.smoothing import Hysteresis, HysteresisConfig

if TYPE_CHECKING:
    from glaredet.detector import GlareDetector

__all__ = ["FrameResult", "GlareRuns", "StatusTracker", "stream"]


@dataclass
class FrameResult:
    """One frame of a stream.

    Attributes:
        frame: index of the frame in the stream, from 0.
        time_s: ``frame / fps`` when the rate is known, else seconds since the first frame.
        has_glare: the smoothed status (hysteresis).
        raw_has_glare: this frame alone: glare fraction >= the model's ``min_area`` (with
            a frame score: score >= its threshold; with ``score_checks`` too, and the
            checked fraction >= ``min_area``).
        result: the frame's :class:`~glaredet.decision.GlareResult` (no minimum area).
        latency_ms: time spent detecting this frame.
        image: the frame itself, ``(H, W, 3) uint8`` RGB (not copied).
    """

    frame: int
    time_s: float
    has_glare: bool
    raw_has_glare: bool
    result: GlareResult
    latency_ms: float
    image: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """``(H, W) bool``: every detected glare pixel of this frame."""
        return self.result.mask

    @property
    def glare_fraction(self) -> float:
        return self.result.glare_fraction

    @property
    def regions(self) -> list[Region]:
        return self.result.regions

    def feature_mask(self, margin: int = 8) -> np.ndarray:
        """``(H, W) uint8``: 255 where features may be extracted, 0 on glare + ``margin``."""
        return self.result.feature_mask(margin)

    def to_dict(self) -> dict[str, Any]:
        """The STATUS line of ``glaredet video``."""
        return {
            "frame": self.frame,
            "time_s": round(self.time_s, 4),
            "has_glare": self.has_glare,
            "raw_has_glare": self.raw_has_glare,
            "glare_fraction": round(float(self.glare_fraction), 6),
            "regions": [r.to_dict() for r in self.regions],
            "latency_ms": round(self.latency_ms, 2),
        }


class GlareRuns:
    """The runs of consecutive frames with glare in a sequence, fed frame by frame.

    A run spans from its first frame's time to the next clear frame's, or to the last
    frame's when the sequence ends in it; times are in any unit (seconds, ns), or None
    where a frame has none (its spans are then None).

    Attributes:
        longest_frames: the most frames of one run (the first such run).
        longest_frames_span: that run's span (None: a time was missing).
        longest_span: the longest span of any run (0 without one).

    >>> runs = GlareRuns()
    >>> for on, t in [(0, 0.0), (1, 0.1), (1, 0.2), (0, 0.3), (1, 0.4)]:
    ...     runs.add(bool(on), t)
    >>> runs.finish()
    >>> runs.longest_frames, round(runs.longest_frames_span, 2), round(runs.longest_span, 2)
    (2, 0.2, 0.2)
    """

    def __init__(self) -> None:
        self.longest_frames = 0
        self.longest_frames_span: float | None = None
        self.longest_span: float = 0
        self._open = False
        self._frames = 0
        self._start: float | None = None
        self._last: float | None = None

    def add(self, has_glare: bool, time: float | None) -> None:
        """One more frame: whether it has glare, and its time."""
        if has_glare and not self._open:
            self._open, self._frames, self._start = True, 0, time
        if has_glare:
            self._frames += 1
        elif self._open:
            self._close(time)
        self._last = time

    def finish(self) -> None:
        """The sequence has ended: a run still open ends at the last frame."""
        if self._open:
            self._close(self._last)

    def _close(self, end: float | None) -> None:
        span = None if end is None or self._start is None else end - self._start
        if self._frames > self.longest_frames:
            self.longest_frames, self.longest_frames_span = self._frames, span
        if span is not None:
            self.longest_span = max(self.longest_span, span)
        self._open = False


class StatusTracker:
    """The smoothed glare status of one camera, one frame at a time.

    :func:`stream` runs one over an iterable; a log holding several cameras (a robot log
    with interleaved topics, :mod:`glaredet.rosbag`) keeps one per camera.

    Example:
        >>> from glaredet import GlareDetector
        >>> from glaredet.synthetic import example_scene
        >>> tracker = StatusTracker(GlareDetector.from_pretrained("fast"))
        >>> r = tracker.update(example_scene()[0], time_s=0.0)
        >>> r.frame, r.raw_has_glare
        (0, True)
    """

    def __init__(self, detector: GlareDetector, smoothing: HysteresisConfig | None = None):
        self.detector = detector
        decision = detector.decision
        self._per_frame = replace(decision, min_area=0.0)
        scored = decision.frame_score
        self._hyst = Hysteresis(
            smoothing, decision.min_area, scored.threshold if scored is not None else None
        )
        self.frames = 0

    def update(self, frame: np.ndarray, time_s: float) -> FrameResult:
        """Detect glare in ``frame`` (``(H, W, 3) uint8`` RGB) and advance the status."""
        min_area = self.detector.decision.min_area
        t0 = time.perf_counter()
        r = self.detector.detect(frame, decision=self._per_frame)
        latency = (time.perf_counter() - t0) * 1000
        # the status reads the fraction found before any growth (DecisionConfig.grow_to):
        # growing the found regions flags no frame that was not flagged
        found = r.glare_fraction if r.found_fraction is None else r.found_fraction
        checked: float | None = None
        if r.score is None:
            raw, level = found > 0 and found >= min_area, found
        elif self.detector.decision.score_checks:  # the score and the checks, both smoothed
            raw, level, checked = r.has_glare and found >= min_area, r.score, found
        else:  # a learned frame score decides, and is smoothed
            raw, level = r.has_glare, r.score
        out = FrameResult(
            frame=self.frames,
            time_s=time_s,
            has_glare=self._hyst.update(level, checked),
            raw_has_glare=bool(raw),
            result=r,
            latency_ms=latency,
            image=frame,
        )
        self.frames += 1
        return out


def stream(
    detector: GlareDetector,
    frames: Iterable[np.ndarray],
    smoothing: HysteresisConfig | None = None,
    fps: float | None = None,
) -> Iterator[FrameResult]:
    """Detect glare in each frame of ``frames`` (``(H, W, 3) uint8`` RGB) and smooth it.

    Args:
        detector: the detector to use (its decision gives ``min_area``).
        frames: any iterable of RGB frames; sizes may change between frames.
        smoothing: hysteresis parameters (default :class:`HysteresisConfig`).
        fps: frame rate for ``time_s``; None: wall-clock seconds since the first frame.
    """
    tracker = StatusTracker(detector, smoothing)
    start = time.perf_counter()
    for i, frame in enumerate(frames):
        yield tracker.update(frame, i / fps if fps else time.perf_counter() - start)
