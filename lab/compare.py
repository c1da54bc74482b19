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

The paired standard error counts the images' noise, not the training's: two trainings of
one recipe that differ only in the seed land apart by more than it on a few folds
(``docs/EXPERIMENTS.md``, "How far apart two seeds land"). :func:`seed_spread` therefore
sets one or more trainings of B against several trainings of the baseline A (its seeds):
the difference of their means, with a standard error from the spread between trainings.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from glaredet.errors import GlareDetError
from lab.report import RULES

__all__ = [
    "METRICS",
    "Comparison",
    "Records",
    "SeedSpread",
    "compare",
    "load_records",
    "markdown",
    "seed_markdown",
    "seed_spread",
    "seed_spread_records",
]

METRICS = ("f1", "precision", "recall", "iou", "accuracy")
# The rules a CV file's records may hold besides the shipped one (top level, "default").
_NESTED_RULES = RULES[1:]


# ``{rule: {image id: record}}``, as :func:`load_records` reads a result
Records = dict[str, dict[str, dict[str, Any]]]


def load_records(path: str | os.PathLike[str]) -> Records:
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


@dataclass(frozen=True)
class SeedSpread:
    """B's trainings against k >= 2 trainings of a baseline A (seeds), under one rule,
    over the ``n`` images that every one of them scored.

    ``a_means`` and ``b_means`` are each training's mean per-image metric, ``mean_a`` and
    ``mean_b`` their means. ``a_std`` is how far one training's mean lands from another's,
    estimated from the folds: each fold is trained on its own, so a training's mean over
    the images is a weighted sum of independent fold means, and its variance is
    ``sum_f (n_f / n)**2 * s**2``, where ``s**2`` is the variance (ddof 1) of A's
    fold means between trainings pooled over the folds (``(k - 1) * folds`` degrees of
    freedom, far more than the ``k - 1`` of the trainings' means alone, which with three
    seeds can agree or differ by luck; a rule chosen across the folds, such as the
    out-of-fold floor, couples them a little, and the estimate is then close rather than
    exact). ``b_std`` is the same for B (``nan`` for one
    training). ``diff`` is ``mean_b - mean_a`` and ``se`` its standard error over
    trainings: ``sqrt(a_std**2 / k + b_std**2 / m)`` for m >= 2 trainings of B, and
    ``a_std * sqrt(1/k + 1)`` for one (B taken to spread as A does). ``z`` is
    ``diff / se`` (``inf`` or ``nan`` when every training agrees exactly). ``per_fold``
    maps each fold to ``(lowest A, highest A, mean of B)``, each minus A's mean on that
    fold."""

    rule: str
    metric: str
    n: int
    a_means: tuple[float, ...]
    b_means: tuple[float, ...]
    mean_a: float
    mean_b: float
    a_std: float
    b_std: float
    diff: float
    se: float
    z: float
    per_fold: dict[int, tuple[float, float, float]]

    @property
    def within(self) -> bool:
        """Whether B's mean lies within A's range (lowest to highest training)."""
        return min(self.a_means) <= self.mean_b <= max(self.a_means)


Result = str | os.PathLike[str]
# below this, a spread or a difference of means is float rounding, not a difference
_EXACT = 1e-12


def _check_spread(n_a: int, n_b: int, metric: str) -> None:
    if metric not in METRICS:
        raise GlareDetError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
    if n_a < 2 or not n_b:
        raise GlareDetError(
            "a seed spread needs at least two trainings of A (A and --seeds) and one of B"
        )


def seed_spread(a: list[Result], b: list[Result], metric: str = "f1") -> list[SeedSpread]:
    """One :class:`SeedSpread` per rule that every training holds (in a fixed order).

    ``a``: at least two results of the baseline recipe trained with different seeds, ``b``
    one or more of the recipe set against it (CV files or fold-record folders, as
    :func:`compare` takes, all of one kind)."""
    _check_spread(len(a), len(b), metric)  # before any file is read
    return seed_spread_records([load_records(x) for x in a], [load_records(x) for x in b], metric)


def seed_spread_records(
    ra: list[Records], rb: list[Records], metric: str = "f1"
) -> list[SeedSpread]:
    """:func:`seed_spread` of results already read with :func:`load_records` (for a caller
    that sets one set of results against several others, or reads several metrics, without
    reading the files again)."""
    _check_spread(len(ra), len(rb), metric)
    every = ra + rb
    rules = [r for r in ("default", *_NESTED_RULES, "fold") if all(r in x for x in every)]
    if not rules:
        raise GlareDetError(
            "the trainings share no decision rule: give all CV files or all folders of fold records"
        )
    out = []
    for rule in rules:
        ids = sorted(set(every[0][rule]).intersection(*(x[rule] for x in every[1:])))
        if not ids:
            raise GlareDetError("the trainings share no test image")
        out.append(
            _spread(
                rule,
                metric,
                [[x[rule][i] for i in ids] for x in ra],
                [[x[rule][i] for i in ids] for x in rb],
            )
        )
    return out


def _training_std(fold_means: dict[int, list[float]], sizes: dict[int, int]) -> float:
    """Standard deviation of one training's mean over the images, from its folds.

    ``fold_means``: each fold's mean under each of >= 2 trainings; ``sizes``: each fold's
    number of images. The between-training variance is pooled over the folds."""
    var = []
    for v in fold_means.values():
        m = sum(v) / len(v)
        var.append(sum((x - m) ** 2 for x in v) / (len(v) - 1))
    n = sum(sizes.values())
    return math.sqrt(sum(var) / len(var) * sum((k / n) ** 2 for k in sizes.values()))


def _spread(
    rule: str, metric: str, a: list[list[dict[str, Any]]], b: list[list[dict[str, Any]]]
) -> SeedSpread:
    n = len(a[0])
    va = [[float(r[metric]) for r in t] for t in a]
    vb = [[float(r[metric]) for r in t] for t in b]
    am, bm = [sum(v) / n for v in va], [sum(v) / n for v in vb]
    mean_a, mean_b = sum(am) / len(am), sum(bm) / len(bm)
    folds: dict[int, list[int]] = {}
    for j, r in enumerate(a[0]):
        folds.setdefault(int(r["fold"]), []).append(j)
    sizes = {f: len(idx) for f, idx in folds.items()}
    fa = {f: [sum(v[j] for j in idx) / len(idx) for v in va] for f, idx in folds.items()}
    fb = {f: [sum(v[j] for j in idx) / len(idx) for v in vb] for f, idx in folds.items()}
    a_std = _training_std(fa, sizes)
    if len(bm) >= 2:
        b_std = _training_std(fb, sizes)
        se = math.sqrt(a_std**2 / len(am) + b_std**2 / len(bm))
    else:  # one training of B: taken to spread as A's do
        b_std = math.nan
        se = a_std * math.sqrt(1 / len(am) + 1)
    diff = mean_b - mean_a
    # every training agreeing exactly leaves float rounding (1e-17) in se and diff
    if se > _EXACT:
        z = diff / se
    else:
        se = 0.0
        z = math.nan if abs(diff) <= _EXACT else math.copysign(math.inf, diff)
    per_fold = {}
    for f in sorted(folds):
        c = sum(fa[f]) / len(fa[f])
        per_fold[f] = (min(fa[f]) - c, max(fa[f]) - c, sum(fb[f]) / len(fb[f]) - c)
    return SeedSpread(
        rule=rule,
        metric=metric,
        n=n,
        a_means=tuple(am),
        b_means=tuple(bm),
        mean_a=mean_a,
        mean_b=mean_b,
        a_std=a_std,
        b_std=b_std,
        diff=diff,
        se=se,
        z=z,
        per_fold=per_fold,
    )


def seed_markdown(rows: list[SeedSpread], a: list[str], b: list[str]) -> str:
    """A Markdown table of :func:`seed_spread`'s rows, the trainings named above it."""
    metric = rows[0].metric if rows else "f1"
    lines = [
        f"A's trainings: {', '.join(f'`{x}`' for x in a)}; B's: "
        f"{', '.join(f'`{x}`' for x in b)}; per-image {metric}, B - A over trainings",
        "",
        "| rule | images | A (each) | A | one training's std | B (each) | B | B - A | "
        "std. error (trainings) | z | B within A's range | per fold: lowest A .. highest A, "
        "B |",
        "|---|---:|---|---:|---:|---|---:|---:|---:|---:|---|---|",
    ]
    for c in rows:
        each_a = ", ".join(f"{x:.4f}" for x in c.a_means)
        each_b = ", ".join(f"{x:.4f}" for x in c.b_means)
        folds = " ".join(
            f"{f}:{lo:+.3f}..{hi:+.3f},{x:+.3f}" for f, (lo, hi, x) in c.per_fold.items()
        )
        lines.append(
            f"| {c.rule} | {c.n} | {each_a} | {c.mean_a:.4f} | {c.a_std:.4f} | {each_b} | "
            f"{c.mean_b:.4f} | {c.diff:+.4f} | {c.se:.4f} | {c.z:+.1f} | "
            f"{'yes' if c.within else 'no'} | {folds} |"
        )
    return "\n".join(lines)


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
