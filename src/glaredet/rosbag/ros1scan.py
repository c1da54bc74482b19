"""Read a ROS 1 bag front to back, without its index: what a recorder that was killed
(or a copy that was cut short) leaves behind is still read up to the damage.

A ROS 1 bag (format 2.0) is a sequence of records, each ``header_len, header, data_len,
data`` (little-endian ``uint32`` lengths; the header a list of ``len, name=value``
fields, ``op`` naming the record's kind). Messages live in chunks (op 0x05), raw or
compressed with bz2 or lz4, next to the connection records (op 0x07) that name their
topic and type. The index at the end of the file, which a truncated bag lacks, is not
needed to read them in order.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import BinaryIO

__all__ = ["MAGIC", "Ros1Message", "scan_ros1"]

MAGIC = b"#ROSBAG V2.0\n"
_MSG, _CHUNK, _CONN = 0x02, 0x05, 0x07


@dataclass(frozen=True)
class Ros1Message:
    """One message found by :func:`scan_ros1`: its topic, ROS 1 type name (e.g.
    ``sensor_msgs/Image``), record time in ns and serialized bytes."""

    topic: str
    msgtype: str
    time_ns: int
    data: bytes


class _Cut(Exception):
    """The data ended inside a record."""


def _fields(header: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(header):
        (n,) = struct.unpack_from("<I", header, pos)
        field = header[pos + 4 : pos + 4 + n]
        if len(field) < n or b"=" not in field:
            raise _Cut
        name, value = field.split(b"=", 1)
        out[name.decode("ascii", "replace")] = value
        pos += 4 + n
    return out


def _records(buf: bytes) -> Iterator[tuple[dict[str, bytes], bytes]]:
    """The complete records of ``buf``; stops (no error) at a record cut short."""
    pos = 0
    while pos + 4 <= len(buf):
        (hlen,) = struct.unpack_from("<I", buf, pos)
        if pos + 8 + hlen > len(buf):
            return
        header = buf[pos + 4 : pos + 4 + hlen]
        (dlen,) = struct.unpack_from("<I", buf, pos + 4 + hlen)
        start = pos + 8 + hlen
        if start + dlen > len(buf):
            return
        try:
            fields = _fields(header)
        except _Cut:
            return
        yield fields, buf[start : start + dlen]
        pos = start + dlen


def _read_record(f: BinaryIO) -> tuple[dict[str, bytes], bytes] | None:
    """The next record of the file, or None at its end (or where it was cut)."""
    head = f.read(4)
    if len(head) < 4:
        return None
    (hlen,) = struct.unpack("<I", head)
    header = f.read(hlen)
    size = f.read(4)
    if len(header) < hlen or len(size) < 4:
        return None
    (dlen,) = struct.unpack("<I", size)
    data = f.read(dlen)
    try:
        fields = _fields(header)
    except _Cut:
        return None
    if len(data) < dlen:
        # a chunk cut short: raw chunks still give their complete records
        return (fields, data) if fields.get("op") == bytes([_CHUNK]) else None
    return fields, data


def _uncompress(fields: dict[str, bytes], data: bytes) -> bytes:
    kind = fields.get("compression", b"none")
    try:
        if kind == b"none":
            return data
        if kind == b"bz2":
            return bz2.decompress(data)
        if kind == b"lz4":
            import lz4.frame

            return bytes(lz4.frame.decompress(data))
    except (OSError, ValueError, RuntimeError, EOFError):
        return b""  # a compressed chunk cut short holds nothing we can read
    return b""


def scan_ros1(f: BinaryIO) -> Iterator[Ros1Message]:
    """Every message of a ROS 1 bag, in file order, up to where the file ends or breaks.

    Raises:
        ValueError: the file does not start like a ROS 1 bag (format 2.0).
    """
    if f.read(len(MAGIC)) != MAGIC:
        raise ValueError("not a ROS 1 bag (format 2.0)")
    conns: dict[int, tuple[str, str]] = {}
    while (rec := _read_record(f)) is not None:
        fields, data = rec
        op = fields.get("op", b"\0")[0]
        if op == _CONN:
            conns[_conn_id(fields)] = _connection(fields, data)
        elif op == _CHUNK:
            yield from _chunk_messages(_uncompress(fields, data), conns)


def _conn_id(fields: dict[str, bytes]) -> int:
    return int(struct.unpack("<I", fields["conn"][:4])[0])


def _connection(fields: dict[str, bytes], data: bytes) -> tuple[str, str]:
    inner = _fields(data)
    topic = fields.get("topic", inner.get("topic", b"")).decode("utf-8", "replace")
    return topic, inner.get("type", b"").decode("utf-8", "replace")


def _chunk_messages(buf: bytes, conns: dict[int, tuple[str, str]]) -> Iterator[Ros1Message]:
    for fields, data in _records(buf):
        op = fields.get("op", b"\0")[0]
        if op == _CONN:
            conns[_conn_id(fields)] = _connection(fields, data)
        elif op == _MSG and "conn" in fields and len(fields.get("time", b"")) == 8:
            cid = _conn_id(fields)
            if cid in conns:
                sec, nsec = struct.unpack("<II", fields["time"])
                topic, msgtype = conns[cid]
                yield Ros1Message(topic, msgtype, sec * 1_000_000_000 + nsec, data)
