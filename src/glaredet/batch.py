"""Detection over many files: expand inputs, name outputs, write them, report failures.

Used by ``glaredet detect``; a bad input never stops the others.
"""

from __future__ import annotations

import glob
import hashlib
import json
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from glaredet.detector import GlareDetector
from glaredet.errors import GlareDetError, ImageReadError
from glaredet.io import IMAGE_EXTENSIONS, read_image, write_image
from glaredet.visualize import overlay

__all__ = ["Job", "expand_inputs", "plan_jobs", "run_jobs"]


@dataclass(frozen=True)
class Job:
    """One input and its outputs. ``error`` is set for an input that cannot even be found."""

    path: Path
    mask_out: Path
    overlay_out: Path | None
    error: str | None = None


def expand_inputs(inputs: list[str]) -> Iterator[tuple[Path, str | None]]:
    """Files, folders (recursive, image extensions) and globs -> ``(path, error or None)``."""
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(
                f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in IMAGE_EXTENSIONS
            )
            if not found:
                yield p, "folder holds no image files"
            yield from ((f, None) for f in found)
        elif p.exists():
            yield p, None
        elif any(c in item for c in "*?["):
            matches = sorted(Path(m) for m in glob.glob(item, recursive=True) if Path(m).is_file())
            if not matches:
                yield p, "pattern matches no file"
            yield from ((m, None) for m in matches)
        else:
            yield p, "no such file; check the path"


def plan_jobs(inputs: list[str], out_dir: Path, with_overlay: bool) -> list[Job]:
    """Name each input's outputs ``<stem>_mask.png`` / ``<stem>_overlay.jpg`` in ``out_dir``.

    Two inputs with the same stem get a short hash of their path added, so that no output
    overwrites another.
    """
    pairs = list(expand_inputs(inputs))
    stems: dict[str, int] = {}
    for p, _ in pairs:
        stems[p.stem] = stems.get(p.stem, 0) + 1
    jobs, seen = [], set()
    for p, err in pairs:
        key = str(p.resolve()) if p.exists() else str(p)
        if key in seen:
            continue
        seen.add(key)
        stem = p.stem
        if stems[stem] > 1:
            stem = f"{stem}_{hashlib.sha1(key.encode()).hexdigest()[:6]}"
        jobs.append(
            Job(
                p,
                out_dir / f"{stem}_mask.png",
                out_dir / f"{stem}_overlay.jpg" if with_overlay else None,
                err,
            )
        )
    return jobs


def _record(job: Job, detector: GlareDetector) -> dict[str, Any]:
    image = read_image(job.path)
    result = detector.detect(image)
    mask = result.mask.astype("uint8") * 255
    write_image(job.mask_out, mask)
    if job.overlay_out is not None:
        write_image(job.overlay_out, overlay(image, result.mask))
    return {"path": str(job.path), **result.to_dict()}


def run_jobs(
    jobs: list[Job],
    detector: GlareDetector,
    jsonl: IO[str] | None = None,
    progress: bool = False,
) -> tuple[int, int]:
    """Run every job; write one JSON line per input; returns ``(ok, failed)``."""
    from tqdm import tqdm

    ok = failed = 0
    bar = tqdm(jobs, desc="detecting", unit="img", disable=not progress, file=sys.stderr)
    for job in bar:
        if job.error is not None:
            rec: dict[str, Any] = {"path": str(job.path), "error": job.error}
        else:
            try:
                rec = _record(job, detector)
            except (ImageReadError, GlareDetError, ValueError, OSError) as exc:
                msg = exc.reason if isinstance(exc, ImageReadError) else str(exc)
                rec = {"path": str(job.path), "error": msg}
        if "error" in rec:
            failed += 1
            bar.clear()
            print(f"glaredet: error: {rec['path']}: {rec['error']}", file=sys.stderr)
        else:
            ok += 1
        if jsonl is not None:
            jsonl.write(json.dumps(rec) + "\n")
            jsonl.flush()
        bar.set_postfix(failed=failed)
    return ok, failed
