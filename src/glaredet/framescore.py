"""A learned frame score: the probability that a frame has glare, from its glare map.

The hand-set checks of :mod:`glaredet.decision` (a white-clipping share, a surround
level, a minimum area) were chosen on crops of one dataset; a low sun in compressed video
fails them while the network finds it. A :class:`FrameScore` instead reads a few
statistics of the network's probability map and of the frame at network scale
(:func:`frame_features`) and combines them by logistic regression, fitted on validation
frames of every source, glare and glare-free alike (:func:`fit_frame_score`):

==================  ==============================================================
``peak``            the highest probability
``top``             the mean of the top 0.5% of probabilities (at least one pixel)
``area50``          sqrt of the share of pixels with probability >= 0.5
``area90``          sqrt of the share of pixels with probability >= 0.9
``found_white``     the mean min(R, G, B) / 255 over the pixels >= 0.5 (0 if none)
``contrast``        the standard deviation of the luma / 128, clipped to 1 (veiling
                    glare washes contrast out)
``white_frame``     sqrt of the share of pixels with min(R, G, B) >= 245
==================  ==============================================================

``score = sigmoid(w . features + b)`` in [0, 1]; the frame has glare when ``score >=
threshold``, the threshold chosen on the same frames to maximise recall minus the
false-alarm rate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["FEATURES", "FrameScore", "fit_frame_score", "frame_features"]

FEATURES = ("peak", "top", "area50", "area90", "found_white", "contrast", "white_frame")

# min(R, G, B) from which a pixel of the frame counts as clipped white (white_frame)
WHITE = 245


def frame_features(prob: np.ndarray, image: np.ndarray | None = None) -> np.ndarray:
    """The :data:`FEATURES` of one frame: ``prob (h, w) float32`` in [0, 1] and ``image
    (h, w, 3) uint8`` RGB, both at network scale (None: the image's features are 0).
    ``-> (7,) float64``, each in [0, 1]; an empty map gives zeros."""
    p = np.asarray(prob, np.float32).ravel()
    out = np.zeros(len(FEATURES), np.float64)
    if p.size == 0:
        return out
    k = max(1, math.ceil(0.005 * p.size))
    found = p >= 0.5
    out[0] = float(p.max())
    out[1] = float(np.partition(p, p.size - k)[p.size - k :].mean())
    out[2] = math.sqrt(float(found.mean()))
    out[3] = math.sqrt(float((p >= 0.9).mean()))
    if image is not None and image.size:
        rgb = np.asarray(image, np.uint8).reshape(-1, 3)
        low = rgb.min(axis=1)
        if low.size == found.size and found.any():
            out[4] = float(low[found].mean()) / 255.0
        luma = rgb @ np.array([0.299, 0.587, 0.114])
        out[5] = min(1.0, float(luma.std()) / 128.0)
        out[6] = math.sqrt(float((low >= WHITE).mean()))
    return np.clip(out, 0.0, 1.0)


@dataclass(frozen=True)
class FrameScore:
    """A fitted frame score: ``weights`` (one per feature of ``features``), ``bias`` and the
    ``threshold`` in (0, 1) from which a frame has glare."""

    weights: tuple[float, ...]
    bias: float
    threshold: float
    features: tuple[str, ...] = FEATURES

    def __post_init__(self) -> None:
        if tuple(self.features) != FEATURES:
            raise ValueError(f"a frame score reads the features {FEATURES}, got {self.features}")
        if len(self.weights) != len(FEATURES):
            n = len(self.weights)
            raise ValueError(f"a frame score needs {len(FEATURES)} weights, got {n}")
        values = [*self.weights, self.bias, self.threshold]
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise ValueError("a frame score's weights, bias and threshold must be finite numbers")
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"a frame score's threshold must be in (0, 1), got {self.threshold}")

    def score(self, features: np.ndarray) -> float:
        """``features (7,)`` -> the probability in [0, 1] that the frame has glare."""
        z = float(np.dot(np.asarray(self.weights), features)) + self.bias
        return 1.0 / (1.0 + math.exp(-z)) if z > -700 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "weights": list(self.weights),
            "bias": self.bias,
            "threshold": self.threshold,
            "features": list(self.features),
        }

    @classmethod
    def from_dict(cls, d: Any) -> FrameScore:
        if not isinstance(d, dict):
            raise ValueError(f"a frame score is a JSON object, got {type(d).__name__}")
        try:
            return cls(
                tuple(float(w) for w in d["weights"]),
                float(d["bias"]),
                float(d["threshold"]),
                tuple(d.get("features", FEATURES)),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"a frame score needs weights, bias and threshold ({exc})") from exc


def logistic_regression(
    x: np.ndarray,
    y: np.ndarray,
    l2: float,
    steps: int = 50,
    weight: np.ndarray | None = None,
) -> np.ndarray:
    """Newton's method for L2-regularised logistic regression: ``x (N, F)`` (its last
    column the unpenalised bias), ``y (N,)`` in {0, 1}, optional per-row ``weight (N,)``
    (None: each row 1). ``-> (F,) weights``."""
    w = np.zeros(x.shape[1])
    penalty = np.full(x.shape[1], l2)
    penalty[-1] = 0.0
    rows = np.ones(len(x)) if weight is None else np.asarray(weight, np.float64)
    for _ in range(steps):
        p = 1.0 / (1.0 + np.exp(-np.clip(x @ w, -30, 30)))
        grad = x.T @ (rows * (p - y)) + penalty * w
        hess = (x * (rows * p * (1 - p))[:, None]).T @ x + np.diag(penalty + 1e-9)
        step = np.linalg.solve(hess, grad)
        w -= step
        if float(np.abs(step).max()) < 1e-8:
            break
    return w


def _best_threshold(scores: np.ndarray, labels: np.ndarray) -> float:
    """The cut between sorted scores that maximises recall minus the false-alarm rate (the
    fewest false alarms among ties), kept inside (0.01, 0.99)."""
    s = np.unique(scores)
    cuts = np.concatenate([[s[0] / 2], (s[:-1] + s[1:]) / 2, [(s[-1] + 1) / 2]])
    pos, neg = labels.sum(), (~labels).sum()
    best, best_key = 0.5, (-2.0, 0.0)
    for c in cuts:
        flagged = scores >= c
        recall = (flagged & labels).sum() / pos
        alarms = (flagged & ~labels).sum() / neg
        key = (float(recall - alarms), -float(alarms))
        if key > best_key:
            best, best_key = float(c), key
    return float(np.clip(best, 0.01, 0.99))


def fit_frame_score(
    features: Sequence[np.ndarray] | np.ndarray, labels: Sequence[bool], l2: float = 1.0
) -> FrameScore:
    """Fit a :class:`FrameScore` on frames' ``features (N, 7)`` and whether each has glare.

    The features are standardised for the fit (the penalty ``l2`` then weighs them alike)
    and the weights brought back to raw features.

    Raises:
        ValueError: fewer than one frame with glare and one without.
    """
    x = np.asarray(features, np.float64).reshape(-1, len(FEATURES))
    y = np.asarray(labels, bool)
    if len(x) != len(y) or not y.any() or y.all():
        raise ValueError("fitting a frame score needs frames with glare and frames without")
    mu, sd = x.mean(axis=0), x.std(axis=0)
    sd[sd < 1e-6] = 1.0
    z = np.hstack([(x - mu) / sd, np.ones((len(x), 1))])
    w = logistic_regression(z, y.astype(np.float64), l2)
    weights = w[:-1] / sd
    bias = float(w[-1] - np.dot(weights, mu))
    fitted = FrameScore(tuple(float(v) for v in weights), bias, 0.5)
    scores = np.array([fitted.score(f) for f in x])
    return FrameScore(fitted.weights, bias, _best_threshold(scores, y))
