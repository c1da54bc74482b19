"""What every data source yields: frames, with their labels, and the problems found.

A :class:`Frame` is one image of a source: its file, the group it belongs to (versions of
one original, frames of one clip: :mod:`glaredet.sources.groups`), and what it says about
glare — a mask file, boxes, or only whether the frame has glare.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Box", "Frame", "Problem", "SourceReport"]


@dataclass(frozen=True)
class Box:
    """A labelled box: its class name and ``(cx, cy, w, h)`` normalised to the image, each
    in [0, 1] (YOLO's convention); ``glare`` says whether the class map calls it glare."""

    cls: str
    cx: float
    cy: float
    w: float
    h: float
    glare: bool = True

    def pixels(self, width: int, height: int) -> tuple[int, int, int, int]:
        """``(x0, y0, x1, y1)`` in pixels of a ``width`` x ``height`` image, clipped to it,
        x1 and y1 exclusive, at least one pixel wide and tall."""
        x0 = min(max(int((self.cx - self.w / 2) * width), 0), width - 1)
        y0 = min(max(int((self.cy - self.h / 2) * height), 0), height - 1)
        x1 = max(min(round((self.cx + self.w / 2) * width), width), x0 + 1)
        y1 = max(min(round((self.cy + self.h / 2) * height), height), y0 + 1)
        return x0, y0, x1, y1


@dataclass(frozen=True)
class Frame:
    """One image of a source.

    ``glare`` is whether the frame holds glare (True, False, or None where the source
    does not say); ``mask`` a mask file (mask sources), ``boxes`` its boxes (box sources:
    an empty tuple for a frame labelled with none).
    """

    id: str
    path: Path
    source: str
    glare: bool | None
    mask: Path | None = None
    boxes: tuple[Box, ...] = ()


@dataclass(frozen=True)
class Problem:
    """Something wrong in a source. ``usable``: the frame is still used (the problem was
    resolved or only noted); False: the frame is left out."""

    id: str
    kind: str
    message: str
    usable: bool


@dataclass
class SourceReport:
    """What reading one source found: its frames, counts, problems and groups."""

    name: str
    kind: str
    path: str
    frames: list[Frame] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    groups: dict[str, str] = field(default_factory=dict)
    video: Path | None = None
    video_glare: bool | None = None
    video_ranges: list[tuple[int, int, bool]] = field(default_factory=list)

    def frame_glare(self, index: int) -> bool | None:
        """A video frame's label: the range holding ``index`` (``[start, end)``), else the
        whole video's (None: unlabelled)."""
        for start, end, glare in self.video_ranges:
            if start <= index < end:
                return glare
        return self.video_glare

    @property
    def usable(self) -> bool:
        """Whether the source has at least one frame to use (a video: a decodable frame)."""
        if self.video is not None:
            return self.counts.get("frames", 0) > 0
        return bool(self.frames)

    def to_text(self) -> str:
        """A few lines for a person: counts, then every problem."""
        counts = ", ".join(f"{k} {v}" for k, v in self.counts.items())
        n = self.counts.get("frames", 0) if self.video is not None else len(self.frames)
        lines = [f"{self.name} ({self.kind}, {self.path}): {n} frames; {counts}"]
        n_groups = len(set(self.groups.values()))
        if self.groups:
            lines.append(f"  groups (never split across folds): {n_groups}")
        for p in self.problems:
            tag = "used" if p.usable else "left out"
            lines.append(f"  {p.id}: {p.kind}: {p.message} [{tag}]")
        if not self.usable:
            lines.append("  UNUSABLE: no frame to use")
        return "\n".join(lines)

    def to_json(self) -> dict[str, object]:
        """The report as JSON-ready data (no frames)."""
        return {
            "name": self.name,
            "kind": self.kind,
            "path": self.path,
            "frames": self.counts.get("frames", 0) if self.video else len(self.frames),
            "counts": dict(self.counts),
            "groups": len(set(self.groups.values())),
            "problems": [vars(p) for p in self.problems],
        }
