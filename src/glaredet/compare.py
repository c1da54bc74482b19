"""Paired comparison of two cross-validation results, image by image.

Two CV results score the same test images, so the fair question is paired: on how many
images is B better than A, by how much on average, and is that more than the noise? For
each decision rule both results hold, :func:`compare` gives the mean per-image metric of
each, the mean of the differences (B - A) with its standard error, the wins, losses and
ties, and the mean difference per fold.

A result is a CV file (``results/<dir>/<combo>.json``: its ``images`` records hold the
shipped rule at the top level and the other rules under their names) or a folder of
fold records (``results/<dir>/parts/<combo>/``: ``fold_<k>.json``, scored with each
fold's own tuned decision, rule ``"fold"``), so that a CV that ran only some folds can be
compared on those.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from glaredet.errors import GlareDetError
from glaredet.report import RULES

__all__ = ["METRICS", "Comparison", "compare", "load_records", "markdown"]

METRICS = ("f1", "precision", "recall", "iou", "accuracy")
# The rules a CV file's records may hold besides the shipped one (top level, "default").
_NESTED_RULES = RULES[1:]


def load_records(path: str | os.PathLike[str]) -> dict[str, dict[str, dict[str, Any]]]:
    """``{rule: {image id: record}}`` of a CV file or a folder of fold records."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("fold_*.json"))
        if not files:
            raise GlareDetError(f"{p}: no fold_<k>.json records; pass a CV file or parts folder")
        fold: dict[str, dict[str, Any]] = {}
        for f in files:
            doc = _read(f)
            for r in doc.get("images", []):
                # the file's fold: records stored before 2026-12-14 say 0 in every file
                fold[r["id"]] = {**r, "fold": doc.get("fold", r.get("fold"))}
        return {"fold": fold}
    doc = _read(p)
    images = doc.get("images")
    if not isinstance(images, list) or not images:
        raise GlareDetError(f"{p}: no per-image records ('images'); is it a CV result?")
    out: dict[str, dict[str, dict[str, Any]]] = {"default": {r["id"]: r for r in images}}
    for rule in _NESTED_RULES:
        if all(rule in r for r in images):
            out[rule] = {r["id"]: {"fold": r["fold"], **r[rule]} for r in images}
    return out


def _read(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise GlareDetError(f"{path}: no such result file") from None
    except (OSError, ValueError) as exc:
        raise GlareDetError(f"{path}: unreadable result ({exc})") from exc
    if not isinstance(doc, dict):
        raise GlareDetError(f"{path}: not a CV result (expected a JSON object)")
    return doc


@dataclass(frozen=True)
class Comparison:
    """B against A under one rule, over the ``n`` images both scored.

    ``mean_diff`` is the mean of B - A per image and ``se`` its standard error (std of the
    differences / sqrt(n), 0 for n = 1); ``per_fold`` maps each fold to its mean
    difference; ``wins`` counts images where B is higher by more than ``1e-9``."""

    rule: str
    metric: str
    n: int
    mean_a: float
    mean_b: float
    mean_diff: float
    se: float
    wins: int
    losses: int
    ties: int
    per_fold: dict[int, float]


def compare(
    a: str | os.PathLike[str], b: str | os.PathLike[str], metric: str = "f1"
) -> list[Comparison]:
    """One :class:`Comparison` per rule that both results hold (in a fixed order)."""
    if metric not in METRICS:
        raise GlareDetError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
    ra, rb = load_records(a), load_records(b)
    rules = [r for r in ("default", *_NESTED_RULES, "fold") if r in ra and r in rb]
    if not rules:
        raise GlareDetError(
            f"{a} and {b} share no decision rule: compare two CV files, or two folders of "
            "fold records (a CV's are in results/<dir>/parts/<combo>/)"
        )
    out = []
    for rule in rules:
        xa, xb = ra[rule], rb[rule]
        ids = sorted(set(xa) & set(xb))
        if not ids:
            raise GlareDetError(f"{a} and {b} share no test image")
        out.append(_paired(rule, metric, [xa[i] for i in ids], [xb[i] for i in ids]))
    return out


def _paired(
    rule: str, metric: str, ra: list[dict[str, Any]], rb: list[dict[str, Any]]
) -> Comparison:
    va = [float(r[metric]) for r in ra]
    vb = [float(r[metric]) for r in rb]
    d = [y - x for x, y in zip(va, vb, strict=True)]
    n = len(d)
    mean = sum(d) / n
    var = sum((x - mean) ** 2 for x in d) / (n - 1) if n > 1 else 0.0
    folds: dict[int, list[float]] = {}
    for r, x in zip(ra, d, strict=True):
        folds.setdefault(int(r["fold"]), []).append(x)
    return Comparison(
        rule=rule,
        metric=metric,
        n=n,
        mean_a=sum(va) / n,
        mean_b=sum(vb) / n,
        mean_diff=mean,
        se=math.sqrt(var / n),
        wins=sum(x > 1e-9 for x in d),
        losses=sum(x < -1e-9 for x in d),
        ties=sum(abs(x) <= 1e-9 for x in d),
        per_fold={k: sum(v) / len(v) for k, v in sorted(folds.items())},
    )


def markdown(rows: list[Comparison], a: str, b: str) -> str:
    """A Markdown table of :func:`compare`'s rows, A and B named in the header."""
    lines = [
        f"A = `{a}`, B = `{b}`; per-image {rows[0].metric if rows else 'f1'}, B - A",
        "",
        "| rule | images | A | B | B - A | std. error | B higher / lower / tied | B - A per fold |",
        "|---|---:|---:|---:|---:|---:|---|---|",
    ]
    for c in rows:
        folds = " ".join(f"{k}:{v:+.3f}" for k, v in c.per_fold.items())
        lines.append(
            f"| {c.rule} | {c.n} | {c.mean_a:.4f} | {c.mean_b:.4f} | {c.mean_diff:+.4f} | "
            f"{c.se:.4f} | {c.wins} / {c.losses} / {c.ties} | {folds} |"
        )
    return "\n".join(lines)
