"""A small robot log to try ``glaredet bag`` on: the built-in sun video as a camera."""

from __future__ import annotations

import os

from glaredet.io import encode_image
from glaredet.rosbag.writer import LogWriter
from glaredet.synthetic import sun_video

__all__ = ["EXAMPLE_TOPIC", "write_example_log"]

EXAMPLE_TOPIC = "/camera/image_raw/compressed"


def write_example_log(
    path: str | os.PathLike[str], frames: int = 60, hz: float = 10.0, width: int = 320
) -> str:
    """Write ``frames`` JPEG frames of the built-in road scene on :data:`EXAMPLE_TOPIC`,
    ``hz`` a second, the sun in view for the middle third; the format follows the name
    (``.mcap``, ``.bag``, else a ROS 2 folder). Returns the topic.

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> write_example_log(d / "sun.mcap", frames=3, width=64)
    '/camera/image_raw/compressed'
    """
    sun = range(frames // 3, 2 * frames // 3)
    writer = LogWriter(path)
    try:
        for i, rgb in enumerate(sun_video(frames, sun, width=width, height=width * 3 // 4)):
            ns = 1_700_000_000 * 10**9 + int(i * 1e9 / hz)
            writer.compressed(EXAMPLE_TOPIC, ns, ns, "camera", encode_image(rgb, ".jpg", 95))
    except BaseException:
        writer.close(keep=False)
        raise
    writer.close(keep=True)
    return EXAMPLE_TOPIC
