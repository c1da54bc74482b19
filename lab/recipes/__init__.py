"""The lab's recipes: every recipe that is not shipped, one JSON file each in this folder.

:func:`recipe` finds a recipe by its name among the shipped ones
(:data:`glaredet.training.RECIPES`) and these files, by the name it had when its results
were stored (a file's ``"formerly"``: the ``default-*`` recipes named after the default
model of their day), or by a file's path.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from functools import cache
from pathlib import Path

from glaredet.errors import UnknownNameError
from glaredet.training import RECIPE_DIR, RECIPES
from glaredet.training import recipe as _product_recipe
from glaredet.training.recipes import Recipe

__all__ = [
    "LAB_RECIPE_DIR",
    "current_name",
    "recipe",
    "recipe_file",
    "recipe_names",
    "recipe_path",
]

LAB_RECIPE_DIR = Path(__file__).resolve().parent


@cache
def _former_names() -> dict[str, str]:
    """Former name -> current name, over the shipped and the lab's recipe files."""
    out = {}
    for d in (RECIPE_DIR, LAB_RECIPE_DIR):
        for f in sorted(d.glob("*.json")):
            doc = json.loads(f.read_text(encoding="utf-8"))
            if doc.get("formerly"):
                out[str(doc["formerly"])] = f.stem
    return out


def recipe_names() -> list[str]:
    """Every recipe name the lab knows: the shipped ones, then the lab's."""
    return [*RECIPES, *sorted(f.stem for f in LAB_RECIPE_DIR.glob("*.json"))]


def current_name(name: str) -> str:
    """The recipe's name today (a former name mapped to its file's, any other unchanged)."""
    if name in RECIPES or (LAB_RECIPE_DIR / f"{name}.json").is_file():
        return name
    return _former_names().get(name, name)


def recipe_file(name: str) -> Path:
    """The file a named recipe is stored in (shipped or the lab's)."""
    now = current_name(name)
    for d in (LAB_RECIPE_DIR, RECIPE_DIR):
        if (d / f"{now}.json").is_file():
            return d / f"{now}.json"
    raise UnknownNameError("recipe", name, recipe_names())


def recipe_path(name: str) -> str | None:
    """The recipe file of ``name`` as a results folder records it: relative to the
    repository root where it lies under it (``lab/recipes/sep256.json``), else absolute;
    None for a recipe held only in memory (one a test adds to ``RECIPES``)."""
    try:
        path = Path(name) if Path(name).is_file() else recipe_file(name)
    except UnknownNameError:
        return None
    root = LAB_RECIPE_DIR.parents[1]
    try:
        return path.resolve().relative_to(root).as_posix()
    except ValueError:
        return str(path.resolve())


def recipe(name: str | os.PathLike[str], representations: Sequence[str] | None = None) -> Recipe:
    """The model and training configs of a recipe known to the lab (see the module)."""
    key = str(name)
    try:
        return _product_recipe(current_name(key), representations, search=[LAB_RECIPE_DIR])
    except UnknownNameError:
        raise UnknownNameError("recipe", key, recipe_names()) from None
