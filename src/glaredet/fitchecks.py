"""Fit a model's frame checks to one camera, on that camera's own frames, without training.

Whether a frame has glare is decided by hand-set checks on top of the network's map
(:mod:`glaredet.decision`): the white-clipping check (which channel, from which level),
the surround check and the minimum area. The shipped ones were chosen on crops of the
release's web images, and what tells a sun from a bright clear frame differs from camera
to camera (docs/RESULTS.md, Real cameras: a rule fitted on other cameras does not carry to
the next one). :func:`fit_checks` runs the network once per frame of a user's labelled
frames, decides each frame under every candidate of :func:`candidate_checks` and keeps
the candidate that decides them best: the highest balanced accuracy (the mean of the
recall on the frames with glare and of the share of clear frames left unflagged), the
model's own checks on a tie. The floor ``p_min`` (the masks' cut), the growth, the white
level and any frame score are kept as they are.

Frames with glare and frames without are both needed: on clear frames alone the strictest
checks always win, on glare frames alone no check at all.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.dataset import load_mask
from glaredet.decision import DecisionConfig, GlareResult, decide
from glaredet.errors import GlareDetError
from glaredet.io import read_image
from glaredet.preprocess import resize_long_side
from glaredet.sources.items import Frame, SourceReport

__all__ = [
    "CHECK_LEVELS",
    "MIN_AREAS",
    "SURROUNDS",
    "VIDEO_FRAMES",
    "VIDEO_STRIDE",
    "FitResult",
    "FrameTable",
    "balanced_accuracy",
    "candidate_checks",
    "choose",
    "decide_each",
    "describe_checks",
    "fit_checks",
    "fit_frames",
    "frame_flags",
    "frame_rates",
    "training_reports",
    "write_fitted",
]

# the white-clipping levels tried, on min(R, G, B) and on max(R, G, B)
CHECK_LEVELS = tuple(range(200, 256, 5))
# the surround levels tried (256: no surround check)
SURROUNDS = (240, 256)
# the minimum glare areas tried, as a share of the frame
MIN_AREAS = (0.005, 0.01, 0.02)
# the share of a region's pixels that must be washed out, where the model has no white check
WHITE_SHARE = 0.005
# a video source adds every VIDEO_STRIDE-th labelled frame, at most VIDEO_FRAMES of them
VIDEO_STRIDE = 10
VIDEO_FRAMES = 300


def candidate_checks(base: DecisionConfig) -> list[DecisionConfig]:
    """``base`` first, then ``base`` under every combination of a white-clipping check
    (off, or on ``min`` / ``max`` of R, G, B at each of :data:`CHECK_LEVELS`), a
    surround level of :data:`SURROUNDS` and a minimum area of :data:`MIN_AREAS`: 151
    decisions, each with ``base``'s floor, growth, white level and frame score."""
    share = base.min_saturated if base.min_saturated > 0 else WHITE_SHARE
    whites: list[dict[str, Any]] = [{"min_saturated": 0.0}]
    whites += [
        {"min_saturated": share, "saturation_channel": ch, "saturation_level": level}
        for ch in ("min", "max")
        for level in CHECK_LEVELS
    ]
    out = [base]
    for area in MIN_AREAS:
        for surround in SURROUNDS:
            out += [replace(base, min_area=area, max_surround=surround, **w) for w in whites]
    return out


def describe_checks(d: DecisionConfig) -> str:
    """A decision's checks in a few words: its white-clipping check, surround check and
    minimum area."""
    white = (
        f"white on {d.saturation_channel}(R, G, B) at {d.saturation_level}"
        if d.min_saturated > 0
        else "no white check"
    )
    ring = f"surround below {d.max_surround}" if d.max_surround < 256 else "no surround check"
    return f"{white}, {ring}, minimum area {d.min_area:g}"


def balanced_accuracy(flagged: np.ndarray, glare: np.ndarray) -> float:
    """The mean of the recall (``flagged`` among the ``glare`` frames) and the share of the
    other frames not flagged: ``(n,) bool`` each, both kinds present; in [0, 1]."""
    f, g = np.asarray(flagged, bool), np.asarray(glare, bool)
    return 0.5 * (float(f[g].mean()) + 1.0 - float(f[~g].mean()))


def choose(flags: np.ndarray, glare: np.ndarray) -> int:
    """The column of ``flags`` ``(n frames, k candidates) bool`` with the highest
    :func:`balanced_accuracy` against ``glare`` ``(n,) bool``; the first on a tie (the
    model's own checks, column 0 of :func:`candidate_checks`)."""
    g = np.asarray(glare, bool)
    if g.all() or not g.any():
        raise _one_kind(bool(g.all()))
    f = np.asarray(flags, bool)
    return int(np.argmax([balanced_accuracy(f[:, j], g) for j in range(f.shape[1])]))


def _one_kind(with_glare: bool) -> GlareDetError:
    return GlareDetError(
        "fitting the checks needs frames with glare and frames without; these frames are "
        f"all {'with' if with_glare else 'without'} glare: add a source of the other kind"
    )


def _refuse_unfit(base: DecisionConfig) -> None:
    if base.method != "otsu+floor":
        raise GlareDetError(
            f"the model decides by {base.method!r}, which has no checks to fit; only "
            "'otsu+floor' has them"
        )
    if base.frame_score is not None and not base.score_checks:
        raise GlareDetError(
            "the model decides each frame by its learned frame score, so the checks do not "
            "apply: fit them with --score-checks (the score and the checks together)"
        )


def frame_flags(
    detector: Any,
    images: Iterable[np.ndarray],
    candidates: Sequence[DecisionConfig],
) -> np.ndarray:
    """``(n frames, k candidates) bool``: whether each of ``images`` (``(H, W, 3) uint8``
    RGB) has glare under each candidate. The network runs once per frame; each candidate
    decides at network scale, as :meth:`GlareDetector.detect` does."""
    rows = [[r.has_glare for r in decide_each(detector, image, candidates)] for image in images]
    return np.asarray(rows, bool).reshape(len(rows), len(candidates))


def decide_each(
    detector: Any,
    image: np.ndarray,
    candidates: Sequence[DecisionConfig],
    out_size: tuple[int, int] | None = None,
) -> list[GlareResult]:
    """``image`` (``(H, W, 3) uint8`` RGB) decided under each candidate, the network run
    once: at network scale, as :meth:`GlareDetector.detect` does, each mask brought to
    ``out_size`` (``(width, height)``; None: the map's own size), without regions."""
    small = resize_long_side(image, detector.config.input_size)
    prob = detector._probability(small)
    return [decide(prob, c, out_size, with_regions=False, image=small) for c in candidates]


@dataclass(frozen=True)
class FitResult:
    """What :func:`fit_checks` chose and how each decision decides the frames.

    ``decision`` is the chosen one; ``rows`` one dict per source and one for all the frames
    (``source`` ``"all"``), with its frames, and the recall and false alarms (None where
    the source has no frame of that kind) under the model's own checks and the chosen ones;
    ``skipped`` the frames that could not be read, as ``(path, why)``."""

    decision: DecisionConfig
    own: DecisionConfig
    rows: list[dict[str, Any]]
    skipped: list[tuple[str, str]]

    def describe(self) -> str:
        """The chosen checks in a few words (:func:`describe_checks`)."""
        return describe_checks(self.decision)

    def markdown(self) -> str:
        """One table row per source and one for all: recall and false alarms, the model's
        own checks against the fitted ones."""

        def pct(v: float | None) -> str:
            return "—" if v is None else f"{100 * v:.1f}%"

        lines = [
            "| source | frames | with glare | recall, own → fitted | false alarms, own → fitted |",
            "|---|---:|---:|---|---|",
        ]
        for r in self.rows:
            rec, fa = r["recall"], r["false_alarms"]
            lines.append(
                f"| {r['source']} | {r['frames']} | {r['with_glare']} | {pct(rec['own'])} → "
                f"{pct(rec['fitted'])} | {pct(fa['own'])} → {pct(fa['fitted'])} |"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "checks": self.describe(),
            "decision": self.decision.to_dict(),
            "own": self.own.to_dict(),
            "rows": self.rows,
            "skipped": [{"path": p, "why": w} for p, w in self.skipped],
        }


def training_reports(
    manifest: str | os.PathLike[str], names: Sequence[str] | None = None
) -> list[SourceReport]:
    """The training sources (role ``train`` or ``both``) of ``manifest``, read and checked
    (:func:`glaredet.sources.manifest.usable_source`); only ``names`` where given.

    Raises:
        GlareDetError: a name that is no such source, or none left.
    """
    from glaredet.sources.manifest import read_manifest, usable_source

    specs = [s for s in read_manifest(manifest) if s.role in ("train", "both")]
    if names is not None:
        unknown = sorted(set(names) - {s.name for s in specs})
        if unknown:
            raise GlareDetError(f"no training source named {unknown} in {manifest}")
        specs = [s for s in specs if s.name in names]
    if not specs:
        raise GlareDetError(f"{manifest}: no training source (role train or both)")
    return [usable_source(s, manifest) for s in specs]


def _truth(frame: Frame, image: np.ndarray) -> bool:
    """Whether ``frame`` holds glare: its label, else whether its mask marks any pixel."""
    if frame.glare is not None:
        return frame.glare
    if frame.mask is None:
        raise GlareDetError(f"{frame.path}: no label says whether it holds glare")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a mis-sized mask is resized, as data check reports
        return bool(load_mask(frame.mask, (image.shape[1], image.shape[0])).any())


def frame_rates(flagged: np.ndarray, glare: np.ndarray) -> dict[str, float | None]:
    """``recall`` (``flagged`` among the ``glare`` frames), ``false_alarms`` (among the
    others; each None without such frames) and ``accuracy`` (frames decided right) of
    ``flagged`` against ``glare``, ``(n,) bool`` each, n >= 1."""
    return {
        "recall": float(flagged[glare].mean()) if glare.any() else None,
        "false_alarms": float(flagged[~glare].mean()) if (~glare).any() else None,
        "accuracy": float((flagged == glare).mean()),
    }


def _row(name: str, own: np.ndarray, chosen: np.ndarray, glare: np.ndarray) -> dict[str, Any]:
    before, after = frame_rates(own, glare), frame_rates(chosen, glare)
    return {
        "source": name,
        "frames": int(glare.size),
        "with_glare": int(glare.sum()),
        "recall": {"own": before["recall"], "fitted": after["recall"]},
        "false_alarms": {"own": before["false_alarms"], "fitted": after["false_alarms"]},
    }


@dataclass(frozen=True)
class FrameTable:
    """Frames decided under every candidate: ``flags`` ``(n, k) bool`` (frame by
    candidate), ``glare`` ``(n,) bool`` (the labels), ``ids`` the ``(source, frame id)`` of
    each row, ``skipped`` the ``(path, why)`` of the frames that could not be read."""

    flags: np.ndarray
    glare: np.ndarray
    ids: list[tuple[str, str]]
    skipped: list[tuple[str, str]]


def _video_frames(report: SourceReport) -> Iterator[tuple[str, np.ndarray, bool]]:
    """``(id, image, label)`` of every :data:`VIDEO_STRIDE`-th labelled frame of a video
    source, at most :data:`VIDEO_FRAMES` of them (decoded in order, bad frames skipped)."""
    from glaredet.video import FrameReader, open_source

    cap = open_source(str(report.video))
    try:
        taken = 0
        for index, image in enumerate(FrameReader(cap)):
            glare = report.frame_glare(index) if index % VIDEO_STRIDE == 0 else None
            if glare is None:
                continue
            yield f"frame{index}", image, glare
            taken += 1
            if taken >= VIDEO_FRAMES:
                return
    finally:
        cap.release()


def _labelled(reports: Sequence[SourceReport]) -> Iterator[tuple[str, str, Any]]:
    """``(source, id, (image, label) or the error)`` of every frame of ``reports``."""
    for r in reports:
        if r.video is not None:
            for frame_id, image, glare in _video_frames(r):
                yield r.name, frame_id, (image, glare)
            continue
        for f in r.frames:
            try:
                image = read_image(f.path)
                yield f.source, f.id, (image, _truth(f, image))
            except (GlareDetError, OSError) as exc:
                yield f.source, str(f.path), exc


def _count(reports: Sequence[SourceReport]) -> int:
    """How many frames :func:`_labelled` gives, a video's as its container claims."""
    videos = [r.counts.get("frames", 0) for r in reports if r.video is not None]
    sampled = sum(min(VIDEO_FRAMES, -(-n // VIDEO_STRIDE)) for n in videos)
    return sum(len(r.frames) for r in reports if r.video is None) + sampled


def fit_frames(
    detector: Any,
    reports: Sequence[SourceReport],
    candidates: Sequence[DecisionConfig],
    progress: Callable[[Iterable[Any], int], Iterable[Any]] | None = None,
) -> FrameTable:
    """Every frame of ``reports`` decided under each of ``candidates`` (:func:`frame_flags`),
    with its label; of a video source, every :data:`VIDEO_STRIDE`-th labelled frame, at
    most :data:`VIDEO_FRAMES`. ``progress`` wraps the frames (e.g. a tqdm bar; it is given
    their count). A frame that cannot be read, or whose label cannot, is skipped and listed.

    Raises:
        GlareDetError: no frame could be read.
    """
    wrap = progress or (lambda it, n: it)
    flags, glare, ids, skipped = [], [], [], []
    for source, frame_id, got in wrap(_labelled(reports), _count(reports)):
        if isinstance(got, Exception):
            skipped.append((frame_id, str(got)))
            continue
        image, truth = got
        flags.append(frame_flags(detector, [image], candidates)[0])
        glare.append(truth)
        ids.append((source, frame_id))
    if not flags:
        raise GlareDetError("no frame could be read; run glaredet data check on the manifest")
    return FrameTable(np.asarray(flags, bool), np.asarray(glare, bool), ids, skipped)


def fit_checks(
    detector: Any,
    reports: Sequence[SourceReport],
    progress: Callable[[Iterable[Any], int], Iterable[Any]] | None = None,
) -> FitResult:
    """Choose ``detector``'s checks on the frames of ``reports`` (:func:`training_reports`;
    a video's sampled as :func:`fit_frames` says)
    among :func:`candidate_checks` of its decision, by :func:`choose`; ``progress`` as for
    :func:`fit_frames`.

    Raises:
        GlareDetError: the model's decision has no checks to fit, no frame could be read,
            or the frames are not of both kinds (with glare and without).
    """
    own = detector.decision
    _refuse_unfit(own)
    labels = {f.glare for r in reports for f in r.frames}
    labels |= {r.video_glare for r in reports if r.video is not None and not r.video_ranges}
    labels |= {g for r in reports for _, _, g in r.video_ranges}
    if len(labels) == 1 and None not in labels:  # one kind, known before any frame is read
        raise _one_kind(labels == {True})
    candidates = candidate_checks(own)
    t = fit_frames(detector, reports, candidates, progress)
    best = choose(t.flags, t.glare)
    src = np.asarray([s for s, _ in t.ids])
    rows = [
        _row(s, t.flags[src == s, 0], t.flags[src == s, best], t.glare[src == s])
        for s in dict.fromkeys(src.tolist())
    ]
    rows.append(_row("all", t.flags[:, 0], t.flags[:, best], t.glare))
    return FitResult(candidates[best], own, rows, t.skipped)


def write_fitted(
    model_dir: str | os.PathLike[str], result: FitResult, out: str | os.PathLike[str]
) -> tuple[Path, bool]:
    """A copy of the model directory ``model_dir`` with ``result``'s decision, written to
    ``out`` as a whole (built beside it, then renamed; an existing ``out`` is replaced),
    with ``fit_checks.json`` (:meth:`FitResult.to_dict`) beside the model's files.

    Returns ``(out, onnx_current)``: its ONNX file (where the model had one) is given the
    new config (its graph kept, or exported again where it was not current) so that the
    config embedded in it says the new decision; without the export extra the copy is
    kept and ``onnx_current`` is False (the directory still loads: the
    file's weights are the same; only that file alone, opened by itself, holds the old
    decision).

    Raises:
        GlareDetError: ``out`` is a shipped model's folder.
    """
    from glaredet.detector import PRETRAINED, pretrained_dir
    from glaredet.io import write_json
    from glaredet.modelio import CONFIG_NAME, WEIGHTS_NAME, read_model_files, set_decision
    from glaredet.onnxexport import ONNX_NAME

    src, dest = read_model_files(model_dir).path, Path(out)
    if dest.resolve() in {Path(pretrained_dir(n)).resolve() for n in PRETRAINED}:
        raise GlareDetError(f"{dest} is a shipped model's folder; write the fitted copy elsewhere")
    dest.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=dest.parent))
    try:
        for name in (CONFIG_NAME, WEIGHTS_NAME, ONNX_NAME):
            if (src / name).is_file():
                shutil.copyfile(src / name, work / name)
        set_decision(work, result.decision)
        write_json(work / "fit_checks.json", result.to_dict())
        current = _export_again(work) if (work / ONNX_NAME).is_file() else True
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(work, dest)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return dest, current


def _export_again(model_dir: Path) -> bool:
    """Give ``model_dir``'s ONNX file the new decision: rewritten in place where only the
    decision changed (:func:`glaredet.onnxexport.restamp_onnx`), else exported again;
    False without the export extra."""
    try:
        from glaredet.onnxexport import ONNX_NAME, export_onnx, restamp_onnx

        if not restamp_onnx(model_dir):
            export_onnx(model_dir, model_dir / ONNX_NAME)
    except ImportError:
        return False
    return True
