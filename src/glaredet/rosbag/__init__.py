"""Robot logs in, glare topics out: ROS 1 bags, ROS 2 bags (sqlite3 or MCAP storage) and
MCAP files, read and written with the pure-Python ``rosbags`` (no ROS installation).

Needs the ``ros`` extra: ``pip install 'glaredet[ros]'``.

- :func:`iter_frames`: the camera frames of a log, ``(topic, stamp_ns, image)``;
- :func:`run_bag`: the ``glaredet bag`` command's work (status, masks, feature masks).
"""

from __future__ import annotations

from glaredet.errors import GlareDetError, MissingExtraError

try:
    import mcap  # noqa: F401
    import rosbags  # noqa: F401
except ImportError:  # pragma: no cover - only without the extra
    raise MissingExtraError("reading robot logs (glaredet.rosbag)", "ros") from None

from glaredet.rosbag.example import write_example_log
from glaredet.rosbag.images import BadMessage
from glaredet.rosbag.reader import LogError, LogReader, image_topics
from glaredet.rosbag.run import BagFrame, BagProblem, BagSummary, iter_frames, run_bag
from glaredet.rosbag.writer import LogWriter, OutputError

__all__ = [
    "BadMessage",
    "BagFrame",
    "BagProblem",
    "BagSummary",
    "GlareDetError",
    "LogError",
    "LogReader",
    "LogWriter",
    "OutputError",
    "image_topics",
    "iter_frames",
    "run_bag",
    "write_example_log",
]
