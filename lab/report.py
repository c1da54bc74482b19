"""Tables and figures from stored cross-validation results, beside the paper's Table I."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from glaredet import representations as reps
from glaredet.io import atomic_open
from glaredet.metrics import frames_flagged, summarize
from lab import bysize
from lab.selection import MIN_RECALL

__all__ = [
    "PAPER_NAMES",
    "REPORTED_RESULTS",
    "SHIPPED_CV_FILES",
    "load_paper_table",
    "load_results",
    "make_figures",
    "markdown_table",
    "write_report",
]

PAPER_NAMES = {"RGB": "rgb", "HSV": "hsv", "C": "contrast", "G": "photometric"}
METRICS = ("precision", "recall", "f1", "accuracy")
RULES = (
    "default",
    "budget_5pct",
    "floor_only",
    "otsu",
    "fixed_0.5",
    "cv_floor",
    "default_cv_floor",
    "budget_5pct_cv_floor",
    "default_white_cv_floor",
    "budget_5pct_white_cv_floor",
    "cv_floor_grow",
    "default_white_cv_floor_grow",
)
# the stored out-of-fold results of each shipped model's recipe (and decision): the CV of
# the default's recipe and of the fast one (rerun on this host)
SHIPPED_CV_FILES = {
    "default": "results/cv_default_r256_lite0/rgb+photometric.json",
    "fast": "results/cv_fast_rerun/rgb+photometric.json",
}
# the results folders `python -m lab report` reads unless told others: the shipped models'
# cross-validations, the Table I ablation, and the baselines (every other cross-validation
# is in git history, listed in docs/EXPERIMENTS.md by `python -m lab.index`)
REPORTED_RESULTS = (
    "results/cv_default_r256_lite0",
    "results/cv_default_kept",
    "results/cv_student_lite0_128_release",
    "results/cv_lite0_128_release",
    "results/cv_student_lite0_192_release",
    "results/cv_student_lite0_w8_release",
    "results/cv_student_rgb8_release",
    "results/cv_student_rgb8_s2_208_release",
    "results/cv_student_rgb8_s2_208_d3_release",
    "results/cv_student_rgb8_s2_x55_release",
    "results/cv_student_rgb8_s2_b9_232_release",
    "results/cv_student_rgb8_s2_b9_256_release",
    "results/cv_fast_rerun",
    "results/cv_fast_kept",
    "results/cv_ablation",
    "results/cv",
)
BAR = 0.2  # bar width in the figures (the paper's bar and three of ours per combination)
# (bar offset, rule, legend, colour) of our bars in the figures, beside the paper's
FIGURE_RULES = (
    (-0.5 * BAR, "otsu", "glaredet, plain Otsu (the paper's rule)", "#f0ad4e"),
    (0.5 * BAR, "floor_only", "glaredet, Otsu + floor", "#5bc0de"),
    (1.5 * BAR, "default", "glaredet, shipped rule (Otsu + floor + checks)", "#d9534f"),
)


def paper_combo(label: str) -> str:
    """The paper's ``"RGB+G"`` -> ``"rgb+photometric"`` (canonical order)."""
    return "+".join(reps.canonical([PAPER_NAMES[p.strip()] for p in label.split("+")]))


def short_name(combo: str) -> str:
    """``"rgb+photometric"`` -> ``"RGB+G"`` (the paper's labels)."""
    back = {v: k for k, v in PAPER_NAMES.items()}
    return "+".join(back.get(p, p) for p in combo.split("+"))


def load_paper_table(path: str | os.PathLike[str]) -> dict[str, dict[str, float]]:
    """``table1.csv`` -> combo -> metric values (``f1``, ``f1_std``, ...)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {
        paper_combo(r["representations"]): {
            k: float(v) for k, v in r.items() if k != "representations"
        }
        for r in rows
    }


def load_results(results_dir: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """All assembled ``<combo>.json`` files of a results folder, summaries recomputed from
    the per-image records (so the table always matches the records)."""
    out = {}
    for f in sorted(Path(results_dir).glob("*.json")):
        doc = json.loads(f.read_text())
        if "images" not in doc:
            continue
        doc["summary"] = {"default": summarize(doc["images"])}
        for rule in RULES[1:]:
            if doc["images"] and rule in doc["images"][0]:
                doc["summary"][rule] = summarize(doc["images"], key=rule)
        out[doc.get("combo", f.stem)] = doc
    return out


def _order(combo: str) -> tuple[int, int, str]:
    if combo.startswith(("baseline", "ensemble")):
        return (9 if combo.startswith("baseline") else 8, 0, combo)
    parts = combo.split("+")
    return (len(parts), sum(reps.NAMES.index(p) for p in parts), combo)


def markdown_table(
    results: dict[str, dict[str, Any]], paper: dict[str, dict[str, float]], rule: str = "default"
) -> str:
    """Ours vs the paper for every metric (mean ± std over images), plus pooled F1 / IoU."""
    head = (
        "| combination | recipe | "
        + " | ".join(f"{m} ours | paper | Δ" for m in METRICS)
        + " | pooled F1 | pooled IoU | mean IoU |"
    )
    sep = "|" + "---|" * (2 + 3 * len(METRICS) + 3)
    lines = [head, sep]
    for combo in sorted(results, key=_order):
        doc = results[combo]
        s = doc["summary"].get(rule)
        if s is None:
            continue
        p = paper.get(combo)
        cells = [f"`{combo}`", doc.get("recipe_name", "?")]
        for m in METRICS:
            cells.append(f"{s[m]:.4f} ± {s[m + '_std']:.4f}")
            if p:
                cells += [f"{p[m]:.4f} ± {p[m + '_std']:.4f}", f"{s[m] - p[m]:+.4f}"]
            else:
                cells += ["—", "—"]
        cells += [
            f"{s.get('pooled_f1', float('nan')):.4f}",
            f"{s.get('pooled_iou', float('nan')):.4f}",
            f"{s['iou']:.4f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paper_comparison(
    results: dict[str, dict[str, Any]], paper: dict[str, dict[str, float]]
) -> tuple[str, int, int, int]:
    """Like for like with Table I: the paper's per-image F1 (plain Otsu) beside ours with
    plain Otsu and with Otsu + floor, for each combination the paper reports.

    Returns ``(markdown table, combinations at or above the paper with plain Otsu, the
    same with Otsu + floor, combinations compared)``.
    """
    lines = [
        "| combination | recipe | paper F1 | ours, plain Otsu | Δ | ours, Otsu + floor | Δ |",
        "|---|---|---|---|---|---|---|",
    ]
    beat = beat_floor = n = 0
    for combo in sorted(results, key=_order):
        p = paper.get(combo)
        s = results[combo]["summary"]
        if p is None or "otsu" not in s:
            continue
        n += 1
        ours = s["otsu"]["f1"]
        beat += ours >= p["f1"]
        floor = s.get("floor_only")
        beat_floor += bool(floor) and floor["f1"] >= p["f1"]
        cells = [
            f"`{combo}`",
            results[combo].get("recipe_name", "?"),
            f"{p['f1']:.4f}",
            f"{ours:.4f}",
            f"{ours - p['f1']:+.4f}",
            f"{floor['f1']:.4f}" if floor else "—",
            f"{floor['f1'] - p['f1']:+.4f}" if floor else "—",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines), beat, beat_floor, n


def decision_table(results: dict[str, dict[str, Any]]) -> str:
    """Per-image mean F1 (precision / recall), the share of (glare) test images in which
    anything is flagged, and the false-alarm rate on glare-free crops under each decision
    rule, per combination."""
    # the rules of RULES that some file has (the out-of-fold floor is newer than most)
    rules = [r for r in RULES if any(r in doc["summary"] for doc in results.values())]
    lines = [
        "| combination | "
        + " | ".join(f"{r}: F1 (P / R), glare frames flagged, false alarms" for r in rules)
        + " |",
        "|" + "---|" * (1 + len(rules)),
    ]
    for combo in sorted(results, key=_order):
        doc = results[combo]
        s = doc["summary"]
        if "otsu" not in s:
            continue
        fa = doc.get("false_alarm_rate", {})
        cells = [f"`{combo}`"]
        for r in rules:
            x = s.get(r)
            if x is None:
                cells.append("—")
                continue
            rate = f", {fa[r]:.1%}" if r in fa else ""
            flagged = frames_flagged(doc["images"], r)
            cells.append(
                f"{x['f1']:.4f} ({x['precision']:.3f} / {x['recall']:.3f}), {flagged:.1%}{rate}"
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def make_figures(
    results: dict[str, dict[str, Any]],
    paper: dict[str, dict[str, float]],
    out_dir: str | os.PathLike[str],
) -> list[Path]:
    """One bar chart per metric (paper Figs. 5-8): the paper, ours with the paper's plain
    Otsu, with Otsu + floor and with the shipped rule, std over images as error bars. The
    title names the recipes of ``results``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    combos = sorted(
        (c for c in set(results) | set(paper) if not c.startswith("baseline")), key=_order
    )
    recipes = ", ".join(sorted({str(results[c].get("recipe_name", "?")) for c in results}))
    written = []
    for m in METRICS:
        fig, ax = plt.subplots(figsize=(12, 4.2))
        x = np.arange(len(combos))
        pap = [paper[c][m] if c in paper else np.nan for c in combos]
        pap_s = [paper[c][m + "_std"] if c in paper else 0 for c in combos]
        ax.bar(
            x - 1.5 * BAR,
            pap,
            BAR,
            yerr=pap_s,
            capsize=2,
            label="paper (Table I, plain Otsu)",
            color="#bbbbbb",
        )
        for off, rule, label, color in FIGURE_RULES:
            stats = [results[c]["summary"].get(rule) if c in results else None for c in combos]
            ours = [st[m] if st else np.nan for st in stats]
            ours_s = [st[m + "_std"] if st else 0 for st in stats]
            ax.bar(x + off, ours, BAR, yerr=ours_s, capsize=2, label=label, color=color)
        ax.set_xticks(x)
        ax.set_xticklabels(
            [
                c.replace("photometric", "G").replace("contrast", "C").upper().replace("G", "G")
                for c in combos
            ],
            rotation=35,
            ha="right",
            fontsize=8,
        )
        ax.set_ylim(0, 1.15)
        ax.set_ylabel(f"per-image {m} (mean ± std)")
        ax.set_title(
            f"{m.capitalize()} per representation combination, 8-fold CV, recipe {recipes}"
        )
        ax.legend(loc="upper left", fontsize=8)
        fig.tight_layout()
        path = out / f"{m}.png"
        with atomic_open(path, "wb") as fh:
            fig.savefig(fh, format="png", dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def write_report(
    results_dirs: list[str | os.PathLike[str]],
    paper_csv: str | os.PathLike[str],
    out_md: str | os.PathLike[str],
    figures_dir: str | os.PathLike[str] | None,
    figures_from: str | os.PathLike[str] | None = None,
    by_size: Mapping[str, str | os.PathLike[str]] | None = None,
) -> str:
    """Collect results from ``results_dirs`` (later folders win on the same combination
    only if the earlier lacks it), write the Markdown report and the figures. The figures
    show ``figures_from`` alone when given (one recipe for every combination, so that the
    bars compare representations, not recipes), else everything collected. ``by_size``
    (model name -> stored CV file) adds a section and ``by_size.png`` (:mod:`lab.bysize`):
    those models' per-image metrics by the size of the glare."""
    paper = load_paper_table(paper_csv)
    sections = [
        "# Cross-validation results\n",
        "Made by `python -m lab report`; per-image metrics, mean ± std over the 199 test images "
        "(docs/DESIGN.md, Evaluation).\n",
    ]
    allres: dict[str, dict[str, Any]] = {}
    loaded: dict[Path, dict[str, dict[str, Any]]] = {}
    for d in results_dirs:
        res = loaded[Path(d)] = load_results(d)
        if not res:
            continue
        sections += [
            f"## `{d}`\n",
            markdown_table(res, paper),
            "",
            "Decision rules (default: Otsu + floor + washed-out check, chosen for the best F1 "
            "minus false-alarm rate; budget_5pct: the same checks chosen for the best F1 within "
            "5% false alarms; floor_only: without the washed-out check; otsu: the paper's plain "
            "Otsu; fixed_0.5; where present, cv_floor, default_cv_floor and budget_5pct_cv_floor: "
            "floor_only, default and budget_5pct with the floor p_min chosen on the other "
            "folds' out-of-fold images; *_white_cv_floor: the same with the checks chosen "
            "from the white-clipping gates only; *_grow: the same with the found regions "
            "grown to the lower level chosen on the other folds for a mean recall of at least "
            f"{MIN_RECALL}), with "
            "the false-alarm rate on glare-free crops of the test images:\n",
            decision_table(res),
            "",
        ]
        table, beat, beat_floor, n = paper_comparison(res, paper)
        if n:
            sections += [
                f"Per-image F1 beside the paper's: {beat} of {n} combinations at or above it "
                f"with the paper's rule (plain Otsu), {beat_floor} of {n} with Otsu + floor:\n",
                table,
                "",
            ]
        for k, v in res.items():
            allres.setdefault(k, v)
    sized = {name: bysize.load_records(path) for name, path in (by_size or {}).items()}
    if sized:
        sources = ", ".join(f"{n}: `{p}`" for n, p in (by_size or {}).items())
        sections += [
            "## Per-image metrics by the size of the glare\n",
            "Out of fold, the images grouped by the share of the frame their glare covers "
            f"({sources}):\n",
            bysize.size_table(sized),
            "",
        ]
    text = "\n".join(sections) + "\n"
    with atomic_open(out_md, "w") as fh:
        fh.write(text)
    if figures_from is None:
        figres = allres
    else:  # usually one of results_dirs, already read
        figres = loaded.get(Path(figures_from)) or load_results(figures_from)
    if figures_dir is not None and figres:
        make_figures(figres, paper, figures_dir)
    if figures_dir is not None and sized:
        bysize.size_figure(sized, Path(figures_dir) / "by_size.png")
    return text
