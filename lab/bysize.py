"""Per-image metrics by the size of the glare: how well small and large glare is found.

Reads stored cross-validation files (``python -m lab cv`` / ``cv-ensemble`` output: an
``images`` list of per-image records with ``tp, fp, fn, tn`` at the mask's native
resolution and the same under each decision rule's key) and groups the images by the
share of the frame their ground-truth glare covers. Nothing is recomputed from images:
the table and the figure follow from the records alone.
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.errors import ResultsError
from glaredet.io import atomic_open
from glaredet.metrics import frames_flagged

__all__ = [
    "BINS",
    "RULE_NAMES",
    "glare_share",
    "load_records",
    "size_figure",
    "size_rows",
    "size_table",
]

# bin edges of the ground-truth glare share of the frame (the last bin is closed)
BINS = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0)
# the decision rules shown, as stored in the CV files: Otsu + the out-of-fold floor, and the
# shipped rule (that floor and the white-clipping checks chosen at it; the shipped default
# also grows its found regions, default_white_cv_floor_grow, which not every CV file holds)
RULE_NAMES = {"cv_floor": "Otsu + floor", "default_white_cv_floor": "shipped rule"}
METRICS = ("f1", "precision", "recall")


def load_records(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The per-image records of one stored CV file; :class:`ResultsError` if it has none
    or they lack a rule of :data:`RULE_NAMES`."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ResultsError(f"{path}: cannot read a CV results file ({e})") from e
    images = doc.get("images") if isinstance(doc, dict) else None
    if not images:
        raise ResultsError(
            f"{path}: no per-image records ('images'); is it a python -m lab cv file?"
        )
    lacking = [rule for rule in RULE_NAMES if any(rule not in r for r in images)]
    if lacking:
        raise ResultsError(
            f"{path}: records without {lacking[0]!r} results (a file from before the "
            "out-of-fold floor); rerun its cv / cv-ensemble command with this version"
        )
    return list(images)


def glare_share(record: Mapping[str, Any]) -> float:
    """Share of the frame (in [0, 1]) that the ground truth marks as glare."""
    total = sum(int(record[k]) for k in ("tp", "fp", "fn", "tn"))
    return (int(record["tp"]) + int(record["fn"])) / total if total else 0.0


def _bin_label(lo: float, hi: float) -> str:
    return f"{lo:.0%}-{hi:.0%}"


def size_rows(
    records: Sequence[Mapping[str, Any]], rule: str, bins: Sequence[float] = BINS
) -> list[dict[str, Any]]:
    """One row per bin of the glare share: ``bin`` (label), ``images``, the per-image mean
    ``f1``, ``precision``, ``recall`` under ``rule`` (a key of the records) and ``flagged``
    (the share of those images whose mask is not empty). Empty bins have ``images`` 0 and
    NaN metrics. :class:`ResultsError` (naming the rule) if a record lacks it."""
    recs = list(records)
    shares = np.array([glare_share(r) for r in recs])
    missing = [r.get("id", "?") for r in recs if rule not in r]
    if missing:
        raise ResultsError(
            f"records have no {rule!r} results (first: {missing[0]}); rerun the CV with this "
            "version (files from before the out-of-fold floor lack it)"
        )
    rows = []
    for j, (lo, hi) in enumerate(itertools.pairwise(bins)):
        last = j == len(bins) - 2
        sel = np.flatnonzero((shares >= lo) & ((shares <= hi) if last else (shares < hi)))
        row: dict[str, Any] = {"bin": _bin_label(lo, hi), "images": int(sel.size)}
        for m in METRICS:
            v = [float(recs[i][rule][m]) for i in sel]
            row[m] = float(np.mean(v)) if v else float("nan")
        row["flagged"] = frames_flagged([recs[i] for i in sel], rule)
        rows.append(row)
    return rows


def size_table(models: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    """Markdown: per size bin, the images in it (each model's count, once if they agree),
    each model's F1 under Otsu + floor and under the shipped rule, and the share of frames
    the shipped rule flags."""
    names = list(models)
    rows = {(n, rule): size_rows(models[n], rule) for n in names for rule in RULE_NAMES}
    head = (
        "| glare share of the frame | images | "
        + " | ".join(
            f"{n}: F1 Otsu + floor (P / R) | {n}: F1 shipped rule, frames flagged" for n in names
        )
        + " |"
    )
    lines = [head, "|" + "---|" * (2 + 2 * len(names))]
    first = rows[(names[0], "cv_floor")]
    for j, r0 in enumerate(first):
        # the image counts of the models, once if they agree (files of one protocol)
        counts = list(dict.fromkeys(str(rows[(n, "cv_floor")][j]["images"]) for n in names))
        cells = [r0["bin"], " / ".join(counts)]
        for n in names:
            a, b = rows[(n, "cv_floor")][j], rows[(n, "default_white_cv_floor")][j]
            if not a["images"]:
                cells += ["—", "—"]
                continue
            cells.append(f"{a['f1']:.3f} ({a['precision']:.3f} / {a['recall']:.3f})")
            cells.append(f"{b['f1']:.3f}, {b['flagged']:.0%}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def size_figure(
    models: Mapping[str, Sequence[Mapping[str, Any]]], out_path: str | os.PathLike[str]
) -> Path:
    """Three panels (F1, precision, recall under Otsu + floor) against the glare share of
    the frame (log axis): each image as a faint dot of the first model, each model's bin
    means as a line. Written atomically to ``out_path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(models)
    fig, axes = plt.subplots(1, len(METRICS), figsize=(13, 3.8), sharey=True)
    edges = np.array(BINS)
    mids = np.sqrt(np.maximum(edges[:-1], 1e-3) * edges[1:])  # geometric bin centres
    first = models[names[0]]
    shares = np.array([max(glare_share(r), 1e-3) for r in first])
    for ax, m in zip(axes, METRICS, strict=True):
        ax.scatter(
            shares,
            [r["cv_floor"][m] for r in first],
            s=8,
            alpha=0.25,
            color="#777777",
            label=f"{names[0]}, one image",
        )
        for n in names:
            rows = size_rows(models[n], "cv_floor")
            ax.plot(mids, [r[m] for r in rows], marker="o", label=f"{n}, bin mean")
        ax.set_xscale("log")
        ax.set_xlim(1e-3, 1.0)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("ground-truth glare share of the frame")
        ax.set_title(f"per-image {m}, Otsu + floor")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"out of fold, {len(first)} images")
    axes[0].legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(out, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return out
