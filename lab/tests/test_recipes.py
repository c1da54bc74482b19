"""The lab's recipe files: each loads, the names are unique, and old names still resolve."""

import json

import numpy as np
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


STUDENTS = (
    "student-w12",
    "student-in128",
    "student-lite0-128",
    "student-lite0-128-release",
    "student-rgb8-192-release",
    "student-rgb8-b7-s2-release",
    "student-rgb8-s2-208-release",
)


def _untrained(name, where):
    """The recipe's network with seeded random weights, saved under ``where``."""
    from benchmarks.efficiency import random_model

    return random_model(where, recipe(name)[0], onnx=False)


def _gflop(config, where):
    """The counted operations of ``config``'s network (seeded random weights, saved and
    loaded as a model) on a 640x480 frame."""
    import torch

    from benchmarks.efficiency import count_flops, random_model
    from glaredet.modelio import load_network, read_model_files
    from glaredet.preprocess import network_input, resize_long_side
    from glaredet.synthetic import example_scene

    network = load_network(read_model_files(random_model(where, config, onnx=False))).eval()
    frame = resize_long_side(example_scene(640, 480)[0], config.input_size)
    x = torch.from_numpy(network_input(frame, config, resize=False))[None]
    return count_flops(network, x) / 1e9


@pytest.mark.parametrize("name", STUDENTS)
def test_each_student_costs_at_most_0_4_gflop_and_learns_from_a_larger_teacher(name, tmp_path):
    """Issue 51's students: at most 0.4 GFLOP for a 640x480 frame (counted by the
    benchmarks' FLOP counter), taught by a recipe whose network costs more."""
    model, tc = recipe(name)
    teacher, _ = recipe(tc.teachers)
    assert tc.distill_weight > 0
    student_gflop = _gflop(model, tmp_path / "s")
    assert student_gflop <= 0.4 < _gflop(teacher, tmp_path / "t")


def test_the_fastest_students_config_loads_and_exports_to_onnx(tmp_path):
    from glaredet.detector import GlareDetector
    from glaredet.onnxexport import export_onnx

    folder = _untrained("student-in128", tmp_path / "m")
    assert export_onnx(folder).max_abs_diff <= 1e-4
    det = GlareDetector.load(folder, backend="onnxruntime")
    assert det.config.input_size == 128 and det.detect(
        np.zeros((48, 64, 3), np.uint8)
    ).mask.shape == (48, 64)
