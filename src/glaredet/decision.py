"""From glare probabilities to a decision (docs/DESIGN.md, Decision and Outputs).

The paper thresholds the network output with Otsu's method. Otsu always splits an image
in two, so on a glare-free frame it still "finds" glare. glaredet keeps Otsu and adds what
a sensor-check unit needs: a pixel is glare only if its probability is also at least
``p_min``; a connected region is kept only if at least ``min_saturated`` of its pixels are
washed out, since glare is light that saturates the sensor while a bright sky, a white
wall or snow mostly does not; and the frame has glare only if the glare area is at least
``min_area`` (a fraction of the image), otherwise the mask is emptied. "Washed out" is
``min(R, G, B) >= saturation_level`` by default (``saturation_channel="min"``: every
channel clipped, white; an orange sunset sky or a blue sky saturates one channel only) or
``max(R, G, B) >= saturation_level`` (``"max"``, the value channel V). The shipped models
read ``max`` at 254, a channel within a code value of full scale: a low sun in compressed
video is often clipped in one or two channels and white in none (most of a road camera's
sun frames that ``min`` at 245 misses), while the near-white but unclipped highlights of
an over-exposed clear frame stay below it (docs/RESULTS.md, The white-clipping rule). A
kept region may also have to stand out from its surroundings (``max_surround``): a light
source is far brighter than what lies around it, while a blown-out sky, snow field or
white wall of an over-exposed frame is surrounded by more of the same.

The floor that keeps false regions out also cuts the found ones short. ``grow_to`` (off at
1.0) grows each kept region into the connected pixels whose probability reaches that lower
level: the mask then covers more of the glare (recall) at some cost in precision, while
whether a frame has glare, and which regions are found, is decided before the growth —
growing adds no region and flags no frame.

Every step runs at the network's scale, on the map as the network gives it; only the
final mask is brought to the frame (:func:`to_output_size`), and the regions scaled
(:func:`scale_regions`): the decision costs the same for any frame size.

Both checks assume that the camera clips at 255. One that clips lower — limited-range
video (white at 235), highlights tinted by white balance, a scaled output — has no pixel
that counts as washed out, so nothing would ever be reported; ``white_level`` says where
it clips, and :func:`rescale_white` maps that level to 255 before the checks. (It is not
guessed from the frame: a flat white cloud or car looks just like a clipped plateau.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property, lru_cache
from typing import Any

import cv2
import numpy as np

from glaredet.checks import Field, check_fields
from glaredet.framescore import FrameScore, frame_features

__all__ = [
    "FRAME_RULES",
    "P_MIN_GRID",
    "DecisionConfig",
    "GlareResult",
    "Region",
    "cut",
    "decide",
    "ensemble_decision",
    "feature_mask",
    "grow_regions",
    "otsu_threshold",
    "regions",
    "rescale_white",
    "saturated_regions",
    "scale_regions",
    "standout_regions",
    "to_output_size",
    "upsample",
    "washed_out_map",
    "with_frame_rule",
]

# The probability floors ``p_min`` that a training tunes on its validation images
# (glaredet.training.tune_decision) and that a cross-validation chooses among.
P_MIN_GRID = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)


# the type and range of every field of a decision (one read from a file holds anything)
_DECISION_RULES = {
    "method": Field("str"),
    "p_min": Field("number", 0, 1),
    "min_area": Field("number", 0, 1),
    "saturation_level": Field("int", 0, 255),
    "min_saturated": Field("number", 0, 1),
    "saturation_channel": Field("str"),
    "max_surround": Field("int", 0, 256),
    "white_level": Field("int", 128, 255, note="the level the camera clips at"),
    "grow_to": Field("number", 0, 1),
    "score_checks": Field("bool"),
}


@dataclass(frozen=True)
class DecisionConfig:
    """Decision parameters.

    Attributes:
        method: ``"otsu+floor"`` (the project's rule), ``"otsu"`` (the paper's: plain Otsu,
            no floor, no minimum area) or ``"fixed"`` (``probability >= p_min``).
        p_min: probability floor in [0, 1].
        min_area: minimum glare fraction of the image for ``has_glare``; below it the mask
            is emptied.
        saturation_level: level (0..255) from which a pixel counts as washed out.
        min_saturated: share of a region's pixels that must be washed out for the region to
            be kept (``otsu+floor`` only, and only when the image is given; 0 disables).
        saturation_channel: ``"min"`` (all of R, G, B at or above the level: white) or
            ``"max"`` (any of them: V = max(R, G, B)).
        max_surround: a kept region must also stand out from its surroundings: the median
            of min(R, G, B) over a ring ``SURROUND_RING`` px outside it (network scale)
            must be below this level (0..256; 256 disables). Glare is a light source, far
            brighter than what lies around it; a blown-out sky, snow field or wall is
            surrounded by more clipped white (``otsu+floor`` only, and only with the
            image).
        white_level: the level the camera clips at (128..255; 235 for limited-range video):
            the checks read the image rescaled so that it becomes 255.
        grow_to: probability level in [0, 1] that the kept regions are grown to (the
            connected pixels reaching it, 8-connected, at network scale); at or above
            the applied threshold nothing grows (the default 1.0: off). ``has_glare`` and
            the regions found are decided before the growth.
        frame_score: a learned frame score (:mod:`glaredet.framescore`): where set, the
            frame has glare when its score reaches the score's threshold, and the
            hand-set checks above (white clipping, surround, minimum area) are not applied.
        score_checks: with a frame score, apply the hand-set checks as well: the frame has
            glare when the score reaches its threshold *and* the checked mask still
            covers ``min_area`` (what the checks add on top of the score,
            ``glaredet eval --score-checks``). No effect without a frame score. A
            stream smooths the score and the checked fraction together
            (:mod:`glaredet.smoothing`).
    """

    method: str = "otsu+floor"
    p_min: float = 0.5
    min_area: float = 0.01
    saturation_level: int = 245
    min_saturated: float = 0.005
    saturation_channel: str = "min"
    max_surround: int = 256
    white_level: int = 255
    grow_to: float = 1.0
    frame_score: FrameScore | None = None
    score_checks: bool = False

    def __post_init__(self) -> None:
        check_fields(self, _DECISION_RULES)
        if self.frame_score is not None and not isinstance(self.frame_score, FrameScore):
            raise ValueError(f"frame_score must be a FrameScore, got {self.frame_score!r}")
        if self.method not in ("otsu+floor", "otsu", "fixed"):
            raise ValueError(
                f"unknown decision method {self.method!r}; valid: otsu+floor, otsu, fixed"
            )
        if self.saturation_channel not in ("min", "max"):
            raise ValueError(
                f"saturation_channel must be 'min' or 'max', got {self.saturation_channel!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; ``frame_score`` and ``score_checks`` appear only when set (older
        readers never see them)."""
        d = asdict(self)
        d.pop("frame_score")
        if not self.score_checks:
            d.pop("score_checks")
        if self.frame_score is not None:
            d["frame_score"] = self.frame_score.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DecisionConfig:
        """From a stored config; one written before ``saturation_channel`` existed meant V."""
        kw = dict(d)
        if "saturation_channel" not in kw:
            kw.update(saturation_channel="max", saturation_level=kw.get("saturation_level", 250))
        if kw.get("frame_score") is not None:
            kw["frame_score"] = FrameScore.from_dict(kw["frame_score"])
        return cls(**kw)


def otsu_threshold(prob: np.ndarray, bins: int = 256) -> float:
    """Otsu's threshold of values in [0, 1]: ``(H, W) float -> float`` in [0, 1].

    Maximises the between-class variance over a ``bins``-bin histogram; pixels strictly
    above the returned value form the upper class. A constant map returns its value.
    """
    p = np.asarray(prob).ravel()
    if p.size == 0:
        return 0.5
    hist = _histogram01(p, bins)
    edges = np.linspace(0.0, 1.0, bins + 1)
    w0 = np.cumsum(hist).astype(np.float64)
    w1 = w0[-1] - w0
    centers = (edges[:-1] + edges[1:]) / 2
    s0 = np.cumsum(hist * centers)
    m0 = np.divide(s0, w0, out=np.zeros_like(s0), where=w0 > 0)
    m1 = np.divide(s0[-1] - s0, w1, out=np.zeros_like(s0), where=w1 > 0)
    between = w0 * w1 * (m0 - m1) ** 2
    if not np.any(between > 0):
        return float(p.max())
    return float(edges[int(np.argmax(between)) + 1])


def _histogram01(p: np.ndarray, bins: int) -> np.ndarray:
    """``np.histogram(np.clip(p, 0, 1), bins, range=(0, 1))[0]``, several times faster.

    Bin ``k`` holds ``k / bins <= v < (k + 1) / bins`` (the last bin also holds 1.0).
    For a power-of-two ``bins`` the product ``v * bins`` is exact in floating point, so
    its integer part is the bin numpy's histogram gives; other counts take numpy's path.
    """

    def numpy_path() -> np.ndarray:
        return np.histogram(np.clip(p.astype(np.float64), 0, 1), bins=bins, range=(0.0, 1.0))[0]

    if bins & (bins - 1) or not np.issubdtype(p.dtype, np.floating):
        return numpy_path()
    scaled = p * p.dtype.type(bins)
    np.clip(scaled, 0, bins - 1, out=scaled)
    if np.isnan(scaled).any():  # numpy's histogram leaves NaN out
        return numpy_path()
    return np.bincount(scaled.astype(np.intp), minlength=bins)


@dataclass(frozen=True)
class Region:
    """One connected glare region. ``bbox`` is ``(x, y, width, height)`` in pixels."""

    bbox: tuple[int, int, int, int]
    area: int
    centroid: tuple[float, float]

    def to_dict(self) -> dict[str, Any]:
        return {"bbox": list(self.bbox), "area": self.area, "centroid": list(self.centroid)}


def regions(mask: np.ndarray) -> list[Region]:
    """Connected regions (8-connectivity) of a ``(H, W) bool`` mask, largest first.

    Labelling runs on the mask's bounding box only (glare is usually a small part of a
    frame), then boxes and centroids are shifted back to image coordinates.
    """
    m = np.asarray(mask, np.uint8)
    if not m.any():
        return []
    x0, y0, bw, bh = cv2.boundingRect(m)
    crop = np.ascontiguousarray(m[y0 : y0 + bh, x0 : x0 + bw])
    n, _, stats, cents = cv2.connectedComponentsWithStats(
        crop, connectivity=8, ltype=_label_type(crop.shape)
    )
    out = [
        Region(
            bbox=(int(s[0]) + x0, int(s[1]) + y0, int(s[2]), int(s[3])),
            area=int(s[4]),
            centroid=(round(float(c[0]) + x0, 2), round(float(c[1]) + y0, 2)),
        )
        for s, c in zip(stats[1:n], cents[1:n], strict=True)
    ]
    return sorted(out, key=lambda r: -r.area)


def feature_mask(mask: np.ndarray, margin: int = 8) -> np.ndarray:
    """255 where a feature detector may look, 0 on glare plus ``margin`` px (docs/DESIGN.md,
    Outputs).

    ``(H, W) bool -> (H, W) uint8``, usable as the ``mask`` argument of OpenCV detectors
    (``cv2.ORB_create().detect(gray, feature_mask(m))``).
    """
    m = np.asarray(mask, np.uint8)
    if margin < 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    if margin > 0 and m.any():
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
        m = np.asarray(cv2.dilate(m, k), np.uint8)
    return np.where(m > 0, 0, 255).astype(np.uint8)


@dataclass
class GlareResult:
    """What :meth:`glaredet.GlareDetector.detect` returns for one image.

    Attributes:
        mask: ``(H, W) bool``, glare pixels at the input's size.
        network_probability: ``(h, w) float32`` in [0, 1], the network's map at its own
            scale, on which everything was decided.
        has_glare: whether the frame has glare (area >= the decision's ``min_area``).
        glare_fraction: fraction of pixels in ``mask``.
        threshold: the probability threshold applied (Otsu, floored by ``p_min``).
        otsu_threshold: Otsu's threshold on this image's probabilities alone.
        regions: connected glare regions, largest first.
        found_fraction: fraction of pixels found before the regions were grown
            (``DecisionConfig.grow_to``); ``has_glare`` and a stream's status read it.
            None: the same as ``glare_fraction`` (nothing grown).
        score: the learned frame score in [0, 1] (``DecisionConfig.frame_score``), which
            then decides ``has_glare`` and a stream's status; None for a model without one.

    ``probability`` is the map at the input's size, ``(H, W) float32`` in [0, 1]
    (bilinear), made when first read: a frame without glare never needs it.
    """

    mask: np.ndarray
    network_probability: np.ndarray
    has_glare: bool
    glare_fraction: float
    threshold: float
    otsu_threshold: float
    regions: list[Region] = field(default_factory=list)
    found_fraction: float | None = None
    score: float | None = None

    @cached_property
    def probability(self) -> np.ndarray:
        """``(H, W) float32`` in [0, 1]: the glare probability per pixel of the input."""
        h, w = self.mask.shape
        small = self.network_probability
        return small if small.shape == (h, w) else upsample(small, (w, h))

    def feature_mask(self, margin: int = 8) -> np.ndarray:
        """255 where features may be extracted, 0 on glare and ``margin`` px around it."""
        return feature_mask(self.mask, margin)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays): docs/DESIGN.md, Outputs stats."""
        h, w = self.mask.shape
        return {
            "width": int(w),
            "height": int(h),
            "has_glare": bool(self.has_glare),
            "glare_fraction": round(float(self.glare_fraction), 6),
            "threshold": round(float(self.threshold), 6),
            **({} if self.score is None else {"score": round(float(self.score), 6)}),
            "regions": [r.to_dict() for r in self.regions],
        }


def ensemble_decision(decisions: Sequence[DecisionConfig]) -> DecisionConfig:
    """The decision of an ensemble of models: the first member's, with ``p_min`` the mean
    of the members' (rounded to 0.01, the step the floor is tuned on). Used both when an
    ensemble is scored out of fold and when it is built, so the two agree."""
    if not decisions:
        raise ValueError("an ensemble needs at least one member")
    p_min = round(float(np.mean([d.p_min for d in decisions])), 2)
    return replace(decisions[0], p_min=p_min)


def threshold_for(prob: np.ndarray, config: DecisionConfig) -> tuple[float, float]:
    """(threshold applied, Otsu threshold) for a probability map under ``config``."""
    t_otsu = otsu_threshold(prob)
    if config.method == "otsu":
        return t_otsu, t_otsu
    if config.method == "fixed":
        return config.p_min, t_otsu
    return max(t_otsu, config.p_min), t_otsu


def upsample(prob: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``prob (h, w)`` resized bilinearly to ``size`` = ``(W, H)`` and clipped to [0, 1]:
    the result's probabilities, cut again by :func:`decide` for the output's edges.
    ``-> (H, W) float32``. (Bilinear weights cannot overshoot, so the output is clipped
    only where the input leaves [0, 1].)"""
    small = np.asarray(prob, np.float32)
    p = np.asarray(cv2.resize(small, tuple(size), interpolation=cv2.INTER_LINEAR), np.float32)
    if small.size and (small.min() < 0.0 or small.max() > 1.0):
        np.clip(p, 0.0, 1.0, out=p)
    return p


def cut(prob: np.ndarray, t: float, t_otsu: float, method: str) -> np.ndarray:
    """``prob (H, W) float32 -> (H, W) bool``: the pixels that the thresholds of
    :func:`threshold_for` keep under ``method`` (above Otsu's for ``otsu``; at or above
    ``t`` otherwise, and for ``otsu+floor`` also above Otsu's)."""
    mask = prob > t if method == "otsu" else prob >= t
    if method == "otsu+floor" and t <= t_otsu:  # t > t_otsu: prob >= t implies prob > t_otsu
        mask &= prob > t_otsu
    return np.asarray(mask, bool)


def grow_regions(mask: np.ndarray, prob: np.ndarray, level: float) -> np.ndarray:
    """``mask (H, W) bool``, ``prob (H, W) float32`` -> ``(H, W) bool``: the connected
    regions (8-connected) of ``prob >= level`` that hold a pixel of ``mask``, with ``mask``
    itself. A region of ``prob >= level`` that ``mask`` does not touch stays out. Only the
    bounding box of ``prob >= level`` is labelled (4 bytes per pixel of it, not of the
    frame)."""
    low = np.asarray(prob >= level, np.uint8)
    low[mask] = 1
    out = np.zeros(mask.shape, bool)
    box = _bbox(low)
    if box is None:
        return out
    (y0, y1), (x0, x1) = box  # label only the box that holds every candidate pixel
    n, labels = cv2.connectedComponents(low[y0:y1, x0:x1], connectivity=8)
    keep = np.zeros(n, bool)
    keep[labels[mask[y0:y1, x0:x1]]] = True  # (repeated labels are fine: no np.unique sort)
    keep[0] = False  # the background label
    out[y0:y1, x0:x1] = keep[labels]
    return out


def _bbox(a: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """``((y0, y1), (x0, x1))``, end exclusive, of the nonzero pixels of ``a`` (None if
    there are none)."""
    rows = np.flatnonzero(a.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(a[rows[0] : rows[-1] + 1].any(axis=0))
    return (int(rows[0]), int(rows[-1]) + 1), (int(cols[0]), int(cols[-1]) + 1)


def washed_out_map(image: np.ndarray, channel: str = "min") -> np.ndarray:
    """``(h, w, 3) uint8 -> (h, w) uint8``: min or max over R, G, B (see DecisionConfig)."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    # cv2.min / cv2.max are ~20x faster than image.min(axis=2) on uint8
    if channel == "min":
        return np.asarray(cv2.min(cv2.min(r, g), b))
    return np.asarray(cv2.max(cv2.max(r, g), b))


def rescale_white(image: np.ndarray, level: int) -> np.ndarray:
    """``image (h, w, 3) uint8`` scaled so that ``level`` (the camera's clipping level)
    becomes 255, brighter values clipped: ``-> (h, w, 3) uint8``; ``image`` itself for 255.

    >>> rescale_white(np.array([[[235, 117, 0]]], np.uint8), 235).tolist()
    [[[255, 127, 0]]]
    """
    if level >= 255:
        return image
    lut = np.clip(np.rint(np.arange(256) * 255.0 / level), 0, 255).astype(np.uint8)
    return np.asarray(cv2.LUT(image, lut))


# (inner, outer) distance in px at network scale of the ring a region's surround is read on
SURROUND_RING = (2, 6)


def _components(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(labels (h, w) uint16 or int32, stats (n, 5))`` of the 8-connected regions of
    ``mask`` (label 0: the background)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        mask.astype(np.uint8), connectivity=8, ltype=_label_type(mask.shape)
    )
    return labels, stats[:n]


def _label_type(shape: tuple[int, ...]) -> int:
    """The labels' type for cv2's labelling of a mask of ``shape`` ``(h, w)``: 16-bit
    where every label fits (an 8-connected region holds every pixel of a 2x2 block it
    touches, so there are at most one per block, and the background), else 32-bit.
    cv2 computes the regions' statistics about 3x faster with 16-bit labels."""
    h, w = shape[:2]
    return cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 2**16 - 1 else cv2.CV_32S


def _saturated_keep(
    labels: np.ndarray, n: int, value: np.ndarray, level: int, share: float
) -> np.ndarray:
    """``(n,) bool``: the labels in which at least ``share`` of the pixels have ``value >=
    level`` (never the background)."""
    area = np.bincount(labels.ravel(), minlength=n)
    sat = np.bincount(labels[value >= level], minlength=n)
    keep = sat >= share * area
    keep[0] = False
    return keep


def _standout_keep(
    labels: np.ndarray, stats: np.ndarray, white: np.ndarray, max_surround: int, keep: np.ndarray
) -> np.ndarray:
    """``keep (n,) bool`` less the labels whose surround (``SURROUND_RING``) has a median
    ``white`` of ``max_surround`` or more. Each ring is drawn in its region's box grown by
    the ring's outer radius, not over the whole map."""
    outer_r = SURROUND_RING[1]
    inner, outer = (np.ones((2 * r + 1, 2 * r + 1), np.uint8) for r in SURROUND_RING)
    h, w = labels.shape
    out = keep.copy()
    for i in np.flatnonzero(keep):
        x, y, bw, bh = (int(v) for v in stats[i, :4])
        y0, y1 = max(0, y - outer_r), min(h, y + bh + outer_r)
        x0, x1 = max(0, x - outer_r), min(w, x + bw + outer_r)
        region = (labels[y0:y1, x0:x1] == i).astype(np.uint8)
        ring = (cv2.dilate(region, outer) > 0) & ~(cv2.dilate(region, inner) > 0)
        out[i] = not ring.any() or float(np.median(white[y0:y1, x0:x1][ring])) < max_surround
    return out


def standout_regions(mask: np.ndarray, white: np.ndarray, max_surround: int) -> np.ndarray:
    """Keep the connected regions of ``mask`` whose surround — the pixels between
    ``SURROUND_RING`` px outside the region — has a median ``white`` below ``max_surround``
    (a region with no surround inside the image is kept):
    ``(h, w) bool, (h, w) uint8 min(R, G, B) -> (h, w) bool``."""
    if max_surround >= 256:
        return mask
    labels, stats = _components(mask)
    keep = np.ones(len(stats), bool)
    keep[0] = False
    return np.asarray(_standout_keep(labels, stats, white, max_surround, keep)[labels])


def saturated_regions(mask: np.ndarray, value: np.ndarray, level: int, share: float) -> np.ndarray:
    """Keep the connected regions of ``mask`` in which at least ``share`` of the pixels have
    ``value >= level``: ``(h, w) bool, (h, w) uint8 -> (h, w) bool``."""
    labels, stats = _components(mask)
    if len(stats) <= 1:
        return mask
    return np.asarray(_saturated_keep(labels, len(stats), value, level, share)[labels])


def decide(
    prob: np.ndarray,
    config: DecisionConfig | None = None,
    out_size: tuple[int, int] | None = None,
    with_regions: bool = True,
    image: np.ndarray | None = None,
) -> GlareResult:
    """Turn a probability map into a :class:`GlareResult`.

    Everything is decided at the map's own (network) scale: the threshold, the
    white-clipping checks, the minimum area, the growth, the frame score and the regions.
    Only the final mask is brought to ``out_size`` (:func:`to_output_size`), and the
    regions' boxes, areas and centroids are scaled to it.

    Args:
        prob: ``(h, w) float32`` in [0, 1] (at network resolution).
        config: the decision rule; default :class:`DecisionConfig`.
        out_size: ``(width, height)`` of the result's mask and probabilities (None: the
            map's own size).
        with_regions: compute connected regions (skip for speed in evaluation loops).
        image: ``(h, w, 3) uint8`` RGB image at network resolution, for the washed-out
            checks of ``otsu+floor`` and the frame score (skipped when None).
    """
    config = config or DecisionConfig()
    p = np.asarray(prob, np.float32)
    t, t_otsu = threshold_for(p, config)
    score = None
    if config.frame_score is not None:
        seen = rescale_white(image, config.white_level) if image is not None else None
        score = config.frame_score.score(frame_features(p, seen))
        has = score >= config.frame_score.threshold
        mask = cut(p, t, t_otsu, config.method) if has else np.zeros(p.shape, bool)
        if has and config.score_checks:
            mask, has = _checked_area(_checked(mask, config, image), config)
    else:
        mask, has = _checked_area(_checked(cut(p, t, t_otsu, config.method), config, image), config)
    return _result(mask, p, bool(has), (t, t_otsu), config, out_size, with_regions, score)


FRAME_RULES = ("model", "checks", "score+checks")


def with_frame_rule(config: DecisionConfig, rule: str) -> DecisionConfig:
    """``config`` deciding each frame by ``rule``: ``"model"`` as it is; ``"checks"`` by
    the hand-set checks, its learned frame score set aside (as a model without one);
    ``"score+checks"`` by the score and the checks together (:attr:`DecisionConfig.
    score_checks`). Raises ValueError for another rule, or ``"score+checks"`` without a
    frame score."""
    if rule not in FRAME_RULES:
        raise ValueError(f"unknown frame rule {rule!r}; valid: {', '.join(FRAME_RULES)}")
    if rule == "checks":
        return replace(config, frame_score=None, score_checks=False)
    if rule == "score+checks":
        if config.frame_score is None:
            raise ValueError(
                "this model has no learned frame score to decide with the checks (train "
                "with frame_score, or decide by the checks alone)"
            )
        return replace(config, score_checks=True)
    return config


def _checked_area(mask: np.ndarray, config: DecisionConfig) -> tuple[np.ndarray, bool]:
    """``(mask, has_glare)`` under the minimum area: ``has_glare`` when the mask covers
    ``min_area`` of the map (any pixel for ``otsu``); otherwise the mask is emptied (not
    for ``otsu``, whose mask has no minimum)."""
    fraction = np.count_nonzero(mask) / mask.size if mask.size else 0.0
    has = fraction > 0 if config.method == "otsu" else fraction >= max(config.min_area, 1e-12)
    if not has and config.method != "otsu":
        mask[:] = False
    return mask, bool(has)


def _checked(mask: np.ndarray, config: DecisionConfig, image: np.ndarray | None) -> np.ndarray:
    """``mask (h, w) bool`` without the regions that the white-clipping checks of
    ``otsu+floor`` remove (``image (h, w, 3) uint8``: the frame at the map's scale)."""
    checks = config.min_saturated > 0 or config.max_surround < 256
    if config.method != "otsu+floor" or image is None or not checks or not mask.any():
        return mask
    image = rescale_white(image, config.white_level)
    labels, stats = _components(mask)  # labelled once for both checks
    keep = np.ones(len(stats), bool)
    keep[0] = False
    white = washed_out_map(image, "min")
    if config.min_saturated > 0:
        value = white if config.saturation_channel == "min" else washed_out_map(image, "max")
        level, share = config.saturation_level, config.min_saturated
        keep &= _saturated_keep(labels, len(stats), value, level, share)
    if config.max_surround < 256:
        keep = _standout_keep(labels, stats, white, config.max_surround, keep)
    return np.asarray(keep[labels])


def _result(
    mask: np.ndarray,
    p: np.ndarray,
    has: bool,
    thresholds: tuple[float, float],
    config: DecisionConfig,
    out_size: tuple[int, int] | None,
    with_regions: bool,
    score: float | None,
) -> GlareResult:
    """The :class:`GlareResult` of a ``mask`` decided on ``p`` (both ``(h, w)``, network
    scale): a frame with glare has its regions grown to ``grow_to`` first (below the
    threshold), then the mask and the map are brought to ``out_size``."""
    t, t_otsu = thresholds
    found = None
    level: float | None = None  # the level the output mask is cut at (None: the thresholds)
    if has and config.grow_to < t:
        found = np.count_nonzero(mask) / mask.size
        mask = grow_regions(mask, p, config.grow_to)
        level = config.grow_to
    size = (p.shape[1], p.shape[0]) if out_size is None else (int(out_size[0]), int(out_size[1]))
    found_regions = regions(mask) if with_regions else []
    prob_out = None
    if size != (p.shape[1], p.shape[0]):
        found_regions = scale_regions(found_regions, (p.shape[1], p.shape[0]), size)
        if mask.any():
            prob_out = upsample(p, size)
            if level is not None:
                cut_out = prob_out >= level
            else:
                cut_out = cut(prob_out, t, t_otsu, config.method)
                level = t_otsu if config.method == "otsu" else max(t, t_otsu)
                level = t if config.method == "fixed" else level
            mask = to_output_size(mask, cut_out, p >= level - ROUNDING)
        else:  # nothing to bring to the frame: no map resized
            mask = np.zeros((size[1], size[0]), bool)
    fraction = np.count_nonzero(mask) / mask.size if mask.size else 0.0
    result = GlareResult(
        mask=mask,
        network_probability=p,
        has_glare=has,
        glare_fraction=fraction,
        threshold=float(t),
        otsu_threshold=float(t_otsu),
        regions=found_regions,
        found_fraction=found,
        score=score,
    )
    if prob_out is not None:
        result.__dict__["probability"] = prob_out  # the cached property, already made
    return result


# How far a bilinear value may pass the largest of the values it interpolates, float32
# rounding (a few units in the last place at 1.0)
ROUNDING = 1e-6


def to_output_size(
    mask: np.ndarray, cut_out: np.ndarray, candidates: np.ndarray | None = None
) -> np.ndarray:
    """The mask decided at network scale, ``mask (h, w) bool``, at the output's size:
    ``-> (H, W) bool`` where ``cut_out (H, W) bool`` is the map resized bilinearly to
    the output (:func:`upsample`) and cut at the decision's level.

    An output pixel is glare where that map reaches the level within one network pixel
    of the mask: the smooth edges of a cut of the resized map, and nothing the decision
    left out. (Where the bilinear map reaches a level, one of the four network pixels it
    interpolates does, and the nearest network pixel is one of them; so the mask dilated
    by one pixel covers every such edge.) ``cut_out`` is reused for the result.

    ``candidates (h, w) bool``, where known: every network pixel at or above the cut's
    level less :data:`ROUNDING` (a value of ``cut_out`` can reach the level only where one
    of the pixels it interpolates is a candidate). Only the candidates that ``mask``
    left out (regions the checks removed, or not grown into) can bring glare into
    ``cut_out`` that the mask does not hold, and only within one network pixel of them:
    where there are none, ``cut_out`` is the result as it is; elsewhere only the output
    rows around them are checked. The result is the same as without them.
    """
    big_h, big_w = cut_out.shape
    dropped = None if candidates is None else candidates & ~mask
    if dropped is not None and not dropped.any():
        return cut_out
    near = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8))  # 0 / 1
    y0, y1 = (0, big_h) if dropped is None else _rows_near(dropped, big_h)
    if y1 <= y0:  # a smaller output: no output row reads a row near the dropped pixels
        return cut_out
    rows = near[_nearest_index(mask.shape[0], big_h)[y0:y1]]  # (y1 - y0, w): those it reads
    inside = cv2.resize(rows, (big_w, y1 - y0), interpolation=cv2.INTER_NEAREST_EXACT)
    band = cut_out[y0:y1]
    np.logical_and(band, inside, out=band)  # no temporary at the output size
    return cut_out


def _rows_near(dropped: np.ndarray, big_h: int) -> tuple[int, int]:
    """``(y0, y1)``: the output rows, of ``big_h``, whose nearest network row lies within
    one row of a pixel of ``dropped (h, w) bool`` (``cv2.INTER_NEAREST_EXACT``)."""
    box = _bbox(dropped)
    assert box is not None, "the rows near nothing: no dropped pixel"
    (lo, hi), _ = box  # hi: the last row + 1
    src = _nearest_index(dropped.shape[0], big_h)
    y0 = int(np.searchsorted(src, max(lo - 1, 0), "left"))
    return y0, int(np.searchsorted(src, min(hi, dropped.shape[0] - 1), "right"))


@lru_cache(maxsize=64)
def _nearest_index(n: int, big: int) -> np.ndarray:
    """``(big,) intp``: the index among ``n`` that each of ``big`` output positions reads
    under ``cv2.INTER_NEAREST_EXACT`` (asked of cv2 itself, so that both paths agree)."""
    row = np.arange(n, dtype=np.float32)[None, :]
    got = cv2.resize(row, (big, 1), interpolation=cv2.INTER_NEAREST_EXACT)[0]
    idx = got.astype(np.intp)
    idx.setflags(write=False)
    return idx


def scale_regions(
    found: list[Region], size: tuple[int, int], out_size: tuple[int, int]
) -> list[Region]:
    """Regions found on a ``size`` = ``(w, h)`` mask in the coordinates of ``out_size`` =
    ``(W, H)``: boxes cover the network pixels they scale to (clipped to the frame), areas
    scale by ``(W * H) / (w * h)``, centroids map pixel centre to pixel centre."""
    sx, sy = out_size[0] / size[0], out_size[1] / size[1]
    out = []
    for r in found:
        x, y, bw, bh = r.bbox
        x0, y0 = int(np.floor(x * sx)), int(np.floor(y * sy))
        x1 = min(out_size[0], int(np.ceil((x + bw) * sx)))
        y1 = min(out_size[1], int(np.ceil((y + bh) * sy)))
        cx, cy = r.centroid
        out.append(
            Region(
                bbox=(x0, y0, max(1, x1 - x0), max(1, y1 - y0)),
                area=max(1, round(r.area * sx * sy)),
                centroid=(round((cx + 0.5) * sx - 0.5, 2), round((cy + 0.5) * sy - 0.5, 2)),
            )
        )
    return out
