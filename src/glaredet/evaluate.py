"""``glaredet eval``: one model judged on every source of a manifest, in one table.

Per source (:func:`evaluate_source`):

- frames: how many frames with glare are flagged (``recall``), how many without glare are
  (``false_alarms``), and the share of frames decided right (``accuracy``);
- mask sources: the per-image pixel F1 (the paper's protocol, docs/DESIGN.md, Evaluation);
- box sources, per glare class: the share of boxes the mask touches and the share at least
  half covered, and of the frames holding a box of the class the share flagged with the
  mask on one of them (``frames_found``: the frame's sun found, not only the frame flagged);
- videos: the labelled frames (the whole video's label, or a CSV of frame ranges) flagged
  on their own, and the smoothed status's flips per minute (on glare-free footage every
  flip is a false alarm).

The learning-free baseline :class:`BrightnessBaseline` (glare where max(R, G, B) >= 240,
the frame flagged from 1% of it) is scored the same way. The worst frames of each source
(misses and false alarms, the largest first) go to a contact sheet for a person to look
at (:func:`contact_sheet`).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from glaredet.dataset import load_mask
from glaredet.errors import GlareDetError
from glaredet.io import read_image
from glaredet.metrics import counts, scores
from glaredet.sources.items import Frame, SourceReport

__all__ = [
    "BrightnessBaseline",
    "OutOfFold",
    "SourceScore",
    "contact_sheet",
    "evaluate_source",
    "markdown",
]

WORST = 6  # frames per source on the contact sheet


class Detects(Protocol):
    """What :func:`evaluate_source` needs of a detector."""

    def detect(self, image: np.ndarray) -> Any: ...


@dataclass
class _Found:
    mask: np.ndarray
    has_glare: bool
    glare_fraction: float


@dataclass
class BrightnessBaseline:
    """Glare where V = max(R, G, B) >= ``level``; a frame has glare from ``min_area`` of it."""

    level: int = 240
    min_area: float = 0.01
    name: str = "baseline-v240"

    def detect(self, image: np.ndarray) -> _Found:
        """``image (H, W, 3) uint8`` RGB -> its mask, frame decision and glare fraction."""
        mask = np.asarray(image, np.uint8).max(axis=2) >= self.level
        fraction = float(mask.mean()) if mask.size else 0.0
        return _Found(mask, fraction > 0 and fraction >= self.min_area, fraction)


class OutOfFold:
    """The fold models of a cross-validation: each frame is scored by the first of them that
    never saw it (neither trained nor validated on it: ``seen`` holds those frame ids, bare
    or as ``source/id``). A video, which no model trains on, is scored by the first."""

    def __init__(self, models: Sequence[tuple[Detects, frozenset[str]]]) -> None:
        if not models:
            raise ValueError("out-of-fold scoring needs at least one fold model")
        self.models = list(models)

    def for_frame(self, source: str, frame_id: str) -> Detects:
        """The first model that never saw ``frame_id`` of ``source``."""
        for det, seen in self.models:
            if frame_id not in seen and f"{source}/{frame_id}" not in seen:
                return det
        raise GlareDetError(
            f"{source}: every fold model saw {frame_id}; give the fold models of one "
            "cross-validation (each frame held out by one of them)"
        )

    def detect(self, image: np.ndarray) -> Any:
        """The first model's detection (for frames no model trains on: a video's)."""
        return self.models[0][0].detect(image)


def _model_for(detector: Detects, source: str, frame_id: str) -> Detects:
    return detector.for_frame(source, frame_id) if isinstance(detector, OutOfFold) else detector


@dataclass
class SourceScore:
    """One source's numbers (None where the source cannot say)."""

    name: str
    kind: str
    frames: int = 0
    glare_frames: int = 0
    flagged_glare: int = 0
    clear_frames: int = 0
    flagged_clear: int = 0
    pixel_f1: float | None = None
    boxes: dict[str, dict[str, float]] = field(default_factory=dict)
    smoothed_flagged: int | None = None
    flips_per_minute: float | None = None
    worst: list[tuple[str, str, float, str]] = field(default_factory=list)
    scored_by: str | None = None

    def tally(self, glare: bool, flagged: bool) -> None:
        """Count one frame: whether it holds glare, and whether it was flagged."""
        self.frames += 1
        self.glare_frames += glare
        self.clear_frames += not glare
        self.flagged_glare += glare and flagged
        self.flagged_clear += flagged and not glare

    @property
    def recall(self) -> float | None:
        return self.flagged_glare / self.glare_frames if self.glare_frames else None

    @property
    def false_alarms(self) -> float | None:
        return self.flagged_clear / self.clear_frames if self.clear_frames else None

    @property
    def accuracy(self) -> float | None:
        labelled = self.glare_frames + self.clear_frames
        right = self.flagged_glare + self.clear_frames - self.flagged_clear
        return right / labelled if labelled else None

    def to_json(self) -> dict[str, Any]:
        """The numbers, JSON-ready (the worst frames as ``[kind, id, fraction, path]``)."""
        out = {k: v for k, v in vars(self).items()}
        out.update(recall=self.recall, false_alarms=self.false_alarms, accuracy=self.accuracy)
        return out


def _box_cover(mask: np.ndarray, frame: Frame) -> list[tuple[str, float]]:
    """``(class, covered share)`` of each glare box of ``frame`` on ``mask (H, W) bool``."""
    h, w = mask.shape
    out = []
    for b in frame.boxes:
        if b.glare:
            x0, y0, x1, y1 = b.pixels(w, h)
            out.append((b.cls, float(mask[y0:y1, x0:x1].mean())))
    return out


def _truth(frame: Frame, truth_mask: np.ndarray | None) -> bool:
    if frame.glare is not None:
        return frame.glare
    return bool(truth_mask is not None and truth_mask.any())


def _score_frames(detector: Detects, report: SourceReport, progress: bool) -> SourceScore:
    from tqdm import tqdm

    s = SourceScore(report.name, report.kind)
    f1s: list[float] = []
    cover: dict[str, list[float]] = {}
    found: dict[str, list[bool]] = {}
    worst: list[tuple[float, str, str, str]] = []
    for f in tqdm(report.frames, desc=report.name, unit="frame", disable=not progress):
        image = read_image(f.path)
        r = _model_for(detector, report.name, f.id).detect(image)
        truth_mask = None
        if f.mask is not None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a mis-sized mask is resized, as reported
                truth_mask = load_mask(f.mask, (image.shape[1], image.shape[0]))
            f1s.append(scores(counts(r.mask, truth_mask))["f1"])
        shares = _box_cover(r.mask, f)
        for cls, share in shares:
            cover.setdefault(cls, []).append(share)
        glare, flagged = _truth(f, truth_mask), bool(r.has_glare)
        for cls in {c for c, _ in shares}:  # the frame's boxes of each class: one found?
            touched = any(share > 0 for c, share in shares if c == cls)
            found.setdefault(cls, []).append(flagged and touched)
        s.tally(glare, flagged)
        if glare != flagged:
            kind = "miss" if glare else "false alarm"
            worst.append((float(r.glare_fraction), kind, f.id, str(f.path)))
    s.pixel_f1 = float(np.mean(f1s)) if f1s else None
    s.boxes = {
        c: {"boxes": len(v), "touched": float(np.mean(np.asarray(v) > 0)),
            "half_covered": float(np.mean(np.asarray(v) >= 0.5)),
            "frames": len(found[c]), "frames_found": float(np.mean(found[c]))}
        for c, v in sorted(cover.items())
    }  # fmt: skip
    worst.sort(key=lambda w: (w[1] != "miss", -w[0]))
    s.worst = [(k, i, round(fr, 4), p) for fr, k, i, p in worst[:WORST]]
    return s


def _statuses(detector: Detects, frames: Iterable[np.ndarray]) -> Iterator[tuple[bool, bool]]:
    """``(smoothed status, this frame alone)`` per frame, through the detector's stream
    (or, for a detector without one, the same hysteresis on its glare fraction)."""
    from glaredet.detector import GlareDetector
    from glaredet.smoothing import Hysteresis

    if isinstance(detector, GlareDetector):
        for r in detector.stream(frames):
            yield r.has_glare, r.raw_has_glare
        return
    hyst = Hysteresis(None, min_area=getattr(detector, "min_area", 0.01))
    for frame in frames:
        r = detector.detect(frame)
        yield hyst.update(r.glare_fraction), bool(r.has_glare)


def _score_video(
    detector: Detects, report: SourceReport, progress: bool, max_frames: int | None
) -> SourceScore:
    from itertools import islice

    from tqdm import tqdm

    from glaredet.video import FrameReader, open_source

    s = SourceScore(report.name, report.kind, smoothed_flagged=0)
    cap = open_source(str(report.video))
    reader = FrameReader(cap)
    try:
        frames = islice(iter(reader), max_frames)
        bar = tqdm(frames, desc=report.name, unit="frame", disable=not progress)
        previous, flips = False, 0
        for index, (status, raw) in enumerate(_statuses(detector, bar)):
            glare = report.frame_glare(index)
            if glare is not None:
                s.tally(glare, raw)
            else:
                s.frames += 1
            s.smoothed_flagged = (s.smoothed_flagged or 0) + status
            flips += status != previous
            previous = status
    finally:
        cap.release()
    minutes = s.frames / reader.fps / 60 if s.frames else 0.0
    s.flips_per_minute = flips / minutes if minutes else None
    return s


def evaluate_source(
    detector: Detects,
    report: SourceReport,
    progress: bool = False,
    max_frames: int | None = None,
) -> SourceScore:
    """Score ``detector`` on one source (see the module); ``max_frames`` caps a video, and
    the frames of any other source (the first ones, in order)."""
    if report.video is not None:
        first = detector.models[0][0] if isinstance(detector, OutOfFold) else detector
        return _score_video(first, report, progress, max_frames)
    if max_frames is not None:
        report = replace(report, frames=report.frames[:max_frames])
    return _score_frames(detector, report, progress)


def _num(v: float | None, pct: bool = False) -> str:
    if v is None:
        return "—"
    return f"{v:.1%}" if pct else f"{v:.3f}"


def _by_class(r: SourceScore, key: str) -> str:
    """One table cell: ``key`` of each glare class of ``r``'s boxes, as percentages."""
    return ", ".join(f"{c} {_num(b.get(key), True)}" for c, b in r.boxes.items()) or "—"


def markdown(model: str, rows: Sequence[SourceScore]) -> str:
    """The table of one model over the sources."""
    lines = [
        f"Model `{model}`: per source, frames with glare flagged (recall), frames without "
        "glare flagged (false alarms), frames decided right (accuracy), the per-image pixel "
        "F1 of mask sources, the glare boxes the mask touches / covers at least half, the "
        "frames holding a class's box that are flagged with one of those boxes found, and a "
        "video's smoothed-status flips per minute.",
        "",
        "| source | kind | frames | recall | false alarms | accuracy | pixel F1 | boxes touched "
        "| boxes half covered | frames found, by class | flips / min |",
        "|---|---|---:|---:|---:|---:|---:|---|---|---|---:|",
    ]
    for r in rows:
        flips = "—" if r.flips_per_minute is None else f"{r.flips_per_minute:.1f}"
        lines.append(
            f"| {r.name} | {r.kind} | {r.frames} | {_num(r.recall, True)} | "
            f"{_num(r.false_alarms, True)} | {_num(r.accuracy, True)} | {_num(r.pixel_f1)} | "
            f"{_by_class(r, 'touched')} | {_by_class(r, 'half_covered')} | "
            f"{_by_class(r, 'frames_found')} | {flips} |"
        )
    scored = [f"`{r.name}` by `{r.scored_by}`" for r in rows if r.scored_by]
    if scored:
        lines += ["", "Each source scored by a model that never saw it: " + ", ".join(scored) + "."]
    return "\n".join(lines) + "\n"


def _with_truth(image: np.ndarray, frame: Frame | None) -> np.ndarray:
    """``image`` with the frame's glare boxes, or its mask's outline, drawn in green."""
    import cv2

    if frame is None:
        return image
    out = image.copy()
    h, w = out.shape[:2]
    thick = max(1, round(max(h, w) / 300))
    for b in frame.boxes:
        if b.glare:
            x0, y0, x1, y1 = b.pixels(w, h)
            cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), (0, 255, 0), thick)
    if frame.mask is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            truth = load_mask(frame.mask, (w, h)).astype(np.uint8)
        contours, _ = cv2.findContours(truth, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, (0, 255, 0), thick)
    return out


def contact_sheet(
    detector: Detects | Mapping[str, Detects],
    rows: Sequence[SourceScore],
    reports: Sequence[SourceReport] = (),
    tile: int = 240,
) -> np.ndarray:
    """``(H, W, 3) uint8``: for each source a row of its worst frames (misses first, then
    false alarms, the largest found fraction first), each with the detector's mask
    overlaid in magenta, the truth (the frame's glare boxes or mask, from ``reports``) in
    green, and a label; an empty row where nothing failed. ``detector``: one for every
    source, or one per source name (leave-source-out)."""
    from glaredet.preprocess import resize_long_side
    from glaredet.visualize import overlay

    label_h = 22
    frames = {(rep.name, f.id): f for rep in reports for f in rep.frames}
    band = []
    for r in rows:
        cells = []
        det = detector[r.name] if isinstance(detector, Mapping) else detector
        for kind, fid, _, path in r.worst:
            image = read_image(path)
            found = _model_for(det, r.name, fid).detect(image).mask
            shown = _with_truth(overlay(image, found), frames.get((r.name, fid)))
            small = resize_long_side(shown, tile)
            cell = np.full((tile, tile, 3), 255, np.uint8)
            cell[: small.shape[0], : small.shape[1]] = small
            cells.append(_labelled(cell, f"{kind}: {fid}"[:48], label_h))
        while len(cells) < WORST:
            cells.append(_labelled(np.full((tile, tile, 3), 255, np.uint8), "", label_h))
        head = _labelled(np.full((tile, 160, 3), 255, np.uint8), r.name[:16], label_h)
        band.append(np.concatenate([head, *cells], axis=1))
    return np.concatenate(band, axis=0) if band else np.full((1, 1, 3), 255, np.uint8)


def _labelled(cell: np.ndarray, text: str, height: int) -> np.ndarray:
    import cv2

    bar = np.full((height, cell.shape[1], 3), 255, np.uint8)
    cv2.putText(
        bar, text, (4, height - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA
    )
    return np.concatenate([bar, cell], axis=0)
