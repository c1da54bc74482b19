"""``sensor_msgs/Image`` and ``sensor_msgs/CompressedImage`` messages to RGB arrays.

Raw encodings: ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``, ``8UC1``, ``8UC3``
(taken as BGR, OpenCV's order), ``8UC4`` (BGRA), ``mono16``, ``16UC1``, ``rgb16``,
``bgr16``, ``rgba16``, ``bgra16`` (big-endian data is swapped; 16-bit values scaled by
:func:`glaredet.io.to_rgb8`'s bit-depth rule), the four 8-bit Bayer patterns
(``bayer_rggb8`` ...) and the packed YUV 4:2:2 ``yuv422`` (UYVY) and ``yuv422_yuy2``
(YUYV). Rows may be padded (``step`` > width x bytes per pixel). Compressed: anything
:func:`glaredet.io.decode_image` reads (JPEG, PNG, ...); ``compressedDepth`` is a depth
map, not a camera image, and is refused.

Every refusal raises :class:`BadMessage` with one line saying what is wrong.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from glaredet.errors import GlareDetError, ImageReadError
from glaredet.io import MAX_PIXELS, decode_image, to_rgb8

__all__ = ["ENCODINGS", "BadMessage", "compressed_to_rgb", "image_to_rgb", "message_to_rgb"]


class BadMessage(GlareDetError):
    """An image message that cannot be turned into an image (its reason is the text)."""


# encoding -> (dtype, channels, how to reach RGB)
_PLAIN: dict[str, tuple[type, int, str]] = {
    "rgb8": (np.uint8, 3, "rgb"),
    "bgr8": (np.uint8, 3, "bgr"),
    "rgba8": (np.uint8, 4, "rgba"),
    "bgra8": (np.uint8, 4, "bgra"),
    "mono8": (np.uint8, 1, "mono"),
    "8UC1": (np.uint8, 1, "mono"),
    "8UC3": (np.uint8, 3, "bgr"),
    "8UC4": (np.uint8, 4, "bgra"),
    "mono16": (np.uint16, 1, "mono"),
    "16UC1": (np.uint16, 1, "mono"),
    "rgb16": (np.uint16, 3, "rgb"),
    "bgr16": (np.uint16, 3, "bgr"),
    "rgba16": (np.uint16, 4, "rgba"),
    "bgra16": (np.uint16, 4, "bgra"),
}
# ROS names the colour of the first two pixels; OpenCV the second row's: they differ
_BAYER = {
    "bayer_rggb8": cv2.COLOR_BayerBG2RGB,
    "bayer_bggr8": cv2.COLOR_BayerRG2RGB,
    "bayer_gbrg8": cv2.COLOR_BayerGR2RGB,
    "bayer_grbg8": cv2.COLOR_BayerGB2RGB,
}
_YUV = {
    "yuv422": cv2.COLOR_YUV2RGB_UYVY,
    "uyvy": cv2.COLOR_YUV2RGB_UYVY,
    "yuv422_yuy2": cv2.COLOR_YUV2RGB_YUYV,
    "yuyv": cv2.COLOR_YUV2RGB_YUYV,
}
ENCODINGS = (*_PLAIN, *_BAYER, *_YUV)


def _pixels(msg: Any, dtype: type, channels: int) -> np.ndarray:
    """The message's data as ``(height, width, channels)`` of ``dtype``, rows unpadded."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h < 1 or w < 1:
        raise BadMessage(f"an image of {w}x{h} pixels: nothing to look at")
    if h * w > MAX_PIXELS:
        raise BadMessage(f"{w}x{h} pixels, over the limit of {MAX_PIXELS:,}")
    row = w * channels * np.dtype(dtype).itemsize
    data = np.asarray(msg.data, np.uint8).reshape(-1)
    if step < row or data.size < step * (h - 1) + row:
        raise BadMessage(
            f"{data.size} bytes do not hold {w}x{h} {msg.encoding} pixels "
            f"(step {step}, {row} bytes a row): a wrong size for its encoding"
        )
    if data.size < step * h:
        data = np.concatenate([data, np.zeros(step * h - data.size, np.uint8)])
    rows = data[: step * h].reshape(h, step)[:, :row]
    out = np.ascontiguousarray(rows).view(
        np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    )
    return out.astype(dtype, copy=False).reshape(h, w, channels)


def image_to_rgb(msg: Any) -> np.ndarray:
    """A ``sensor_msgs/Image`` as ``(height, width, 3) uint8`` RGB.

    Raises:
        BadMessage: an unknown encoding, a size its data does not hold, or too many pixels.
    """
    enc = str(msg.encoding)
    if enc in _PLAIN:
        dtype, channels, order = _PLAIN[enc]
        a = _pixels(msg, dtype, channels)
        if order == "bgr":
            a = a[..., ::-1]
        elif order == "bgra":
            a = a[..., [2, 1, 0, 3]]
        return to_rgb8(a)
    if enc in _BAYER:
        return np.asarray(cv2.cvtColor(_pixels(msg, np.uint8, 1)[..., 0], _BAYER[enc]))
    if enc in _YUV:
        if int(msg.width) % 2:
            raise BadMessage(f"{enc} needs an even width, got {msg.width}")
        return np.asarray(cv2.cvtColor(_pixels(msg, np.uint8, 2), _YUV[enc]))
    raise BadMessage(f"unknown image encoding {enc!r}; known: {', '.join(ENCODINGS)}")


def compressed_to_rgb(msg: Any) -> np.ndarray:
    """A ``sensor_msgs/CompressedImage`` (JPEG, PNG, ...) as ``(H, W, 3) uint8`` RGB.

    Raises:
        BadMessage: a depth map, or bytes that do not decode as an image.
    """
    fmt = str(msg.format)
    if "compresseddepth" in fmt.lower():
        raise BadMessage(f"format {fmt!r} is a compressed depth map, not a camera image")
    try:
        return decode_image(np.asarray(msg.data, np.uint8).tobytes(), "the message")
    except ImageReadError as exc:
        raise BadMessage(exc.reason) from None


def message_to_rgb(msgtype: str, msg: Any) -> np.ndarray:
    """Either image message, by its type name (``sensor_msgs/msg/Image`` or
    ``sensor_msgs/msg/CompressedImage``, ROS 1 names too)."""
    if msgtype.endswith("CompressedImage"):
        return compressed_to_rgb(msg)
    return image_to_rgb(msg)
