"""``glaredet fleet-summary``: what a fleet table says, per source.

A source is a video, a robot log's topic, or a folder of images. For each: frames, error
rows, the share of frames with glare, and the longest run of consecutive frames with
glare (in frames, and in seconds where the frames have times). :func:`plot_glare` draws
each video's and topic's share of glare over time as a PNG.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from glaredet.stream import GlareRuns

__all__ = ["SourceSummary", "plot_glare", "read_table", "summarize"]


@dataclass
class SourceSummary:
    """One source of a fleet table."""

    source: str
    kind: str  # "video", "log" or "images"
    frames: int
    errors: int
    glare_share: float
    longest_run_frames: int
    longest_run_s: float | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_text(self) -> str:
        run = f"{self.longest_run_frames} frame(s)"
        if self.longest_run_s is not None:
            run += f" ({self.longest_run_s:.1f} s)"
        bits = [
            f"{self.frames} frame(s)",
            f"glare in {self.glare_share:.1%}",
            f"longest glare {run}",
        ]
        if self.errors:
            bits.append(f"{self.errors} error(s)")
        return f"{self.source}: " + ", ".join(bits)


def read_table(path: str | os.PathLike[str]) -> Any:
    """The fleet table at ``path`` (a folder of parts, or one Parquet file) as pandas."""
    import pyarrow.parquet as pq

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such fleet table")
    return pq.read_table(p).to_pandas()


def _source(row: Any) -> tuple[str, str]:
    from glaredet.fleet.units import LOG_EXTENSIONS, VIDEO_EXTENSIONS

    ext = Path(row.path).suffix.lower()
    if ext in LOG_EXTENSIONS:
        return f"{row.path} {row.topic or ''}".strip(), "log"
    if ext in VIDEO_EXTENSIONS:
        return str(row.path), "video"
    return str(Path(row.path).parent), "images"


def summarize(table: Any) -> list[SourceSummary]:
    """Per source, in name order (``table``: a fleet table as pandas)."""
    import pandas as pd

    groups: dict[tuple[str, str], list[Any]] = {}
    for row in table.itertuples(index=False):
        groups.setdefault(_source(row), []).append(row)
    out = []
    for (source, kind), rows in sorted(groups.items()):
        rows.sort(key=lambda r: (r.frame, r.path))
        good = [r for r in rows if r.error is None or pd.isna(r.error)]
        flags = [bool(r.has_glare) for r in good]
        times = [None if pd.isna(r.time_s) else float(r.time_s) for r in good]
        runs = GlareRuns()
        for on, t in zip(flags, times, strict=True):
            runs.add(on, t)
        runs.finish()
        out.append(
            SourceSummary(
                source=source,
                kind=kind,
                frames=len(good),
                errors=len(rows) - len(good),
                glare_share=sum(flags) / len(flags) if flags else 0.0,
                longest_run_frames=runs.longest_frames,
                longest_run_s=None if kind == "images" else runs.longest_frames_span,
            )
        )
    return out


def plot_glare(table: Any, path: str | os.PathLike[str], bins: int = 60) -> int:
    """Draw each video's and log topic's share of glare over time (``bins`` bins a
    source) into the PNG ``path``; returns the number of curves (0: nothing drawn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    curves = []
    for (source, kind), rows in sorted(_timed(table).items()):
        t = np.asarray([r[0] for r in rows])
        g = np.asarray([r[1] for r in rows], float)
        edges = np.linspace(t.min(), t.max() + 1e-9, min(bins, len(t)) + 1)
        which = np.clip(np.digitize(t, edges) - 1, 0, len(edges) - 2)
        share = np.bincount(which, g, len(edges) - 1) / np.maximum(
            np.bincount(which, None, len(edges) - 1), 1
        )
        curves.append((source, kind, (edges[:-1] + edges[1:]) / 2, share))
    if not curves:
        return 0
    fig, axes = plt.subplots(len(curves), 1, figsize=(8, 1.6 * len(curves) + 0.6), squeeze=False)
    for ax, (source, _, x, share) in zip(axes[:, 0], curves, strict=True):
        ax.fill_between(x, share, step="mid", color="#e8a33d")
        ax.set_ylim(0, 1)
        ax.set_ylabel("glare")
        ax.set_title(source if len(source) < 80 else "..." + source[-77:], fontsize=8, loc="left")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    from glaredet.io import atomic_open

    with atomic_open(path, "wb") as f:
        fig.savefig(f, format="png", dpi=100)
    plt.close(fig)
    return len(curves)


def _timed(table: Any) -> dict[tuple[str, str], list[tuple[float, bool]]]:
    import pandas as pd

    out: dict[tuple[str, str], list[tuple[float, bool]]] = {}
    for row in table.itertuples(index=False):
        src = _source(row)
        if (
            src[1] == "images"
            or pd.isna(row.time_s)
            or (row.error is not None and not pd.isna(row.error))
        ):
            continue
        out.setdefault(src, []).append((float(row.time_s), bool(row.has_glare)))
    return out
