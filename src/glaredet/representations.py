"""The four image representations of the paper (docs/DESIGN.md, Representations).

Every function takes an ``(H, W, 3) uint8`` RGB image and returns ``(H, W, C) float32``
in ``[0, 1]``. Canonical names and order: ``rgb`` (C=3), ``hsv`` (C=3), ``contrast``
(C=1, the paper's I_C) and ``photometric`` (C=3, the paper's I_G).

Example:
    >>> import numpy as np
    >>> img = np.zeros((4, 5, 3), np.uint8)
    >>> compute(img, ["rgb", "contrast"]).shape
    (4, 5, 4)
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import cv2
import numpy as np

from glaredet.checks import check_rgb_image
from glaredet.errors import UnknownNameError

__all__ = [
    "CHANNELS",
    "NAMES",
    "canonical",
    "compute",
    "contrast",
    "contrast_raw",
    "hsv",
    "luminance",
    "photometric",
    "rgb",
    "saturation",
    "value_channel",
]

NAMES: tuple[str, ...] = ("rgb", "hsv", "contrast", "photometric")
CHANNELS: dict[str, int] = {"rgb": 3, "hsv": 3, "contrast": 1, "photometric": 3}
DEFAULT_WINDOW = 17

# L = (0.02874 * V) ** 2.2 for every uint8 V, in float64 (paper eq. 2).
_LUMINANCE_LUT = (0.02874 * np.arange(256, dtype=np.float64)) ** 2.2


def canonical(names: Iterable[str] | str) -> tuple[str, ...]:
    """Validate representation names and return them unique, in canonical order.

    ``names`` may be a list or a comma/plus separated string (``"rgb,photometric"``).

    >>> canonical("photometric+rgb")
    ('rgb', 'photometric')
    """
    if isinstance(names, str):
        names = [n for n in names.replace("+", ",").split(",")]
    wanted = {n.strip().lower() for n in names if n.strip()}
    for n in sorted(wanted):
        if n not in NAMES:
            raise UnknownNameError("representation", n, NAMES)
    if not wanted:
        raise UnknownNameError("representation", "", NAMES)
    return tuple(n for n in NAMES if n in wanted)


def rgb(image: np.ndarray) -> np.ndarray:
    """RGB / 255: ``(H, W, 3) uint8 -> (H, W, 3) float32`` in [0, 1]."""
    image = check_rgb_image(image)
    return image.astype(np.float32) * np.float32(1.0 / 255.0)


def hsv(image: np.ndarray) -> np.ndarray:
    """HSV with each channel in [0, 1]: ``(H, W, 3) uint8 -> (H, W, 3) float32``.

    Computed in floating point (no uint8 quantisation): H is the hue angle / 360
    (so in [0, 1)), S = (max - min) / max (0 where max = 0), V = max / 255.
    """
    image = check_rgb_image(image)
    unit = image.astype(np.float32) * np.float32(1.0 / 255.0)
    out: np.ndarray = np.asarray(cv2.cvtColor(unit, cv2.COLOR_RGB2HSV), dtype=np.float32)
    out[..., 0] *= np.float32(1.0 / 360.0)
    np.clip(out, 0.0, 1.0, out=out)
    out[out[..., 0] >= 1.0, 0] = 0.0  # 360 degrees is hue 0
    return out


def saturation(image: np.ndarray) -> np.ndarray:
    """S of :func:`hsv` alone: ``(H, W, 3) uint8 -> (H, W) float32`` in [0, 1],
    ``(max - min) / max`` over R, G, B (0 where max = 0), without the hue's work."""
    image = check_rgb_image(image)
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    hi = cv2.max(cv2.max(r, g), b).astype(np.float32)
    lo = cv2.min(cv2.min(r, g), b).astype(np.float32)
    spread = np.subtract(hi, lo, out=lo)
    return np.divide(spread, hi, out=np.zeros_like(hi), where=hi > 0)


def value_channel(image: np.ndarray) -> np.ndarray:
    """V = max(R, G, B): ``(H, W, 3) uint8 -> (H, W) uint8``."""
    image = check_rgb_image(image)
    # cv2.max is ~20x faster than image.max(axis=2)
    return np.asarray(cv2.max(cv2.max(image[..., 0], image[..., 1]), image[..., 2]))


def luminance(image: np.ndarray) -> np.ndarray:
    """Paper eq. 2: ``L = (0.02874 * V) ** 2.2``, V = max(R, G, B) in 0..255.

    ``(H, W, 3) uint8 -> (H, W) float64`` in [0, ~80.2].
    """
    return np.asarray(cv2.LUT(value_channel(image), _LUMINANCE_LUT))


def contrast_raw(image: np.ndarray, window: int = DEFAULT_WINDOW, stride: int = 1) -> np.ndarray:
    """Unclipped local contrast (paper eq. 1): ``(H, W, 3) uint8 -> (H, W) float64 >= 0``.

    ``I_C = std(L) / max(10, mean(L))`` over a ``window x window`` box centred on each pixel,
    std with the ``(N*M - 1)`` denominator, border by reflection (``gfedcb|abcdefgh``,
    OpenCV's BORDER_REFLECT_101, numpy's ``mode="reflect"``). Box sums of L and L**2 in
    float64 make it exact with O(1) work per pixel.

    ``stride=k > 1`` is the paper's speed-up: the window statistics are evaluated only on a
    grid every k pixels and bilinearly interpolated in between (an approximation, for
    comparison; its error is measured in tests/test_representations.py).
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be an odd integer >= 1, got {window}")
    if window == 1:
        raise ValueError("window must be >= 3: a 1x1 window has no standard deviation")
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    lum = luminance(image)
    n = window * window
    if stride == 1:
        s1 = cv2.boxFilter(
            lum, cv2.CV_64F, (window, window), normalize=False, borderType=cv2.BORDER_REFLECT_101
        )
        s2 = cv2.boxFilter(
            lum * lum,
            cv2.CV_64F,
            (window, window),
            normalize=False,
            borderType=cv2.BORDER_REFLECT_101,
        )
    else:
        s1, s2 = _strided_sums(lum, window, stride)
    sum1: np.ndarray = np.asarray(s1, dtype=np.float64)
    sum2: np.ndarray = np.asarray(s2, dtype=np.float64)
    mean = sum1 * (1.0 / n)
    sum1 *= mean  # now sum(L)**2 / n
    var = np.subtract(sum2, sum1, out=sum2)
    var *= 1.0 / (n - 1)
    np.maximum(var, 0.0, out=var)
    std = cv2.sqrt(var)
    np.maximum(mean, 10.0, out=mean)
    return np.divide(std, mean, out=std)


def _strided_sums(lum: np.ndarray, window: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Window sums of L and L**2 on a grid every ``stride`` pixels, interpolated to full size."""
    h, w = lum.shape
    r = window // 2
    padded = cv2.copyMakeBorder(lum, r, r, r, r, cv2.BORDER_REFLECT_101)
    ys = np.arange(0, h, stride)
    xs = np.arange(0, w, stride)
    if ys[-1] != h - 1:
        ys = np.append(ys, h - 1)
    if xs[-1] != w - 1:
        xs = np.append(xs, w - 1)
    out = []
    for arr in (padded, padded * padded):
        ii = cv2.integral(arr, sdepth=cv2.CV_64F)  # (h+2r+1, w+2r+1)
        y0, x0 = ys[:, None], xs[None, :]
        y1, x1 = y0 + window, x0 + window
        grid = ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0]
        out.append(_interp_grid(grid, ys, xs, h, w))
    return out[0], out[1]


def _interp_grid(grid: np.ndarray, ys: np.ndarray, xs: np.ndarray, h: int, w: int) -> np.ndarray:
    """Bilinear interpolation of values known at rows ``ys`` and columns ``xs``."""
    iy, ty = _interp_weights(ys, h)
    ix, tx = _interp_weights(xs, w)
    rows = grid[iy] * (1.0 - ty)[:, None] + grid[np.minimum(iy + 1, len(ys) - 1)] * ty[:, None]
    return rows[:, ix] * (1.0 - tx) + rows[:, np.minimum(ix + 1, len(xs) - 1)] * tx


def _interp_weights(knots: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """For each of 0..n-1: the knot index to its left and the fraction of the way to the next."""
    pos = np.arange(n)
    idx = np.clip(np.searchsorted(knots, pos, side="right") - 1, 0, len(knots) - 1)
    nxt = np.minimum(idx + 1, len(knots) - 1)
    span = (knots[nxt] - knots[idx]).astype(np.float64)
    t = np.where(span > 0, (pos - knots[idx]) / np.where(span > 0, span, 1.0), 0.0)
    return idx, t


def contrast(image: np.ndarray, window: int = DEFAULT_WINDOW, stride: int = 1) -> np.ndarray:
    """Contrast map I_C clipped to [0, 1]: ``(H, W, 3) uint8 -> (H, W, 1) float32``."""
    c = contrast_raw(image, window=window, stride=stride)
    return np.clip(c, 0.0, 1.0).astype(np.float32)[..., None]


def photometric(
    image: np.ndarray,
    window: int = DEFAULT_WINDOW,
    stride: int = 1,
    *,
    _contrast: np.ndarray | None = None,
    _rgb: np.ndarray | None = None,
) -> np.ndarray:
    """Photometric map I_G (paper eq. 3): ``(H, W, 3) uint8 -> (H, W, 3) float32`` in [0, 1].

    ``I_G = rescaled(RGB/255 * (1 - S) * (1 - clip(I_C, 0, 1)))`` per RGB channel, where
    ``rescaled`` is a min-max over the whole image (all three channels together) to [0, 1];
    a constant product gives 0 everywhere. S is :func:`saturation` (exact; :func:`hsv`'s
    S from OpenCV carries a 1e-7 guard in its denominator).
    """
    image = check_rgb_image(image)
    s = saturation(image)
    c = (contrast(image, window, stride) if _contrast is None else _contrast)[..., 0]
    weight = (1.0 - s) * (1.0 - c)  # (H, W), one multiply instead of three
    prod = (rgb(image) if _rgb is None else _rgb) * weight[..., None]
    lo, hi, _, _ = cv2.minMaxLoc(prod.reshape(prod.shape[0], -1))
    if hi - lo <= 1e-12:
        return np.zeros_like(prod, dtype=np.float32)
    prod -= np.float32(lo)
    prod *= np.float32(1.0 / (hi - lo))
    return np.clip(prod, 0.0, 1.0, out=prod)


_REGISTRY: dict[str, Callable[..., np.ndarray]] = {
    "rgb": rgb,
    "hsv": hsv,
    "contrast": contrast,
    "photometric": photometric,
}


def compute(
    image: np.ndarray,
    names: Iterable[str] | str,
    window: int = DEFAULT_WINDOW,
    stride: int = 1,
    channels_first: bool = False,
) -> np.ndarray:
    """Stack the named representations in canonical order.

    Args:
        image: ``(H, W, 3) uint8`` RGB.
        names: any non-empty subset of :data:`NAMES` (list or ``"a,b"`` string).
        window: contrast window side (odd, default 17).
        stride: contrast stride (1 = exact).
        channels_first: return ``(C, H, W)`` (the network's layout) instead.

    Returns:
        ``(H, W, C) float32`` in [0, 1], C the sum of :data:`CHANNELS` of the names
        (``(C, H, W)`` with ``channels_first``).

    Raises:
        UnknownNameError: a name is not one of :data:`NAMES` (the message lists them).
    """
    order = canonical(names)
    image = check_rgb_image(image)
    cache: dict[str, np.ndarray] = {}  # each map computed once, shared by photometric
    if "hsv" in order:
        cache["hsv"] = hsv(image)
    if "contrast" in order or "photometric" in order:
        cache["contrast"] = contrast(image, window, stride)
    if "rgb" in order:
        cache["rgb"] = rgb(image)
    if "photometric" in order:
        cache["photometric"] = photometric(
            image,
            window,
            stride,
            _contrast=cache["contrast"],
            _rgb=cache.get("rgb"),
        )
    if not channels_first:
        return np.ascontiguousarray(np.concatenate([cache[n] for n in order], axis=2))
    h, w = image.shape[:2]
    out = np.empty((sum(CHANNELS[n] for n in order), h, w), np.float32)
    c = 0
    for n in order:
        out[c : c + CHANNELS[n]] = cache[n].transpose(2, 0, 1)
        c += CHANNELS[n]
    return out
