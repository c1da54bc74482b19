"""Small robot logs written with rosbags for the tests of glaredet.rosbag: two cameras
(a raw ``rgb8`` topic and a JPEG topic) of the built-in sun video at 10 Hz."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.synthetic import sun_video

N, SUN, HZ = 30, range(8, 20), 10
RAW, JPEG = "/front/image_raw", "/rear/image_raw/compressed"
T0 = 1_700_000_000 * 10**9  # the first frame's stamp (ns)


def stamp(i: int) -> int:
    return T0 + i * 10**9 // HZ


def frames(width: int = 160, height: int = 120) -> list[np.ndarray]:
    return sun_video(N, SUN, width=width, height=height)


def jpeg_bytes(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 95]
    )
    assert ok
    return buf.tobytes()


def _store(ros1: bool) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def header(store: Any, ros1: bool, ns: int, seq: int = 0) -> Any:
    t = store.types
    time = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    if ros1:
        return t["std_msgs/msg/Header"](seq=seq, stamp=time, frame_id="cam")
    return t["std_msgs/msg/Header"](stamp=time, frame_id="cam")


def raw_message(store: Any, ros1: bool, ns: int, rgb: np.ndarray, **over: Any) -> Any:
    h, w = rgb.shape[:2]
    fields = dict(
        height=h,
        width=w,
        encoding="rgb8",
        is_bigendian=0,
        step=w * 3,
        data=np.ascontiguousarray(rgb).reshape(-1),
    )
    fields.update(over)
    return store.types["sensor_msgs/msg/Image"](header=header(store, ros1, ns), **fields)


def compressed_message(store: Any, ros1: bool, ns: int, data: bytes) -> Any:
    return store.types["sensor_msgs/msg/CompressedImage"](
        header=header(store, ros1, ns), format="jpeg", data=np.frombuffer(data, np.uint8)
    )


def write_log(path: Path, kind: str, corrupt: int | None = 12, width: int = 160) -> Path:
    """A log of ``kind`` (``ros1``, ``sqlite3``, ``mcap`` folder, ``mcap-file``) at ``path``
    with both cameras; the JPEG message of frame ``corrupt`` is not a JPEG."""
    ros1 = kind == "ros1"
    store = _store(ros1)
    images = frames(width, width * 3 // 4)
    writer, folder = _writer(path, kind)
    with writer as w:
        raw = w.add_connection(RAW, "sensor_msgs/msg/Image", typestore=store)
        jpg = w.add_connection(JPEG, "sensor_msgs/msg/CompressedImage", typestore=store)
        ser = store.serialize_ros1 if ros1 else store.serialize_cdr
        for i, rgb in enumerate(images):
            ns = stamp(i)
            data = b"\xff\xd8 not a jpeg" if i == corrupt else jpeg_bytes(rgb)
            w.write(raw, ns, ser(raw_message(store, ros1, ns, rgb), "sensor_msgs/msg/Image"))
            w.write(
                jpg,
                ns + 1000,
                ser(compressed_message(store, ros1, ns, data), "sensor_msgs/msg/CompressedImage"),
            )
    if kind == "mcap-file":
        made = next(folder.glob("*.mcap"))
        made.rename(path)
        for left in folder.iterdir():
            left.unlink()
        folder.rmdir()
    return path


def _writer(path: Path, kind: str) -> tuple[Any, Path]:
    if kind == "ros1":
        from rosbags.rosbag1 import Writer as W1

        w1 = W1(path)
        w1.chunk_threshold = 128 * 1024  # several chunks, as a real recorder writes
        return w1, path
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as W2

    folder = path.with_suffix("") if kind == "mcap-file" else path
    plugin = StoragePlugin.SQLITE3 if kind == "sqlite3" else StoragePlugin.MCAP
    return W2(folder, version=9, storage_plugin=plugin), folder


def truncate(path: Path, share: float = 0.6) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * share)])
    return path
