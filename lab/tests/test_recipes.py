"""The lab's recipe files: each loads, the names are unique, and old names still resolve."""

import json

import pytest

from glaredet.errors import UnknownNameError
from glaredet.training import RECIPE_DIR, RECIPES
from lab.recipes import LAB_RECIPE_DIR, current_name, recipe, recipe_file, recipe_names


def test_every_lab_recipe_loads_and_its_teachers_resolve():
    names = recipe_names()
    assert len(names) == len(set(names)) and len(names) > len(RECIPES)
    for name in names:
        _, tc = recipe(name)
        for teacher in tc.teacher_recipes:
            recipe(teacher)  # raises for a teacher that is not a recipe


def test_former_names_resolve_to_the_renamed_files():
    assert current_name("default-r256-lite0") == "default"
    assert current_name("default-r256") == "sep256"
    assert current_name("default") == "default"  # a current name is never remapped
    assert recipe("default-r256") == recipe("sep256")
    assert recipe_file("default-r256-lite0") == RECIPE_DIR / "default.json"
    doc = json.loads((LAB_RECIPE_DIR / "sep256-distill.json").read_text())
    assert doc["formerly"] == "default-r256-distill"
    assert doc["train"]["teachers"] == "sep256+sep256-s2+sep256-s3"


def test_an_unknown_recipe_lists_the_known_ones():
    with pytest.raises(UnknownNameError, match="sep256"):
        recipe("nope")
