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
    """

    on_fraction: float | None = None
    off_fraction: float | None = None
    min_on_frames: int = 3
    min_off_frames: int = 5

    def __post_init__(self) -> None:
        for name in ("on_fraction", "off_fraction"):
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

    def resolved(self, min_area: float) -> HysteresisConfig:
        """The config with ``None`` fractions filled in from a decision's ``min_area``."""
        on = min_area if self.on_fraction is None else self.on_fraction
        off = on / 2 if self.off_fraction is None else min(self.off_fraction, on)
        return HysteresisConfig(on, off, self.min_on_frames, self.min_off_frames)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Hysteresis:
    """The status state machine; feed it one glare fraction per frame."""

    def __init__(self, config: HysteresisConfig | None = None, min_area: float = 0.01) -> None:
        self.config = (config or HysteresisConfig()).resolved(min_area)
        self.state = False
        self._run = 0  # consecutive frames voting for a change

    def update(self, fraction: float) -> bool:
        """Add one frame's glare fraction; returns the status after it."""
        c = self.config
        assert c.on_fraction is not None and c.off_fraction is not None
        if self.state:
            votes_change = fraction < c.off_fraction
            needed = c.min_off_frames
        else:
            votes_change = fraction >= c.on_fraction
            needed = c.min_on_frames
        self._run = self._run + 1 if votes_change else 0
        if self._run >= needed:
            self.state = not self.state
            self._run = 0
        return self.state

    def reset(self) -> None:
        self.state = False
        self._run = 0
