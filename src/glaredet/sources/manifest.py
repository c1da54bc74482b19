"""A dataset manifest: the sources a detector learns from and is judged on, in TOML.

::

    [[source]]
    name = "headlights-sun"
    kind = "boxes"                     # release | masks | boxes | frames | video
    path = "../../shared/data/headlights-sun"   # relative to the manifest's folder
    role = "eval"                      # train | eval | both
    classes = { sun = true, headlights = true }  # boxes: which classes are glare
    # a video: path is the file; glare = false labels every frame glare-free, and
    # labels = "ranges.csv" (start,end,glare per line) labels frame ranges

:func:`read_manifest` checks it (known kinds and roles, unique names, existing folders)
and :func:`read_source` reads one source with its reader.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from glaredet.errors import DatasetError
from glaredet.sources.folders import read_frames, read_mask_pairs, read_release, read_video
from glaredet.sources.groups import file_digest, group_frames
from glaredet.sources.items import Problem, SourceReport
from glaredet.sources.yolo import read_yolo

__all__ = [
    "FATAL_PROBLEMS",
    "KINDS",
    "ROLES",
    "SourceSpec",
    "check_manifest",
    "is_manifest",
    "read_manifest",
    "read_source",
    "usable_source",
]

KINDS = ("release", "masks", "boxes", "frames", "video")
ROLES = ("train", "eval", "both")

# the problems that make a source unfit to learn from or to score on (a label it cannot
# read would bend the numbers): fix them first
FATAL_PROBLEMS = ("bad label", "bad video label")


@dataclass(frozen=True)
class SourceSpec:
    """One source of a manifest: its name, kind, folder, role and class map."""

    name: str
    kind: str
    path: Path
    role: str = "both"
    classes: dict[str, bool] = field(default_factory=dict)
    glare: bool | None = None
    labels: Path | None = None


def _spec(entry: object, base: Path, where: str) -> SourceSpec:
    if not isinstance(entry, dict):
        raise DatasetError(f"{where}: a [[source]] must be a table")
    missing = [k for k in ("name", "kind", "path") if k not in entry]
    if missing:
        raise DatasetError(f"{where}: a source needs {', '.join(missing)}")
    name, kind, role = str(entry["name"]), str(entry["kind"]), str(entry.get("role", "both"))
    if kind not in KINDS:
        raise DatasetError(f"{where}: source {name!r}: unknown kind {kind!r}; known: {KINDS}")
    if role not in ROLES:
        raise DatasetError(f"{where}: source {name!r}: unknown role {role!r}; known: {ROLES}")
    path = (base / str(entry["path"])).resolve()
    if kind == "video" and not path.is_file():
        raise DatasetError(f"{where}: source {name!r}: no such video file {path}")
    if kind != "video" and not path.is_dir():
        raise DatasetError(f"{where}: source {name!r}: no such folder {path}")
    glare = entry.get("glare")
    if glare is not None and not isinstance(glare, bool):
        raise DatasetError(f"{where}: source {name!r}: glare is true or false")
    classes = entry.get("classes", {})
    if not isinstance(classes, dict) or not all(isinstance(v, bool) for v in classes.values()):
        raise DatasetError(f"{where}: source {name!r}: classes maps class names to true/false")
    labels = entry.get("labels")
    label_path = (base / str(labels)).resolve() if labels is not None else None
    if label_path is not None and (kind != "video" or not label_path.is_file()):
        raise DatasetError(
            f"{where}: source {name!r}: labels names a CSV of frame ranges of a video; "
            f"{label_path} is not one"
        )
    return SourceSpec(name, kind, path, role, dict(classes), glare, label_path)


def is_manifest(path: str | os.PathLike[str]) -> bool:
    """Whether a path given as data names a manifest (a ``.toml`` file) rather than a
    dataset folder in the release's layout."""
    return Path(path).suffix.lower() == ".toml"


def read_manifest(path: str | os.PathLike[str]) -> list[SourceSpec]:
    """The sources of a manifest file, checked.

    Raises:
        DatasetError: the file is missing or not TOML, a source lacks a field, names an
            unknown kind or role, a folder that does not exist, or a name used twice.
    """
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DatasetError(f"{p}: cannot read the manifest ({exc.strerror or exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise DatasetError(f"{p}: not TOML ({exc})") from exc
    entries = doc.get("source")
    if not isinstance(entries, list) or not entries:
        raise DatasetError(f"{p}: no [[source]] tables")
    specs = [_spec(e, p.parent, str(p)) for e in entries]
    names = [s.name for s in specs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise DatasetError(f"{p}: source names used twice: {twice}")
    return specs


def read_source(spec: SourceSpec) -> SourceReport:
    """Read one source with its kind's reader, its frames grouped (and identical files
    among them reported)."""
    if spec.kind == "boxes":
        report = read_yolo(spec.path, spec.classes, spec.name)
    elif spec.kind == "frames":
        report = read_frames(spec.path, spec.name)
    elif spec.kind == "masks":
        report = read_mask_pairs(spec.path, spec.name)
    elif spec.kind == "video":
        return read_video(spec.path, spec.glare, spec.name, spec.labels)
    else:
        report = read_release(spec.path, spec.name)
    paths = {f.id: f.path for f in report.frames}
    digests = {i: file_digest(p) for i, p in paths.items()}  # each file read once
    report.groups = group_frames(paths, by_folder=spec.kind == "frames", digests=digests)
    _report_duplicates(report, digests)
    return report


def usable_source(spec: SourceSpec, manifest: str | os.PathLike[str]) -> SourceReport:
    """:func:`read_source`, refusing a source without a usable frame or with a label it
    cannot read (:data:`FATAL_PROBLEMS`).

    Raises:
        DatasetError: one line naming the source, the first such problem and how many.
    """
    report = read_source(spec)
    if not report.usable:
        raise DatasetError(f"{spec.name}: no usable frame; run glaredet data check {manifest}")
    bad = [p for p in report.problems if p.kind in FATAL_PROBLEMS]
    if bad:
        raise DatasetError(
            f"{spec.name}: {bad[0].id}: {bad[0].kind}: {bad[0].message} "
            f"({len(bad)} such; see glaredet data check {manifest})"
        )
    return report


def _report_duplicates(report: SourceReport, digests: dict[str, str]) -> None:
    seen: dict[str, str] = {}
    for f in report.frames:
        d = digests[f.id]
        if d in seen:
            why = f"the same file content as {seen[d]} (kept in its group)"
            report.problems.append(Problem(f.id, "duplicate image", why, True))
        else:
            seen[d] = f.id
    report.counts["duplicates"] = len(report.frames) - len(seen)


def check_manifest(path: str | os.PathLike[str]) -> list[SourceReport]:
    """Every source of a manifest, read and reported."""
    return [read_source(s) for s in read_manifest(path)]
