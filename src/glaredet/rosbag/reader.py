"""Open a robot log and read its camera messages in log order, without ROS installed.

Reads ROS 1 bags (``.bag``), ROS 2 bags (a folder with ``metadata.yaml``, sqlite3 or
MCAP storage) and plain ``.mcap`` / ``.db3`` files with ``rosbags``. A log whose end is
damaged (a recorder killed mid-write, a copy cut short) is read front to back without its
index, up to the damage: ROS 1 bags and MCAP files are written in order, so everything
before the cut is kept (:attr:`LogReader.damaged` tells). A ROS 2 folder without its
``metadata.yaml`` (written only when a recording ends cleanly) is read from its single
storage file. An sqlite3 file is a database, not a stream: a damaged one is refused.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from glaredet.errors import GlareDetError

__all__ = ["IMAGE_TYPES", "LogError", "LogMessage", "LogReader", "image_topics", "stamp_ns"]

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


class LogError(GlareDetError):
    """A robot log that cannot be opened or read at all."""


@dataclass
class LogMessage:
    """One image message: its topic, type (ROS 2 spelling), log time in ns and its
    serialized bytes, deserialized by :meth:`message`."""

    topic: str
    msgtype: str
    log_ns: int
    raw: bytes
    decode: Callable[[bytes, str], Any]
    typename: str

    def message(self) -> Any:
        """The deserialized message (``.header.stamp.sec``/``.nanosec``, ``.data`` ...).

        Raises:
            BadMessage: bytes that do not deserialize as the message's type.
        """
        from glaredet.rosbag.images import BadMessage

        try:
            return self.decode(self.raw, self.typename)
        except Exception as exc:  # rosbags' serde errors, or a struct error on short data
            raise BadMessage(f"does not deserialize as {self.msgtype} ({_reason(exc)})") from None


def stamp_ns(msg: Any, log_ns: int) -> int:
    """A message's header stamp in ns; ``log_ns`` where the driver left it at 0."""
    s = msg.header.stamp
    ns = int(s.sec) * 1_000_000_000 + int(s.nanosec)
    return ns if ns > 0 else log_ns


def _ros2_name(msgtype: str) -> str:
    """``sensor_msgs/Image`` -> ``sensor_msgs/msg/Image`` (ROS 1 names to ROS 2's)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def _storage_file(folder: Path) -> Path | None:
    """The one ``.mcap`` or ``.db3`` of a ROS 2 folder that has no ``metadata.yaml``."""
    found = [p for p in sorted(folder.iterdir()) if p.suffix in (".mcap", ".db3")]
    return found[0] if len(found) == 1 else None


class LogReader:
    """A robot log, opened for reading its image topics.

    Example:
        >>> reader = LogReader("drive.bag")                      # doctest: +SKIP
        >>> reader.topics                                        # doctest: +SKIP
        {'/camera/image_raw': ('sensor_msgs/msg/Image', 1200)}
        >>> for m in reader.messages(["/camera/image_raw"]): ... # doctest: +SKIP

    Attributes:
        path: the log.
        kind: ``"ros1"``, ``"ros2"`` or ``"mcap"`` (a plain MCAP file).
        topics: image topic -> (message type, message count; 0 when unknown).
        damaged: the log's end is damaged; it is read in order up to the damage.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        p = Path(path)
        if not p.exists():
            raise LogError(f"{p}: no such bag or log; check the path")
        if p.is_dir() and not (p / "metadata.yaml").exists():
            inner = _storage_file(p)
            if inner is None:
                raise LogError(f"{p}: a folder without metadata.yaml or one .mcap/.db3 file")
            p = inner
        self.path = p
        self.kind = "ros1" if p.suffix == ".bag" else "mcap" if p.suffix == ".mcap" else "ros2"
        self.damaged = False
        self.topics: dict[str, tuple[str, int]] = {}
        try:
            self.topics = self._indexed_topics()
        except (LogError, FileNotFoundError):
            raise
        except Exception as exc:  # rosbags' many ways of saying "damaged"
            if self.kind == "ros2" and p.suffix != ".mcap" and not _mcap_inside(p):
                raise LogError(
                    f"{p}: cannot be read ({_reason(exc)}); an sqlite3 bag that "
                    "is damaged cannot be recovered here"
                ) from None
            self.damaged = True
            self.topics = self._scanned_topics()

    # ------------------------------------------------------------ indexed
    def _any_reader(self) -> Any:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        store = Stores.ROS1_NOETIC if self.kind == "ros1" else Stores.ROS2_HUMBLE
        return AnyReader([self.path], default_typestore=get_typestore(store))

    def _indexed_topics(self) -> dict[str, tuple[str, int]]:
        with self._any_reader() as r:
            return {
                t: (_ros2_name(i.msgtype or ""), int(i.msgcount))
                for t, i in r.topics.items()
                if _ros2_name(i.msgtype or "") in IMAGE_TYPES
            }

    def _indexed_messages(self, topics: set[str]) -> Iterator[LogMessage]:
        with self._any_reader() as r:
            conns = [c for c in r.connections if c.topic in topics]
            if not conns:
                return
            it = r.messages(connections=conns)
            while True:
                try:
                    con, t, raw = next(it)
                except StopIteration:
                    return
                except Exception:  # damaged past the index: what came before stays
                    self.damaged = True
                    return
                store = r.typestore
                decode = store.deserialize_cdr if r.is2 else store.deserialize_ros1
                yield LogMessage(
                    con.topic, _ros2_name(con.msgtype), int(t), bytes(raw), decode, con.msgtype
                )

    # ------------------------------------------------------------ damaged
    def _scan(self) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, ROS 2 type, log ns, serialized) of every message, read in file order."""
        with open(self._stream_file(), "rb") as f:
            if self.kind == "ros1":
                from glaredet.rosbag.ros1scan import scan_ros1

                try:
                    for m in scan_ros1(f):
                        yield m.topic, _ros2_name(m.msgtype), m.time_ns, m.data
                except ValueError as exc:
                    raise LogError(f"{self.path}: {exc}") from None
            else:
                yield from _scan_mcap(f)

    def _stream_file(self) -> Path:
        """The file read front to back: the log, or the MCAP file of a ROS 2 folder."""
        if self.path.is_dir():
            return next(q for q in sorted(self.path.iterdir()) if q.suffix == ".mcap")
        return self.path

    def _scanned_topics(self) -> dict[str, tuple[str, int]]:
        found: dict[str, tuple[str, int]] = {}
        for topic, msgtype, _, _ in self._scan():
            if msgtype in IMAGE_TYPES:
                found[topic] = (msgtype, found.get(topic, (msgtype, 0))[1] + 1)
        if not found:
            raise LogError(f"{self.path}: damaged, and no image message could be read")
        return found

    def _scanned_messages(self, topics: set[str]) -> Iterator[LogMessage]:
        from rosbags.typesys import Stores, get_typestore

        if self.kind == "ros1":
            store = get_typestore(Stores.ROS1_NOETIC)
            decode = store.deserialize_ros1
        else:
            store = get_typestore(Stores.ROS2_HUMBLE)
            decode = store.deserialize_cdr
        for topic, msgtype, t, raw in self._scan():
            if topic in topics and msgtype in IMAGE_TYPES:
                yield LogMessage(topic, msgtype, t, raw, decode, msgtype)

    # ------------------------------------------------------------ public
    def messages(self, topics: Sequence[str]) -> Iterator[LogMessage]:
        """The messages of ``topics`` in log order (deserialize each with
        :meth:`LogMessage.message`).

        Raises:
            LogError: a topic that is not an image topic of this log.
        """
        unknown = [t for t in topics if t not in self.topics]
        if unknown:
            have = ", ".join(self.topics) or "none"
            raise LogError(f"{self.path}: no image topic {unknown[0]!r} (image topics: {have})")
        wanted = set(topics)
        if self.damaged:
            return self._scanned_messages(wanted)
        return self._indexed_messages(wanted)


def _mcap_inside(p: Path) -> bool:
    return p.is_dir() and any(q.suffix == ".mcap" for q in p.iterdir())


def _reason(exc: BaseException) -> str:
    text = " ".join(str(a) for a in exc.args) or type(exc).__name__
    return text.splitlines()[0] if text else type(exc).__name__


def _scan_mcap(f: Any) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, schema name, log ns, data) of an MCAP file's messages, read in order."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    try:
        for rec in StreamReader(f).records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
            elif isinstance(rec, Message) and rec.channel_id in channels:
                topic, name = channels[rec.channel_id]
                yield topic, name, int(rec.log_time), bytes(rec.data)
    except Exception:  # the cut: every complete record before it was given
        return


def image_topics(path: str | os.PathLike[str]) -> dict[str, tuple[str, int]]:
    """The image topics of a log: topic -> (message type, message count)."""
    return LogReader(path).topics
