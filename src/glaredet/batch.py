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
from glaredet.errors import GlareDetError, ImageReadError, OutputPathError
from glaredet.io import IMAGE_EXTENSIONS, read_image, write_image
from glaredet.stopping import requested
from glaredet.visualize import overlay

__all__ = ["Job", "check_outputs", "error_message", "expand_inputs", "plan_jobs", "run_jobs"]

T = TypeVar("T")


@dataclass(frozen=True)
class Job:
    """One input and its outputs. ``error`` is set for an input that cannot even be found."""

    path: Path
    mask_out: Path
    overlay_out: Path | None
    error: str | None = None


def expand_inputs(
    inputs: list[str], extensions: frozenset[str] = IMAGE_EXTENSIONS
) -> Iterator[tuple[Path, str | None]]:
    """Files, folders (recursive, files with ``extensions``) and globs -> ``(path, error or
    None)``."""
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(
                f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in extensions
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


def _unique_stems(pairs: list[tuple[Path, str | None]]) -> list[tuple[Path, str | None, str]]:
    """Each distinct input with an output stem no other input's shares: its own stem, or,
    where stems repeat, the stem plus a short hash of its path, lengthened (and at last
    numbered) until it is free. Unique by construction, whatever the inputs are named."""
    count: dict[str, int] = {}
    for p, _ in pairs:
        count[p.stem] = count.get(p.stem, 0) + 1
    used: set[str] = set()
    out, seen = [], set()
    wanted = [p for p, _ in pairs]
    plain = {p.stem for p in wanted if count[p.stem] == 1}
    for p, err in pairs:
        key = str(p.resolve()) if p.exists() else str(p)
        if key in seen:
            continue
        seen.add(key)
        digest = hashlib.sha1(key.encode()).hexdigest()
        stem = p.stem if count[p.stem] == 1 else f"{p.stem}_{digest[:6]}"
        n = 6
        while stem in used or (count[p.stem] > 1 and stem in plain):
            n += 2
            stem = f"{p.stem}_{digest[:n]}" if n <= len(digest) else f"{p.stem}_{digest}_{n}"
        used.add(stem)
        out.append((p, err, stem))
    return out


def plan_jobs(inputs: list[str], out_dir: Path, with_overlay: bool) -> list[Job]:
    """Name each input's outputs ``<stem>_mask.png`` / ``<stem>_overlay.jpg`` in ``out_dir``.

    Two inputs with the same stem get a short hash of their path added; the names are
    unique by construction (:func:`_unique_stems`), so no output overwrites another.

    Raises:
        OutputPathError: ``out_dir`` exists and is not a folder (before any input is read).
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputPathError(out_dir, "exists and is not a folder; give a folder for --out")
    jobs = []
    for p, err, stem in _unique_stems(list(expand_inputs(inputs))):
        overlay_out = out_dir / f"{stem}_overlay.jpg" if with_overlay else None
        jobs.append(Job(p, out_dir / f"{stem}_mask.png", overlay_out, err))
    return jobs


def check_outputs(jobs: list[Job], others: list[Path]) -> None:
    """Refuse a run whose outputs meet: ``others`` (a JSONL file) naming one of the jobs'
    outputs or an input, or two outputs with one path.

    Raises:
        OutputPathError: the first such path, before any input is read.
    """
    outputs = [q for j in jobs if j.error is None for q in (j.mask_out, j.overlay_out) if q]
    inputs = {j.path.resolve() for j in jobs if j.error is None}
    seen: set[Path] = set()
    for q in [*outputs, *others]:
        r = q.resolve()
        if r in seen:
            raise OutputPathError(q, "is also another output of this run; give another path")
        if r in inputs:
            raise OutputPathError(q, "is also an input of this run; give another path")
        seen.add(r)


def _read(job: Job, max_pixels: int | None = None) -> np.ndarray:
    if job.error is not None:
        raise _Skip(job.error)
    return read_image(job.path, max_pixels)


def _write(job: Job, image: np.ndarray, result: GlareResult) -> dict[str, Any]:
    write_image(job.mask_out, result.mask.astype("uint8") * 255)
    if job.overlay_out is not None:
        write_image(job.overlay_out, overlay(image, result.mask))
    return {"path": str(job.path), **result.to_dict()}


class _Skip(Exception):
    """An input that was known bad before reading (missing file, empty folder)."""


def error_message(exc: BaseException) -> str:
    """One line for an input's failure: the reason of a named error, else the exception's
    type and text (an unexpected failure of one input is still only that input's)."""
    if isinstance(exc, ImageReadError):
        return exc.reason
    if isinstance(exc, (_Skip, GlareDetError)):
        return str(exc)
    text = " ".join(str(exc).split()) or "no message"
    return f"unexpected {type(exc).__name__}: {text}"[:500]


# every failure of one input is that input's error record; only a stop (Ctrl-C, SIGTERM:
# KeyboardInterrupt, SystemExit) ends the run
_PER_INPUT = (Exception,)


def run_jobs(
    jobs: list[Job],
    detector: GlareDetector,
    jsonl: IO[str] | None = None,
    progress: bool = False,
    workers: int = 2,
    max_pixels: int | None = None,
) -> tuple[int, int]:
    """Run every job; write one JSON line per input, in input order; returns ``(ok, failed)``.
    An image over ``max_pixels`` (default :data:`glaredet.io.MAX_PIXELS`) is refused from
    its header, before it is decoded. A stop asked by a signal (:mod:`glaredet.stopping`)
    ends the run after the input in progress; the inputs not started are not counted.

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
            jsonl.write(json.dumps(rec, allow_nan=False) + "\n")
            jsonl.flush()
        bar.update(1)
        bar.set_postfix(failed=failed)

    def outcome(job: Job, fut: Future[dict[str, Any]]) -> dict[str, Any]:
        try:
            return fut.result()
        except _PER_INPUT as exc:
            return {"path": str(job.path), "error": error_message(exc)}

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        run = pool.submit if workers > 0 else _now
        reads: deque[Future[np.ndarray]] = deque()
        writes: deque[tuple[Job, Future[dict[str, Any]]]] = deque()
        ahead = max(1, workers)
        for i, job in enumerate(jobs):
            if requested() is not None:  # SIGINT/SIGTERM: the inputs so far are published
                break
            while len(reads) <= ahead and i + len(reads) < len(jobs):
                reads.append(run(_read, jobs[i + len(reads)], max_pixels))
            fut = reads.popleft()
            try:
                image = fut.result()
                result = detector.detect(image)
                writes.append((job, run(_write, job, image, result)))
            except _PER_INPUT as exc:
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
