"""Per-image segmentation metrics and their summaries (docs/DESIGN.md, Evaluation)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["Counts", "counts", "frames_flagged", "scores", "summarize"]

METRICS = ("precision", "recall", "f1", "accuracy", "iou")


@dataclass(frozen=True)
class Counts:
    """Confusion counts of one image (glare is the positive class)."""

    tp: int
    fp: int
    fn: int
    tn: int

    def to_dict(self) -> dict[str, int]:
        return asdict(self)


def counts(pred: np.ndarray, truth: np.ndarray) -> Counts:
    """Confusion counts of two ``(H, W) bool`` masks of the same shape."""
    p = np.asarray(pred, bool)
    t = np.asarray(truth, bool)
    if p.shape != t.shape:
        raise ValueError(f"prediction {p.shape} and truth {t.shape} differ in shape")
    tp = int(np.count_nonzero(p & t))
    fp = int(np.count_nonzero(p)) - tp
    fn = int(np.count_nonzero(t)) - tp
    return Counts(tp, fp, fn, int(p.size) - tp - fp - fn)


def scores(c: Counts) -> dict[str, float]:
    """Precision, recall, F1, accuracy, IoU of one image.

    With an empty prediction precision = 0; F1 = 0 where precision + recall = 0; recall =
    0 where the truth is empty; IoU = 0 where the union is empty.
    """
    pp = c.tp + c.fp
    ap = c.tp + c.fn
    precision = c.tp / pp if pp else 0.0
    recall = c.tp / ap if ap else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    total = c.tp + c.fp + c.fn + c.tn
    accuracy = (c.tp + c.tn) / total if total else 0.0
    union = c.tp + c.fp + c.fn
    iou = c.tp / union if union else 0.0
    return {"precision": precision, "recall": recall, "f1": f1, "accuracy": accuracy, "iou": iou}


def summarize(records: list[dict[str, Any]], key: str | None = None) -> dict[str, Any]:
    """Mean and std (population, over images) of each metric, pooled P/R/F1/IoU, fold stds.

    ``records`` are per-image dicts holding the metrics and ``tp, fp, fn, tn`` (directly or
    under ``key``) and optionally ``fold``.
    """
    rows = [r[key] if key else r for r in records]
    out: dict[str, Any] = {"images": len(rows)}
    for m in METRICS:
        v = np.asarray([r[m] for r in rows], np.float64)
        out[m] = float(v.mean()) if v.size else 0.0
        out[f"{m}_std"] = float(v.std()) if v.size else 0.0
    if rows and all("tp" in r for r in rows):
        tot = Counts(*(sum(int(r[k]) for r in rows) for k in ("tp", "fp", "fn", "tn")))
        pooled = scores(tot)
        for m in ("precision", "recall", "f1", "iou"):
            out[f"pooled_{m}"] = pooled[m]
    folds = sorted({r["fold"] for r in records if "fold" in r})
    if len(folds) > 1:
        for m in ("f1", "iou"):
            means = [
                np.mean(
                    [row[m] for rec, row in zip(records, rows, strict=True) if rec.get("fold") == f]
                )
                for f in folds
            ]
            out[f"{m}_fold_std"] = float(np.std(means))
    return out


def frames_flagged(images: Sequence[Mapping[str, Any]], rule: str = "default") -> float:
    """Share of the per-image records whose mask is not empty under ``rule`` (every test
    image of the dataset holds glare, so this is the frame-level detection rate)."""
    recs = [r if rule == "default" else r[rule] for r in images]
    recs = [r for r in recs if "tp" in r]
    return sum(r["tp"] + r["fp"] > 0 for r in recs) / len(recs) if recs else float("nan")
