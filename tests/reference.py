"""Slow, obviously-correct float64 reference implementations for the tests."""

from __future__ import annotations

import colorsys

import numpy as np


def ref_hsv(image: np.ndarray) -> np.ndarray:
    h, w, _ = image.shape
    out = np.zeros((h, w, 3))
    for y in range(h):
        for x in range(w):
            r, g, b = (float(v) / 255.0 for v in image[y, x])
            out[y, x] = colorsys.rgb_to_hsv(r, g, b)
    return out


def ref_contrast_raw(image: np.ndarray, window: int = 17) -> np.ndarray:
    """Paper eq. 1-2 with a plain loop over windows; border by reflection (gfedcb|abcdefgh)."""
    h, w, _ = image.shape
    v = image.max(axis=2).astype(np.float64)
    lum = (0.02874 * v) ** 2.2
    r = window // 2

    def refl(i: int, n: int) -> int:
        if n == 1:
            return 0
        period = 2 * (n - 1)
        i = i % period
        return i if i < n else period - i

    out = np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            vals = [
                lum[refl(yy, h), refl(xx, w)]
                for yy in range(y - r, y + r + 1)
                for xx in range(x - r, x + r + 1)
            ]
            a = np.asarray(vals)
            mean = a.mean()
            std = np.sqrt(((a - mean) ** 2).sum() / (a.size - 1))
            out[y, x] = std / max(10.0, mean)
    return out


def ref_photometric(image: np.ndarray, window: int = 17) -> np.ndarray:
    rgb = image.astype(np.float64) / 255.0
    s = ref_hsv(image)[..., 1:2]
    c = np.clip(ref_contrast_raw(image, window), 0, 1)[..., None]
    prod = rgb * (1 - s) * (1 - c)
    lo, hi = prod.min(), prod.max()
    if hi - lo <= 1e-12:
        return np.zeros_like(prod)
    return (prod - lo) / (hi - lo)
