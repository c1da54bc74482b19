"""Detection over many files: expand inputs, name outputs, write them, report failures.

Used by ``glaredet detect``; a bad input never stops the others. Decoding and writing
overlap with inference in a small thread pool.
"""

from __future__ import annotations

import glob
import hashlib
import json
import sys
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, TypeVar

import numpy as np

from glaredet.decision import GlareResult
from glaredet.detector import GlareDetector
from glaredet.errors import GlareDetError, ImageReadError
from glaredet.io import IMAGE_EXTENSIONS, read_image, write_image
from glaredet.visualize import overlay

__all__ = ["Job", "expand_inputs", "plan_jobs", "run_jobs"]

T = TypeVar("T")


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


def _read(job: Job) -> np.ndarray:
    if job.error is not None:
        raise _Skip(job.error)
    return read_image(job.path)


def _write(job: Job, image: np.ndarray, result: GlareResult) -> dict[str, Any]:
    write_image(job.mask_out, result.mask.astype("uint8") * 255)
    if job.overlay_out is not None:
        write_image(job.overlay_out, overlay(image, result.mask))
    return {"path": str(job.path), **result.to_dict()}


class _Skip(Exception):
    """An input that was known bad before reading (missing file, empty folder)."""


def _error_message(exc: BaseException) -> str:
    return exc.reason if isinstance(exc, ImageReadError) else str(exc)


_EXPECTED = (_Skip, ImageReadError, GlareDetError, ValueError, OSError)


def run_jobs(
    jobs: list[Job],
    detector: GlareDetector,
    jsonl: IO[str] | None = None,
    progress: bool = False,
    workers: int = 2,
) -> tuple[int, int]:
    """Run every job; write one JSON line per input, in input order; returns ``(ok, failed)``.

    Decoding runs ``workers`` images ahead and writing runs behind, in a pool of threads,
    while the detector works on the current image (OpenCV and Pillow release the GIL), so
    a folder goes at the detector's pace. ``workers=0`` does everything in this thread.
    """
    from tqdm import tqdm

    ok = failed = 0
    bar = tqdm(total=len(jobs), desc="detecting", unit="img", disable=not progress, file=sys.stderr)

    def emit(rec: dict[str, Any]) -> None:
        nonlocal ok, failed
        if "error" in rec:
            failed += 1
            bar.clear()
            print(f"glaredet: error: {rec['path']}: {rec['error']}", file=sys.stderr)
        else:
            ok += 1
        if jsonl is not None:
            jsonl.write(json.dumps(rec) + "\n")
            jsonl.flush()
        bar.update(1)
        bar.set_postfix(failed=failed)

    def outcome(job: Job, fut: Future[dict[str, Any]]) -> dict[str, Any]:
        try:
            return fut.result()
        except _EXPECTED as exc:
            return {"path": str(job.path), "error": _error_message(exc)}

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        run = pool.submit if workers > 0 else _now
        reads: deque[Future[np.ndarray]] = deque()
        writes: deque[tuple[Job, Future[dict[str, Any]]]] = deque()
        ahead = max(1, workers)
        for i, job in enumerate(jobs):
            while len(reads) <= ahead and i + len(reads) < len(jobs):
                reads.append(run(_read, jobs[i + len(reads)]))
            fut = reads.popleft()
            try:
                image = fut.result()
                result = detector.detect(image)
                writes.append((job, run(_write, job, image, result)))
            except _EXPECTED as exc:
                writes.append((job, _failed(exc)))
            while writes and writes[0][1].done():
                emit(outcome(*writes.popleft()))
        while writes:
            emit(outcome(*writes.popleft()))
    bar.close()
    return ok, failed


def _now(fn: Callable[..., T], *args: Any) -> Future[T]:
    """Run ``fn`` at once and wrap its outcome in a finished future (no worker threads)."""
    fut: Future[T] = Future()
    try:
        fut.set_result(fn(*args))
    except BaseException as exc:
        fut.set_exception(exc)
    return fut


def _failed(exc: BaseException) -> Future[Any]:
    fut: Future[Any] = Future()
    fut.set_exception(exc)
    return fut
