"""Write an output log: ``.mcap`` (one MCAP file, ROS 2 messages, what Foxglove opens),
``.bag`` (ROS 1) or any other name (a ROS 2 bag folder with MCAP storage, what
``ros2 bag play`` reads).

The log is written beside its final place under a temporary name and renamed when
:meth:`LogWriter.close` keeps it, so a reader never sees half a log.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.errors import GlareDetError

__all__ = ["LogWriter", "OutputError", "log_format"]


class OutputError(GlareDetError):
    """An output log that cannot be written."""


def log_format(path: str | os.PathLike[str]) -> str:
    """``"mcap"``, ``"ros1"`` or ``"ros2"``: what :class:`LogWriter` writes at ``path``."""
    suffix = Path(path).suffix.lower()
    return "mcap" if suffix == ".mcap" else "ros1" if suffix == ".bag" else "ros2"


class LogWriter:
    """Messages out, by topic: :meth:`image`, :meth:`compressed`, :meth:`string`.

    Args:
        path: the output (see the module docstring for the formats).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        self.format = log_format(self.path)
        self.ros1 = self.format == "ros1"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        parent = self.path.parent
        parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=parent))
        self.written = 0
        self._conns: dict[tuple[str, str], Any] = {}
        self._seq: dict[str, int] = {}
        try:
            self.writer = self._open()
        except Exception as exc:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise OutputError(f"{self.path}: cannot be written ({exc})") from None

    def _open(self) -> Any:
        if self.ros1:
            from rosbags.rosbag1 import Writer as Writer1

            w1 = Writer1(self.tmp / self.path.name)
            w1.open()
            return w1
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        name = self.path.stem if self.format == "mcap" else self.path.name
        w2 = Writer2(self.tmp / name, version=9, storage_plugin=StoragePlugin.MCAP)
        w2.open()
        return w2

    # ------------------------------------------------------------ messages
    def _header(self, topic: str, stamp_ns: int, frame_id: str) -> Any:
        t = self.store.types
        stamp = t["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
        )
        if self.ros1:
            seq = self._seq.get(topic, 0)
            self._seq[topic] = seq + 1
            return t["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame_id)
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def _write(self, topic: str, msgtype: str, log_ns: int, msg: Any) -> None:
        key = (topic, msgtype)
        if key not in self._conns:
            self._conns[key] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        if self.ros1:
            data = self.store.serialize_ros1(msg, msgtype)
        else:
            data = self.store.serialize_cdr(msg, msgtype)
        self.writer.write(self._conns[key], int(log_ns), data)
        self.written += 1

    def image(
        self,
        topic: str,
        log_ns: int,
        stamp_ns: int,
        frame_id: str,
        pixels: np.ndarray,
        encoding: str = "",
    ) -> None:
        """A ``sensor_msgs/Image``: ``(H, W) uint8`` as ``mono8``, ``(H, W, 3) uint8`` as
        ``rgb8`` (or ``encoding``)."""
        a = np.ascontiguousarray(pixels, np.uint8)
        channels = 1 if a.ndim == 2 else a.shape[2]
        enc = encoding or ("mono8" if channels == 1 else "rgb8")
        msg = self.store.types["sensor_msgs/msg/Image"](
            header=self._header(topic, stamp_ns, frame_id),
            height=a.shape[0],
            width=a.shape[1],
            encoding=enc,
            is_bigendian=0,
            step=a.shape[1] * channels,
            data=a.reshape(-1),
        )
        self._write(topic, "sensor_msgs/msg/Image", log_ns, msg)

    def compressed(
        self, topic: str, log_ns: int, stamp_ns: int, frame_id: str, data: bytes, fmt: str = "jpeg"
    ) -> None:
        """A ``sensor_msgs/CompressedImage`` of encoded bytes (``fmt``: jpeg, png)."""
        msg = self.store.types["sensor_msgs/msg/CompressedImage"](
            header=self._header(topic, stamp_ns, frame_id),
            format=fmt,
            data=np.frombuffer(data, np.uint8),
        )
        self._write(topic, "sensor_msgs/msg/CompressedImage", log_ns, msg)

    def copy(self, topic: str, msgtype: str, log_ns: int, stamp_ns: int, msg: Any) -> None:
        """An input image message written as it came (its fields, in this log's ROS)."""
        header = self._header(topic, stamp_ns, str(msg.header.frame_id))
        t = self.store.types[msgtype]
        if msgtype.endswith("CompressedImage"):
            out = t(header=header, format=str(msg.format), data=np.asarray(msg.data, np.uint8))
        else:
            out = t(
                header=header,
                height=int(msg.height),
                width=int(msg.width),
                encoding=str(msg.encoding),
                is_bigendian=int(msg.is_bigendian),
                step=int(msg.step),
                data=np.asarray(msg.data, np.uint8),
            )
        self._write(topic, msgtype, log_ns, out)

    def string(self, topic: str, log_ns: int, text: str) -> None:
        """A ``std_msgs/String``."""
        self._write(
            topic, "std_msgs/msg/String", log_ns, self.store.types["std_msgs/msg/String"](data=text)
        )

    # ------------------------------------------------------------ closing
    def close(self, keep: bool) -> None:
        """Finish the log and move it into place (``keep`` and anything written), or
        remove it."""
        try:
            self.writer.close()
            if keep and self.written:
                self._publish()
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)

    def _publish(self) -> None:
        if self.format == "mcap":
            inner = self.tmp / self.path.stem
            made = next(inner.glob("*.mcap"))
        else:
            made = self.tmp / self.path.name
        if self.path.is_dir():
            shutil.rmtree(self.path)
        with contextlib.suppress(FileNotFoundError):
            if not self.path.is_dir():
                self.path.unlink()
        os.replace(made, self.path)
