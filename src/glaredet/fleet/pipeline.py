"""``glaredet fleet``: glare over many files on Ray Data.

The job (:func:`detect_dataset`):

1. the driver plans the units (:mod:`glaredet.fleet.units`) and drops those whose part
   files are already in the output (a rerun resumes);
2. Ray Data reads them in parallel tasks (``flat_map`` over :func:`decode_unit`, half a
   CPU each), so decoding never waits for inference;
3. an actor pool runs :class:`FrameDetector`, one model per actor, each with
   ``threads`` inference threads (by default one actor a core, of one thread);
4. the driver gathers each unit's rows (small: no images) and writes its part file
   atomically when the unit's end marker and all its rows have arrived.

A bad file is a row with its error, never a failed job. ``address=None`` starts Ray on
this machine (``ray.init()``); ``"auto"`` or ``ray://...`` joins a cluster.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from glaredet.cli.common import model_location
from glaredet.errors import MissingExtraError
from glaredet.fleet.decode import decode_unit
from glaredet.fleet.detect import RESULT_COLUMNS, FrameDetector
from glaredet.fleet.parts import check_job, done_units, write_part
from glaredet.fleet.units import Unit, plan_units
from glaredet.modelio import model_version
from glaredet.stopping import requested

__all__ = ["FleetSummary", "detect_dataset"]

DECODE_CPUS = 0.5
IMAGES_PER_TASK = 64


@dataclass
class FleetSummary:
    """What :func:`detect_dataset` did: units planned, skipped (done before), written now;
    frames and error rows written now."""

    units: int = 0
    skipped: int = 0
    written: int = 0
    frames: int = 0
    errors: int = 0
    actors: int = 0
    threads: int = 0
    parts: list[str] = field(default_factory=list)
    first_part_s: float = 0.0
    seconds: float = 0.0
    frames_after_first: int = 0
    interrupted: bool = False

    @property
    def steady_fps(self) -> float:
        """Frames a second once the first part was written (Ray's start and the actors'
        model loading left out): the rate a long job runs at."""
        span = self.seconds - self.first_part_s
        return self.frames_after_first / span if span > 0 else 0.0

    def to_text(self) -> str:
        text = (
            f"{self.units} input unit(s): {self.skipped} done before, {self.written} now "
            f"({self.frames} frame(s), {self.errors} error row(s)) on {self.actors} actor(s) "
            f"x {self.threads} thread(s)"
        )
        return text + ("; stopped by the user (run it again to resume)" if self.interrupted else "")


def _ray() -> Any:
    try:
        import ray
        import ray.data
    except ImportError:
        raise MissingExtraError("glaredet fleet", "fleet") from None
    return ray


def _start(ray: Any, address: str | None, cpus: int | None) -> None:
    if ray.is_initialized():
        return
    # Ray's C++ core's notes stay off the user's stderr
    os.environ.setdefault("RAY_BACKEND_LOG_LEVEL", "fatal")
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                              "logging_level": logging.WARNING}  # fmt: skip
    if address is None:
        kwargs["num_cpus"] = cpus
    ray.init(address=address, **kwargs)


def _plan_workers(ray: Any, actors: int | None, threads: int | None) -> tuple[int, int, float]:
    """(actors, threads per actor, logical CPUs per actor): actors x threads = the
    cluster's cores (by default one thread an actor: on 2 cores, two actors of one thread
    made 1.5x the frames/s of one of two, ``benchmarks/bench_fleet.py``), and half a
    core per node left to the decoding tasks."""
    cpus = int(ray.cluster_resources().get("CPU", 1))
    nodes = max(1, sum(1 for n in ray.nodes() if n.get("Alive")))
    n = actors or max(1, cpus // (threads or 1))
    t = threads or max(1, cpus // n)
    share = max(0.1, min(float(t), (cpus - DECODE_CPUS * nodes) / n))
    return n, t, share


def _blocks(todo: list[Unit], ray: Any) -> int:
    """Decoding tasks: a video segment or log each; images in groups of up to
    :data:`IMAGES_PER_TASK`, at least four tasks a CPU while there are inputs for them
    (a task costs Ray some milliseconds of its own: one an image would cost more than
    decoding it)."""
    heavy = sum(1 for u in todo if u.kind in ("video", "log"))
    light = len(todo) - heavy
    cpus = int(ray.cluster_resources().get("CPU", 1))
    return max(1, min(len(todo), max(4 * cpus, heavy + -(-light // IMAGES_PER_TASK))))


def _decode_rows(item: dict[str, Any], max_pixels: int | None) -> Any:
    """The unit's rows with each image as bytes and its shape (``pixels``, ``rows``,
    ``cols``): Ray moves a bytes column as it is, with no conversion of arrays of varying
    shapes to Arrow's tensor type."""
    for row in decode_unit(Unit(**item), max_pixels):
        image = row.pop("image")
        row["rows"], row["cols"] = image.shape[:2]
        row["pixels"] = image.tobytes()
        yield row


def detect_dataset(
    inputs: Sequence[str],
    out: str | os.PathLike[str],
    model: str = "default",
    backend: str = "auto",
    stride: int = 1,
    masks: str | os.PathLike[str] | None = None,
    address: str | None = None,
    actors: int | None = None,
    threads: int | None = None,
    cpus: int | None = None,
    batch_size: int = 8,
    max_pixels: int | None = None,
    progress: bool = False,
) -> FleetSummary:
    """Detect glare in every frame of ``inputs`` and write the Parquet folder ``out``.

    Args:
        inputs: files, folders, globs, ``.csv`` / ``.parquet`` listings (a ``path``
            column); images, videos (every ``stride``-th frame) and robot logs.
        out: the output folder of Parquet parts (resumed when it is this job's).
        masks: a folder for each frame's mask PNG (its path in ``mask_path``).
        address: None: Ray on this machine; ``"auto"`` or an address: a cluster.
        actors, threads: the actor pool's size and each actor's inference threads.
        cpus: the CPUs of a local Ray (None: all).

    Raises:
        FleetOutputError: ``out`` holds another model's rows, or is not a fleet folder.
        MissingExtraError: Ray is not installed (``pip install 'glaredet[fleet]'``).
    """
    import time

    t0 = time.perf_counter()
    ray = _ray()
    out = Path(out)
    version = model_version(model_location(model))
    masks = None if masks is None else os.path.abspath(masks)
    check_job(out, model, version, masks)
    units = plan_units(inputs, stride)
    done = done_units(out)
    todo = [u for u in units if u.key not in done]
    summary = FleetSummary(units=len(units), skipped=len(units) - len(todo))
    if not todo:
        return summary
    _start(ray, address, cpus)
    n, t, share = _plan_workers(ray, actors, threads)
    summary.actors, summary.threads = n, t
    ds = _pipeline(ray, todo, model, backend, masks, max_pixels, batch_size, (n, t, share))
    _gather(ds, out, model, version, summary, t0, len(todo), progress)
    summary.seconds = time.perf_counter() - t0
    return summary


def _pipeline(
    ray: Any,
    todo: list[Unit],
    model: str,
    backend: str,
    masks: str | None,
    max_pixels: int | None,
    batch_size: int,
    workers: tuple[int, int, float],
) -> Any:
    """The Ray Data pipeline: decoding tasks, then the actor pool of detectors."""
    n, t, share = workers
    for name in ("ray", "ray.data"):  # Ray Data's progress lines and notes: ours instead
        logging.getLogger(name).setLevel(logging.ERROR)
    ctx = ray.data.DataContext.get_current()
    ctx.enable_progress_bars = False
    ctx.print_on_execution_start = False
    ds = ray.data.from_items([u.to_dict() for u in todo], override_num_blocks=_blocks(todo, ray))
    ds = ds.flat_map(_decode_rows, fn_kwargs={"max_pixels": max_pixels}, num_cpus=DECODE_CPUS)
    return ds.map_batches(
        FrameDetector,
        fn_constructor_kwargs={"model": model, "backend": backend, "threads": t, "masks": masks},
        compute=ray.data.ActorPoolStrategy(size=n),
        num_cpus=share,
        batch_size=batch_size,
        batch_format="numpy",
    )


def _gather(
    ds: Any,
    out: Path,
    model: str,
    version: str,
    summary: FleetSummary,
    t0: float,
    total: int,
    progress: bool,
) -> None:
    """Collect the result rows by unit and write each unit's part once all its rows are
    in (its end marker says how many); stop between batches when asked."""
    import time

    from tqdm import tqdm

    pending: dict[str, list[dict[str, Any]]] = {}
    expected: dict[str, int] = {}
    with tqdm(total=total, unit="input", disable=not progress) as bar:
        for batch in ds.iter_batches(batch_size=None, batch_format="numpy"):
            for i in range(len(batch["unit"])):
                row = {c: _plain(batch[c][i]) for c in RESULT_COLUMNS}
                key = row["unit"]
                if row["end"] >= 0:
                    expected[key] = row["end"]
                else:
                    pending.setdefault(key, []).append(row)
                if key in expected and len(pending.get(key, [])) == expected[key]:
                    rows = pending.pop(key, [])
                    del expected[key]
                    summary.parts.append(str(write_part(out, key, rows, model, version)))
                    _count(summary, rows, time.perf_counter() - t0)
                    bar.update(1)
            if requested() is not None:  # Ctrl-C, SIGTERM: the parts stay; a rerun resumes
                summary.interrupted = True
                return


def _count(summary: FleetSummary, rows: list[dict[str, Any]], elapsed: float) -> None:
    good = sum(1 for r in rows if not r["error"])
    summary.written += 1
    if summary.written == 1:
        summary.first_part_s = elapsed
    else:
        summary.frames_after_first += good
    summary.frames += good
    summary.errors += len(rows) - good


def _plain(v: Any) -> Any:
    """A numpy scalar as the Python value."""
    return v.item() if hasattr(v, "item") else v
