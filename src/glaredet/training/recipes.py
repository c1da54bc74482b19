"""Recipes: a model config and a training config, stored as one JSON file each.

The shipped recipes live beside this package (``glaredet/recipes/*.json``): ``default``
(what trained the shipped ``default`` model), ``fast`` (the shipped ``fast``), ``paper``
(the paper's plain U-Net and weighted cross-entropy) and ``tiny`` (a one-epoch smoke test).
Any other recipe is a file a user writes or the lab keeps (``lab/recipes``); ``glaredet
train --recipe`` takes a shipped name or the path of such a file. A file reads::

    {"format": "glaredet-recipe", "name": "...", "about": "...",
     "model": {... ModelConfig fields ...}, "train": {... TrainConfig fields ...}}

where a training field left out takes :class:`~glaredet.training.config.TrainConfig`'s
default.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from glaredet.errors import GlareDetError, UnknownNameError
from glaredet.model import ModelConfig
from glaredet.training.config import TrainConfig

__all__ = [
    "RECIPES",
    "RECIPE_DIR",
    "SHIPPED_DEFAULT_RECIPE",
    "Recipe",
    "read_recipe",
    "recipe",
    "recipe_doc",
    "write_recipe",
]

RECIPE_FORMAT = "glaredet-recipe"
RECIPE_DIR = Path(__file__).resolve().parents[1] / "recipes"
# the recipe that trained the shipped "default" model: what `glaredet train` trains unless
# told otherwise
SHIPPED_DEFAULT_RECIPE = "default"

Recipe = tuple[ModelConfig, TrainConfig]


class RecipeError(GlareDetError):
    """A recipe file that cannot be read as a recipe."""

    def __init__(self, path: str | os.PathLike[str], why: str) -> None:
        super().__init__(f"{path}: {why}")


def read_recipe(path: str | os.PathLike[str]) -> tuple[str, Recipe]:
    """``(name, (model config, training config))`` of a recipe file.

    Raises:
        RecipeError: not readable, not JSON, not a recipe, or a field out of range.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RecipeError(p, f"not a readable recipe file ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != RECIPE_FORMAT:
        raise RecipeError(p, f'not a recipe (no "format": "{RECIPE_FORMAT}")')
    if not isinstance(doc.get("model"), dict):
        raise RecipeError(p, 'a recipe needs a "model" object (ModelConfig fields)')
    train = doc.get("train", {})
    known = {f for f in TrainConfig.__dataclass_fields__}
    unknown = sorted(set(train) - known)
    if unknown:
        raise RecipeError(p, f"unknown training fields {unknown}; known: {sorted(known)}")
    try:
        model = ModelConfig.from_dict(doc["model"])
        tcfg = TrainConfig(**train)
    except (TypeError, ValueError, KeyError) as exc:
        raise RecipeError(p, f"bad recipe ({exc})") from exc
    return str(doc.get("name") or p.stem), (model, tcfg)


def recipe_doc(
    name: str, model: ModelConfig, train: TrainConfig, about: str = ""
) -> dict[str, Any]:
    """The JSON document of a recipe (what :func:`write_recipe` stores)."""
    fields = train.to_dict()
    fields.pop("threads", None)
    return {
        "format": RECIPE_FORMAT,
        "name": name,
        "about": about,
        "model": model.to_dict(),
        "train": fields,
    }


def write_recipe(
    path: str | os.PathLike[str], name: str, model: ModelConfig, train: TrainConfig, about: str = ""
) -> Path:
    """Store a recipe as a JSON file (atomically); returns its path."""
    from glaredet.io import atomic_open

    p = Path(path)
    with atomic_open(p, "w") as fh:
        json.dump(recipe_doc(name, model, train, about), fh, indent=2)
        fh.write("\n")
    return p


def _shipped() -> dict[str, Recipe]:
    out = {}
    for f in sorted(RECIPE_DIR.glob("*.json")):
        name, r = read_recipe(f)
        out[name] = r
    return out


# The shipped recipes by name (read once, at import).
RECIPES: dict[str, Recipe] = _shipped()


def recipe(
    name: str | os.PathLike[str],
    representations: Sequence[str] | None = None,
    search: Sequence[str | os.PathLike[str]] = (),
) -> Recipe:
    """The model and training configs of a recipe, optionally with other representations.

    ``name`` is a shipped recipe's name (:data:`RECIPES`), the path of a recipe file, or the
    name of a file ``<name>.json`` in one of the ``search`` folders.

    Raises:
        UnknownNameError: no such recipe (the message lists the shipped ones).
        RecipeError: the file is not a valid recipe.
    """
    key = str(name)
    if key in RECIPES:
        m, t = RECIPES[key]
    elif key.endswith(".json") or Path(key).is_file():
        if not Path(key).is_file():
            raise RecipeError(key, "no such recipe file")
        m, t = read_recipe(key)[1]
    else:
        found = [Path(d) / f"{key}.json" for d in search if (Path(d) / f"{key}.json").is_file()]
        if not found:
            raise UnknownNameError("recipe", key, (*RECIPES, "or a recipe file's path"))
        m, t = read_recipe(found[0])[1]
    if representations is not None:
        from glaredet.representations import canonical

        m = replace(m, representations=canonical(representations))
    return m, t
