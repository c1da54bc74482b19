"""The detection step of a fleet job: one model per worker, a batch of frame rows in,
result rows out (no images). Plain Python: Ray's actor pool holds one
:class:`FrameDetector` per actor, and the tests call it directly.

Result columns: ``unit``, ``path``, ``frame``, ``time_s``, ``topic``, ``stamp_ns``,
``width``, ``height``, ``has_glare``, ``score`` (NaN without a frame score),
``glare_fraction``, ``threshold``, ``regions`` (JSON: a list of ``{"x", "y", "width",
"height", "area"}``), ``mask_path`` ("" without masks), ``error``, ``end``. An error row
keeps its error and has ``width`` 0 and NaN values; a frame whose detection fails gets
its own error, and the batch goes on.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RESULT_COLUMNS", "FrameDetector", "mask_name"]

RESULT_COLUMNS = (
    "unit", "path", "frame", "time_s", "topic", "stamp_ns", "width", "height", "has_glare",
    "score", "glare_fraction", "threshold", "regions", "mask_path", "error", "end",
)  # fmt: skip


def mask_name(masks: Path, unit: str, path: str, topic: str, frame: int) -> Path:
    """Where a frame's mask PNG goes: ``MASKS/<file stem>-<unit>/<topic>_<frame>.png``."""
    folder = f"{Path(path).stem}-{unit[:10]}"
    name = re.sub(r"[^A-Za-z0-9]+", "_", topic).strip("_")
    return masks / folder / f"{name + '_' if name else ''}{frame:06d}.png"


def _unpacked(row: dict[str, Any]) -> dict[str, Any]:
    if "pixels" in row:
        shape = (int(row.pop("rows")), int(row.pop("cols")), 3)
        row["image"] = np.frombuffer(row.pop("pixels"), np.uint8).reshape(shape)
    return row


class FrameDetector:
    """Detect glare in batches of decoded rows (:mod:`glaredet.fleet.decode`).

    Args:
        model: a shipped model's name, a model folder or an ``.onnx`` file.
        backend: ``"auto"``, ``"onnxruntime"`` or ``"torch"``.
        threads: inference threads of this worker.
        masks: a folder for mask PNGs, or None.
    """

    def __init__(
        self, model: str, backend: str = "auto", threads: int = 1, masks: str | None = None
    ) -> None:
        from glaredet.cli.common import model_location
        from glaredet.detector import GlareDetector

        self.detector = GlareDetector.load(model_location(model), backend, threads)
        self.masks = Path(masks) if masks else None

    def __call__(self, batch: dict[str, Any]) -> dict[str, Any]:
        """Columns of decoded rows in, :data:`RESULT_COLUMNS` out. Each row's image is
        its ``image`` column, or ``pixels`` (its bytes) with ``rows`` and ``cols``."""
        n = len(batch["unit"])
        rows = [self._one(_unpacked({k: batch[k][i] for k in batch})) for i in range(n)]
        return {c: np.asarray([r[c] for r in rows]) for c in RESULT_COLUMNS}

    def _one(self, row: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {
            "unit": str(row["unit"]), "path": str(row["path"]), "frame": int(row["frame"]),
            "time_s": float(row["time_s"]), "topic": str(row["topic"]),
            "stamp_ns": int(row["stamp_ns"]), "width": 0, "height": 0, "has_glare": False,
            "score": math.nan, "glare_fraction": math.nan, "threshold": math.nan,
            "regions": "[]", "mask_path": "", "error": str(row["error"]), "end": int(row["end"]),
        }  # fmt: skip
        image = np.asarray(row["image"], np.uint8)
        if out["end"] >= 0 or out["error"] or image.size == 0:
            return out
        try:
            r = self.detector.detect(image)
        except Exception as exc:  # one frame, one fate
            from glaredet.batch import error_message

            out["error"] = error_message(exc)
            return out
        h, w = image.shape[:2]
        keys = ("x", "y", "width", "height")
        boxes = [dict(zip(keys, g.bbox, strict=True)) | {"area": g.area} for g in r.regions]
        out.update(
            width=w,
            height=h,
            has_glare=bool(r.has_glare),
            score=math.nan if r.score is None else float(r.score),
            glare_fraction=float(r.glare_fraction),
            threshold=float(r.threshold),
            regions=json.dumps(boxes),
        )
        if self.masks is not None:
            from glaredet.io import write_image

            target = mask_name(self.masks, out["unit"], out["path"], out["topic"], out["frame"])
            target.parent.mkdir(parents=True, exist_ok=True)
            write_image(target, np.where(r.mask, 255, 0).astype(np.uint8))
            out["mask_path"] = str(target)
        return out
