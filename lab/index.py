"""One table of the cross-validations in a results folder: folder, recipe, headline.

The project keeps in ``results/`` only what its documents cite; every other
cross-validation lives in git history and in the table of ``docs/EXPERIMENTS.md``, which
this module writes from any checkout's results folder::

    git worktree add /tmp/before c315dfb
    python -m lab.index /tmp/before/results

Each row: the folder and combination, the recipe as it was named then and its file today
(the one whose configs match, :func:`matching_recipe`), the images scored, and the
per-image F1 (mean over images) under plain Otsu, under the out-of-fold floor
(``cv_floor``, where stored) and under the rule stored as ``default`` (Otsu + floor + the
checks chosen in the CV; for a stopped probe, the fold models' own decisions).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

from glaredet.errors import GlareDetError
from glaredet.metrics import summarize
from lab.recipes import current_name, recipe_names

__all__ = ["headline_rows", "markdown", "matching_recipe", "stamp_recipe_files"]

RULE_COLUMNS = ("otsu", "cv_floor", "default")


def _f1(doc: dict[str, Any], rule: str) -> float | None:
    images = doc.get("images") or []
    if not images:
        return None
    if rule == "default":
        return float(summarize(images)["f1"])
    if rule not in images[0]:
        return None
    return float(summarize(images, key=rule)["f1"])


def matching_recipe(doc: dict[str, Any]) -> str:
    """The name today of the recipe whose configs a CV file stores (its recorded name's
    file first, then any other): ``""`` where none matches (a baseline, an ensemble, or a
    recipe edited since). Names alone can mislead: ``default`` named another network
    before the pretrained encoder shipped."""
    from glaredet.training import recipe_identity
    from lab.recipes import recipe

    if "model" not in doc or "train" not in doc or "members" in doc["model"]:
        return ""
    reps = doc["model"]["representations"]
    first = current_name(str(doc.get("recipe_name", "")))
    for name in [first, *recipe_names()]:
        try:
            model, tcfg = recipe(name, reps)
        except GlareDetError:
            continue
        if model.to_dict() == doc["model"] and tcfg.identity() == recipe_identity(doc["train"]):
            return name
    return ""


def headline_rows(results: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """A row per assembled CV file ``results/cv*/<name>.json`` (sorted by folder, file)."""
    rows = []
    for f in sorted(Path(results).glob("cv*/*.json")):
        doc = json.loads(f.read_text(encoding="utf-8"))
        if "images" not in doc:
            continue
        name = str(doc.get("recipe_name") or doc.get("combo") or f.stem)
        now = matching_recipe(doc)
        rows.append(
            {
                "folder": f.parent.name,
                "combo": doc.get("combo", f.stem),
                "recipe": name,
                "file": f"{now}.json" if now else "",
                "images": len(doc["images"]),
                **{rule: _f1(doc, rule) for rule in RULE_COLUMNS},
            }
        )
    assembled = {r["folder"] for r in rows}
    for d in sorted(Path(results).glob("cv*/parts/*")):
        folder = d.parents[1].name
        if folder in assembled or not d.is_dir():
            continue
        folds = sorted(d.glob("fold_*.json"))
        records = [r for f in folds for r in json.loads(f.read_text(encoding="utf-8"))["images"]]
        then = folder[3:].replace("_", "-")  # a probe's folder is named after its recipe
        now = current_name(then)
        rows.append(
            {
                "folder": folder,
                "combo": f"{d.name} (folds {', '.join(f.stem[5:] for f in folds)} only)",
                "recipe": then,
                "file": f"{now}.json" if now in recipe_names() else "",
                "images": len(records),
                **dict.fromkeys(RULE_COLUMNS),
                "default": float(summarize(records)["f1"]) if records else None,
            }
        )
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table."""

    def num(v: float | None) -> str:
        return "" if v is None else f"{v:.4f}"

    lines = [
        "| folder | combination | recipe (then) | recipe file | images | F1 Otsu | F1 cv_floor "
        "| F1 default rule |",
        "|---|---|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['folder']} | {r['combo']} | {r['recipe']} | {r['file']} | {r['images']} | "
            + " | ".join(num(r[k]) for k in RULE_COLUMNS)
            + " |"
        )
    return "\n".join(lines)


def stamp_recipe_files(results: str | os.PathLike[str]) -> list[Path]:
    """Record in each assembled CV file of ``results`` that lacks it the recipe file its
    configs match (``recipe_file``, as :func:`lab.experiments.run_cv` records it since
    recipes are files); the files changed. Nothing else in a file changes."""
    from glaredet.io import write_json
    from lab.recipes import recipe_path

    changed = []
    for f in sorted(Path(results).glob("cv*/*.json")):
        doc = json.loads(f.read_text(encoding="utf-8"))
        name = matching_recipe(doc) if "images" in doc and "recipe_file" not in doc else ""
        if name:
            doc = {"recipe_name": doc.get("recipe_name"), "recipe_file": recipe_path(name), **doc}
            write_json(f, doc)
            changed.append(f)
    return changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.index", description=__doc__.split("\n")[0])
    ap.add_argument("results", nargs="?", default="results", help="a results folder")
    ap.add_argument(
        "--stamp", action="store_true", help="record each CV file's recipe file in it instead"
    )
    args = ap.parse_args(argv)
    if args.stamp:
        for f in stamp_recipe_files(args.results):
            print(f"{f}: recipe_file recorded")
        return 0
    print(markdown(headline_rows(args.results)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
