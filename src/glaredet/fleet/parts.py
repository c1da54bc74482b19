"""A fleet job's output: a folder of Parquet files that pandas, pyarrow, DuckDB or Spark
read as one table (``pd.read_parquet("OUT.parquet")``).

Each unit's rows are one file, ``part-<unit key>.parquet``, written whole to a temporary
name and renamed: a file there is a unit done, so a rerun skips it. ``_fleet.json`` (a name
that readers skip) records the model the rows came from; a rerun with another model is
refused rather than mixed in.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from glaredet.errors import GlareDetError
from glaredet.io import atomic_open, write_json

__all__ = ["FleetOutputError", "check_job", "done_units", "schema", "write_part"]

_JOB = "_fleet.json"


class FleetOutputError(GlareDetError):
    """An output folder that cannot take this job's rows."""


def schema() -> Any:
    """The Parquet schema of a fleet table (one row per frame)."""
    import pyarrow as pa

    region = pa.struct([(k, pa.int32()) for k in ("x", "y", "width", "height", "area")])
    return pa.schema([
        ("path", pa.string()),
        ("frame", pa.int64()),
        ("time_s", pa.float64()),
        ("topic", pa.string()),
        ("stamp_ns", pa.int64()),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("has_glare", pa.bool_()),
        ("score", pa.float32()),
        ("glare_fraction", pa.float32()),
        ("threshold", pa.float32()),
        ("regions", pa.list_(region)),
        ("mask_path", pa.string()),
        ("model", pa.string()),
        ("model_version", pa.string()),
        ("error", pa.string()),
        ("unit", pa.string()),
    ])  # fmt: skip


def _value(row: dict[str, Any], column: str) -> Any:
    """A result row's value as the table holds it: null for what an error row lacks."""
    v = row[column]
    failed = bool(row["error"]) and row["width"] == 0
    if column in ("has_glare", "score", "glare_fraction", "threshold", "width", "height"):
        if failed or (isinstance(v, float) and v != v):
            return None
    if column == "regions":
        return None if failed else json.loads(v)
    if column in ("time_s",) and isinstance(v, float) and v != v:
        return None
    if column in ("topic", "mask_path", "error") and v == "":
        return None
    if column == "stamp_ns" and v < 0:
        return None
    return v


def write_part(
    out: Path, key: str, rows: Sequence[dict[str, Any]], model: str, version: str
) -> Path:
    """Write one unit's result rows (sorted by topic and frame) as its part file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    ordered = sorted(rows, key=lambda r: (r["topic"], r["frame"]))
    columns: dict[str, list[Any]] = {}
    for field in schema():
        if field.name == "model":
            columns["model"] = [model] * len(ordered)
        elif field.name == "model_version":
            columns["model_version"] = [version] * len(ordered)
        else:
            columns[field.name] = [_value(r, field.name) for r in ordered]
    table = pa.Table.from_pydict(columns, schema=schema())
    target = out / f"part-{key}.parquet"
    with atomic_open(target, "wb") as f:
        pq.write_table(table, f)
    return target


def done_units(out: Path) -> set[str]:
    """The unit keys whose part files are in ``out``."""
    if not out.is_dir():
        return set()
    return {p.name[len("part-") : -len(".parquet")] for p in out.glob("part-*.parquet")}


def check_job(out: Path, model: str, version: str, masks: str | None = None) -> None:
    """Make ``out`` this job's folder, or refuse one that holds another job's rows (another
    model, or masks written elsewhere or not at all)."""
    if out.exists() and not out.is_dir():
        raise FleetOutputError(f"{out}: is a file; a fleet job writes a folder of Parquet parts")
    job = out / _JOB
    this = {"model": model, "model_version": version, "masks": masks}
    if job.exists():
        try:
            was = json.loads(job.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise FleetOutputError(
                f"{job}: unreadable ({exc}); remove it or use another --out"
            ) from None
        for left in out.glob(".part-*.tmp"):  # a killed run's unfinished part
            left.unlink(missing_ok=True)
        differs = [k for k in this if was.get(k) != this[k]]
        if differs:
            k = differs[0]
            raise FleetOutputError(
                f"{out}: holds rows made with {k} {was.get(k)!r}, not {this[k]!r}; "
                "give another --out (or remove it to start again)"
            )
        return
    if out.is_dir() and any(out.iterdir()):
        raise FleetOutputError(f"{out}: a folder that is not a fleet job's; give another --out")
    out.mkdir(parents=True, exist_ok=True)
    write_json(job, this)
