"""A stable per-frame glare status: hysteresis over the glare fraction.

A single frame's ``has_glare`` flickers when the glare area hovers around the threshold or
the sun blinks through trees. A sensor-check unit wants a status that changes only when
the change is real. :class:`Hysteresis` turns the per-frame glare fraction into such a
status:

- while the status is *off*, it turns **on** once the fraction has been at least
  ``on_fraction`` for ``min_on_frames`` consecutive frames;
- while it is *on*, it turns **off** once the fraction has been below ``off_fraction`` for
  ``min_off_frames`` consecutive frames.

``off_fraction < on_fraction`` gives a dead band in which the status stays what it was.
A model with a learned frame score (:mod:`glaredet.framescore`) is smoothed on its score
instead, with the levels ``on_score`` (default: the score's threshold) and ``off_score``
(default: half of it). Where the hand-set checks apply on top of the score
(``DecisionConfig.score_checks``), a frame is smoothed on both: it votes "on" when its
score and its checked glare fraction both reach their "on" levels, "off" when either falls
below its "off" level.
The defaults (``on_fraction`` = the model's ``min_area``, ``off_fraction`` = half of it, 3
frames on, 5 frames off) react within 0.1 s at 30 frames/s and ignore single-frame blips.

Example:
    >>> h = Hysteresis(HysteresisConfig(on_fraction=0.02, off_fraction=0.01,
    ...                                 min_on_frames=2, min_off_frames=2))
    >>> [h.update(f) for f in (0.0, 0.05, 0.0, 0.05, 0.05, 0.015, 0.0, 0.05, 0.0, 0.0)]
    [False, False, False, False, True, True, True, True, True, False]
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["Hysteresis", "HysteresisConfig"]


@dataclass(frozen=True)
class HysteresisConfig:
    """Parameters of :class:`Hysteresis` (fractions of the image area, in [0, 1]).

    Attributes:
        on_fraction: glare fraction at or above which a frame votes "on"; None: the
            decision's ``min_area``.
        off_fraction: glare fraction below which a frame votes "off"; None: half of
            ``on_fraction``.
        min_on_frames: consecutive "on" votes needed to turn the status on.
        min_off_frames: consecutive "off" votes needed to turn it off.
        on_score: for a model with a frame score, the score at or above which a frame
            votes "on"; None: the score's threshold.
        off_score: the score below which a frame votes "off"; None: half of ``on_score``.
    """

    on_fraction: float | None = None
    off_fraction: float | None = None
    min_on_frames: int = 3
    min_off_frames: int = 5
    on_score: float | None = None
    off_score: float | None = None

    def __post_init__(self) -> None:
        for name in ("on_fraction", "off_fraction", "on_score", "off_score"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {v}")
        if self.min_on_frames < 1 or self.min_off_frames < 1:
            raise ValueError("min_on_frames and min_off_frames must be >= 1")
        if (
            self.on_fraction is not None
            and self.off_fraction is not None
            and self.off_fraction > self.on_fraction
        ):
            raise ValueError(
                f"off_fraction ({self.off_fraction}) must not exceed on_fraction "
                f"({self.on_fraction})"
            )

        if (
            self.on_score is not None
            and self.off_score is not None
            and self.off_score > self.on_score
        ):
            raise ValueError(
                f"off_score ({self.off_score}) must not exceed on_score ({self.on_score})"
            )

    def resolved(self, min_area: float, threshold: float | None = None) -> HysteresisConfig:
        """The config with ``None`` levels filled in: the fractions from a decision's
        ``min_area``, the scores from a frame score's ``threshold`` (when there is one)."""
        on = min_area if self.on_fraction is None else self.on_fraction
        off = on / 2 if self.off_fraction is None else min(self.off_fraction, on)
        on_s, off_s = self.on_score, self.off_score
        if threshold is not None:
            on_s = threshold if on_s is None else on_s
            off_s = on_s / 2 if off_s is None else min(off_s, on_s)
        return HysteresisConfig(on, off, self.min_on_frames, self.min_off_frames, on_s, off_s)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Hysteresis:
    """The status state machine; feed it one glare fraction per frame, or one frame score
    when built with the score's ``threshold``."""

    def __init__(
        self,
        config: HysteresisConfig | None = None,
        min_area: float = 0.01,
        threshold: float | None = None,
    ) -> None:
        self.config = (config or HysteresisConfig()).resolved(min_area, threshold)
        self.by_score = threshold is not None
        self.state = False
        self._run = 0  # consecutive frames voting for a change

    def update(self, value: float, fraction: float | None = None) -> bool:
        """Add one frame's glare fraction (its score, for a status smoothed on scores);
        returns the status after it. ``fraction``: with a score, also the frame's glare
        fraction after the hand-set checks, which must agree (score and checks)."""
        c = self.config
        levels = [(c.on_score, c.off_score, value)] if self.by_score else []
        if not self.by_score or fraction is not None:
            levels.append((c.on_fraction, c.off_fraction, value if fraction is None else fraction))
        if self.state:
            votes_change = any(v < off for _, off, v in levels if off is not None)
            needed = c.min_off_frames
        else:
            votes_change = all(v >= on for on, _, v in levels if on is not None)
            needed = c.min_on_frames
        self._run = self._run + 1 if votes_change else 0
        if self._run >= needed:
            self.state = not self.state
            self._run = 0
        return self.state

    def reset(self) -> None:
        self.state = False
        self._run = 0
