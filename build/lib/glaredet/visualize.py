"""Pictures for people: the representation panel (paper Fig. 3) and glare overlays."""

from __future__ import annotations

import cv2
import numpy as np

from glaredet import representations as reps
from glaredet.checks import check_rgb_image

__all__ = ["overlay", "representation_images", "representation_panel"]


def _to_u8(a: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(a * 255.0), 0, 255).astype(np.uint8)


def representation_images(
    image: np.ndarray, window: int = reps.DEFAULT_WINDOW, stride: int = 1
) -> dict[str, np.ndarray]:
    """Each representation as a displayable uint8 image.

    Returns a dict name -> ``(H, W, 3)`` or ``(H, W)`` uint8: ``rgb`` and ``photometric``
    as RGB, ``hsv`` with H, S, V stored in the three channels, ``contrast`` as gray.
    """
    stack = reps.compute(image, reps.NAMES, window=window, stride=stride)
    return {
        "rgb": _to_u8(stack[..., 0:3]),
        "hsv": _to_u8(stack[..., 3:6]),
        "contrast": _to_u8(stack[..., 6]),
        "photometric": _to_u8(stack[..., 7:10]),
    }


def representation_panel(
    image: np.ndarray, window: int = reps.DEFAULT_WINDOW, tile_width: int = 360
) -> np.ndarray:
    """The paper's Fig. 3: RGB, H, S, V, I_C and I_G side by side in a 2 x 3 grid.

    ``(H, W, 3) uint8 -> (2*h + labels, 3*tile_width, 3) uint8`` RGB.
    """
    image = check_rgb_image(image)
    ims = representation_images(image, window=window)
    tiles = [
        ("RGB", ims["rgb"]),
        ("H (hue)", ims["hsv"][..., 0]),
        ("S (saturation)", ims["hsv"][..., 1]),
        ("V (value)", ims["hsv"][..., 2]),
        ("I_C (contrast)", ims["contrast"]),
        ("I_G (photometric)", ims["photometric"]),
    ]
    h, w = image.shape[:2]
    th = max(1, round(tile_width * h / w))
    label_h = 28
    out = np.full((2 * (th + label_h), 3 * tile_width, 3), 255, np.uint8)
    for i, (name, t) in enumerate(tiles):
        if t.ndim == 2:
            t = np.repeat(t[..., None], 3, axis=2)
        t = cv2.resize(t, (tile_width, th), interpolation=cv2.INTER_AREA)
        r, c = divmod(i, 3)
        y = r * (th + label_h)
        x = c * tile_width
        cv2.putText(
            out, name, (x + 6, y + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA
        )
        out[y + label_h : y + label_h + th, x : x + tile_width] = t
    return out


def overlay(
    image: np.ndarray,
    mask: np.ndarray,
    color: tuple[int, int, int] = (255, 0, 255),
    alpha: float = 0.45,
) -> np.ndarray:
    """The image with ``mask`` tinted and outlined: ``(H, W, 3) uint8 -> (H, W, 3) uint8``."""
    image = check_rgb_image(image)
    m = np.asarray(mask, bool)
    out = image.copy()
    if m.any():
        tint = np.asarray(color, np.float32)
        out[m] = np.clip((1 - alpha) * out[m] + alpha * tint, 0, 255).astype(np.uint8)
        contours, _ = cv2.findContours(
            m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        thick = max(1, round(max(image.shape[:2]) / 400))
        cv2.drawContours(out, contours, -1, color, thick)
    return out


def annotate_frame(
    frame: np.ndarray,
    mask: np.ndarray,
    has_glare: bool,
    text: str = "",
) -> np.ndarray:
    """A video frame with glare tinted and outlined and a status banner on top.

    ``(H, W, 3) uint8 RGB, (H, W) bool -> (H, W, 3) uint8 RGB``. The banner says ``GLARE``
    on red or ``clear`` on green, followed by ``text``.
    """
    out = overlay(frame, mask)
    h, _w = out.shape[:2]
    bh = max(1, min(h, round(h / 16) + 6))
    scale = max(0.3, bh / 40)
    color = (200, 30, 30) if has_glare else (30, 140, 60)
    out[:bh] = (0.35 * out[:bh] + 0.65 * np.asarray(color, np.float32)).astype(np.uint8)
    label = ("GLARE" if has_glare else "clear") + (f"  {text}" if text else "")
    if bh >= 10:
        cv2.putText(
            out,
            label,
            (4, bh - max(2, bh // 4)),
            cv2.FONT_HERSHEY_SIMPLEX,
            scale,
            (255, 255, 255),
            max(1, round(scale * 1.5)),
            cv2.LINE_AA,
        )
    return out
