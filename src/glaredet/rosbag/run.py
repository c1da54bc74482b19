"""``glaredet bag``: glare status of every camera message of a robot log, written as a log.

Per input message, under ``BASE/glare/`` where ``BASE`` is the input topic without a
trailing ``/compressed``, with the input's log time and header stamp:

- ``status`` (``std_msgs/String``): one JSON object, the smoothed ``has_glare``, the
  frame's own ``raw_has_glare``, ``score`` (models with a frame score),
  ``glare_fraction``, ``threshold``, ``regions`` (``bbox`` x, y, width, height in
  pixels), ``stamp_ns``, ``frame`` (per topic, from 0), ``width``, ``height``;
- ``mask`` (``sensor_msgs/Image``, ``mono8``, the input's size): 255 on glare;
- ``features`` (``mono8``, with ``feature_margin``): 255 where a feature detector may
  look, 0 on glare and the margin around it;
- the input messages themselves under their own topics with ``copy_input``.

Each topic keeps its own smoothed status (:class:`glaredet.stream.StatusTracker`). A
message that cannot be read (corrupt JPEG, wrong size for its encoding, unknown encoding)
is counted and reported with its topic and stamp; the run goes on. A log with a damaged
end is read up to the damage (:mod:`glaredet.rosbag.reader`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from glaredet.rosbag.images import BadMessage, message_to_rgb
from glaredet.rosbag.reader import LogMessage, LogReader, stamp_ns
from glaredet.rosbag.writer import LogWriter
from glaredet.stopping import requested
from glaredet.stream import FrameResult, GlareRuns, StatusTracker

if TYPE_CHECKING:
    from glaredet.detector import GlareDetector
    from glaredet.smoothing import HysteresisConfig

__all__ = [
    "BagFrame",
    "BagProblem",
    "BagSummary",
    "TopicSummary",
    "iter_frames",
    "output_topics",
    "run_bag",
]


class BagFrame(NamedTuple):
    """One camera frame of a log: its topic, header stamp (ns) and ``(H, W, 3) uint8`` RGB."""

    topic: str
    stamp_ns: int
    image: np.ndarray


@dataclass(frozen=True)
class BagProblem:
    """A message that could not be read: topic, stamp (ns; its log time when its header
    could not be read) and why."""

    topic: str
    stamp_ns: int
    reason: str

    def to_text(self) -> str:
        sec, nsec = divmod(self.stamp_ns, 1_000_000_000)
        return f"{self.topic} at stamp {sec}.{nsec:09d}: {self.reason}"


def _decoded(m: LogMessage) -> tuple[Any, int, np.ndarray | BagProblem]:
    """(message, stamp ns, RGB image or the problem) of a log message; the message is
    None (and the stamp its log time) where it does not deserialize."""
    try:
        msg = m.message()
    except BadMessage as exc:
        return None, m.log_ns, BagProblem(m.topic, m.log_ns, str(exc))
    stamp = stamp_ns(msg, m.log_ns)
    try:
        return msg, stamp, message_to_rgb(m.msgtype, msg)
    except BadMessage as exc:
        return msg, stamp, BagProblem(m.topic, stamp, str(exc))


def iter_frames(
    path: str | os.PathLike[str],
    topics: Sequence[str] | None = None,
    problems: list[BagProblem] | None = None,
) -> Iterator[BagFrame]:
    """The camera frames of a robot log in log order, as :class:`BagFrame`.

    ``det.stream(f.image for f in iter_frames("drive.bag", ["/cam/image_raw"]))`` gives the
    smoothed status of one camera. Messages that cannot be read are skipped, and appended
    to ``problems`` when a list is given.

    Args:
        path: a ROS 1 bag, a ROS 2 bag folder, an ``.mcap`` or ``.db3`` file.
        topics: image topics to read (None: every image topic of the log).
    """
    reader = LogReader(path)
    for m in reader.messages(list(reader.topics) if topics is None else topics):
        _, stamp, rgb = _decoded(m)
        if isinstance(rgb, BagProblem):
            if problems is not None:
                problems.append(rgb)
            continue
        yield BagFrame(m.topic, stamp, rgb)


def output_topics(topics: Sequence[str]) -> dict[str, str]:
    """Input topic -> the base of its outputs (``BASE/glare/status`` ...): the topic
    without a trailing ``/compressed``, or the whole topic where two would meet."""
    bases = {t: t.removesuffix("/compressed") or t for t in topics}
    if len(set(bases.values())) < len(bases):
        return {t: t for t in topics}
    return bases


@dataclass
class TopicSummary:
    """One input topic of a run: frames read, bad messages, frames with glare (smoothed),
    the longest stretch of glare in seconds (from its first frame to the next clear one,
    or the last frame)."""

    topic: str
    frames: int = 0
    bad: int = 0
    glare_frames: int = 0
    runs: GlareRuns = field(default_factory=GlareRuns, repr=False)

    @property
    def longest_glare_s(self) -> float:
        return self.runs.longest_span / 1e9  # the runs are fed stamps in ns

    def add(self, stamp: int, has_glare: bool) -> None:
        self.frames += 1
        self.glare_frames += int(has_glare)
        self.runs.add(has_glare, stamp)

    def finish(self) -> None:
        self.runs.finish()

    def to_text(self) -> str:
        share = self.glare_frames / self.frames if self.frames else 0.0
        bits = [
            f"{self.topic}: {self.frames} frame(s)",
            f"glare in {share:.1%}",
            f"longest glare {self.longest_glare_s:.2f} s",
        ]
        if self.bad:
            bits.append(f"{self.bad} unreadable message(s)")
        return ", ".join(bits)


@dataclass
class BagSummary:
    """What :func:`run_bag` did."""

    topics: dict[str, TopicSummary] = field(default_factory=dict)
    problems: list[BagProblem] = field(default_factory=list)
    damaged: bool = False
    interrupted: bool = False
    written: int = 0

    def to_text(self) -> str:
        lines = [s.to_text() for s in self.topics.values()]
        if self.damaged:
            lines.append("the log's end is damaged: read up to the damage")
        if self.interrupted:
            lines.append("stopped by the user")
        return "\n".join(lines)


def _status(fr: FrameResult, stamp: int, topic: str) -> str:
    r = fr.result
    doc = {
        "topic": topic,
        "stamp_ns": stamp,
        **fr.to_dict(),
        "threshold": round(float(r.threshold), 6),
        **({} if r.score is None else {"score": round(float(r.score), 6)}),
        "width": int(r.mask.shape[1]),
        "height": int(r.mask.shape[0]),
    }
    doc.pop("time_s")
    return json.dumps(doc, allow_nan=False)


def run_bag(
    detector: GlareDetector,
    source: str | os.PathLike[str],
    out: str | os.PathLike[str],
    topics: Sequence[str],
    smoothing: HysteresisConfig | None = None,
    feature_margin: int | None = None,
    copy_input: bool = False,
    progress: bool = False,
) -> BagSummary:
    """Detect glare in every message of ``topics`` and write the output log ``out``
    (see the module docstring).

    Raises:
        LogError: the log cannot be opened, or a topic is not one of its image topics.
        OutputError: the output cannot be written (nothing is left behind then).
    """
    from tqdm import tqdm

    reader = LogReader(source)
    messages = reader.messages(topics)  # checks the topics before anything is written
    bases = output_topics(topics)
    summary = BagSummary(topics={t: TopicSummary(t) for t in topics})
    trackers = {t: StatusTracker(detector, smoothing) for t in topics}
    first: dict[str, int] = {}
    total = sum(reader.topics[t][1] for t in topics) or None
    writer = LogWriter(out)
    keep = False
    try:
        for m in tqdm(messages, total=total, unit="msg", disable=not progress, leave=False):
            _one(m, writer, trackers, bases, summary, first, feature_margin, copy_input)
            if requested() is not None:
                summary.interrupted = True
                break
        keep = True
    except KeyboardInterrupt:
        summary.interrupted = keep = True
    finally:
        summary.damaged = reader.damaged
        for s in summary.topics.values():
            s.finish()
        writer.close(keep=keep)
        summary.written = writer.written if keep else 0
    return summary


def _one(
    m: LogMessage,
    writer: LogWriter,
    trackers: dict[str, StatusTracker],
    bases: dict[str, str],
    summary: BagSummary,
    first: dict[str, int],
    feature_margin: int | None,
    copy_input: bool,
) -> None:
    """One input message: its outputs written, or its problem counted."""
    topic = summary.topics[m.topic]
    msg, stamp, rgb = _decoded(m)
    if isinstance(rgb, BagProblem):
        topic.bad += 1
        summary.problems.append(rgb)
        return
    start = first.setdefault(m.topic, stamp)
    fr = trackers[m.topic].update(rgb, (stamp - start) / 1e9)
    topic.add(stamp, fr.has_glare)
    frame_id = str(msg.header.frame_id)
    base = bases[m.topic] + "/glare"
    if copy_input:
        writer.copy(m.topic, m.msgtype, m.log_ns, stamp, msg)
    writer.string(base + "/status", m.log_ns, _status(fr, stamp, m.topic))
    mask = np.where(fr.mask, 255, 0).astype(np.uint8)
    writer.image(base + "/mask", m.log_ns, stamp, frame_id, mask)
    if feature_margin is not None:
        writer.image(base + "/features", m.log_ns, stamp, frame_id, fr.feature_mask(feature_margin))
