"""lab/studies/camera.py: other cameras' renderings, scored as the CV's cv_floor rule."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from glaredet.dataset import make_folds, save_folds
from glaredet.errors import ResultsError
from glaredet.training import RECIPES
from lab.studies import camera as sc
from lab.tests.helpers import run_tiny_cv
from tests.helpers import make_synthetic_dataset


@pytest.fixture(scope="module")
def tiny_cv(tmp_path_factory):
    """A tiny two-fold CV of the tiny recipe: (CV file, work dir, data dir, folds file)."""
    root = tmp_path_factory.mktemp("camera")
    data = make_synthetic_dataset(root / "data", n=6)
    save_folds(root / "folds.json", make_folds([f"try_{i:03d}" for i in range(6)], k=2, seed=0))
    run_tiny_cv(root, data, replace(RECIPES["tiny"][1], threads=1))
    return root / "results" / "rgb.json", root / "work", data, root / "folds.json"


def test_dimmed_scales_the_exposure():
    img = np.array([[[0, 100, 255]]], np.uint8)
    assert sc.dimmed(img).tolist() == [[[0, 80, 204]]]
    assert sc.CAMERAS[0][0] == "as released"
    assert np.array_equal(sc.CAMERAS[0][1](img), img)


def test_as_released_reproduces_the_cv_files_cv_floor(tiny_cv, tmp_path):
    """The release as it is scores what the CV file's cv_floor says; a camera that blanks
    the frame loses F1 (nothing left to find), and a recipe paired with itself differs by
    nothing under every camera."""
    cv_file, work, data, folds = tiny_cv
    doc = json.loads(cv_file.read_text())
    cams = (sc.CAMERAS[0], ("black", lambda x: np.zeros_like(x)))
    res = sc.main([cv_file], work, data, folds, cameras=cams, progress=False)
    rows = res["recipes"]["tiny"]
    assert rows["as released"]["f1"] == round(doc["summary"]["cv_floor"]["f1"], 4)
    assert rows["as released"]["drop"] == 0.0
    assert rows["black"]["f1"] <= rows["as released"]["f1"]
    assert "as released" in sc.table(res)
    # the same models under a second name: paired with the first, no difference anywhere
    shutil.copytree(work / "tiny", work / "tiny-copy", dirs_exist_ok=True)
    copy = tmp_path / "copy.json"
    copy.write_text(json.dumps({**doc, "recipe_name": "tiny-copy"}))
    res = sc.main([cv_file, copy], work, data, folds, cameras=cams, progress=False)
    for row in ("as released", "black"):
        v = res["recipes"]["tiny-copy"][row]
        assert v["f1"] == res["recipes"]["tiny"][row]["f1"]
        assert v["minus_reference"]["minus_reference"] == 0.0
        assert v["drop_minus_reference"]["minus_reference"] == 0.0
    assert "`tiny-copy` minus `tiny`" in sc.table(res)


def test_a_model_that_did_not_make_the_cv_file_is_refused(tiny_cv, tmp_path):
    cv_file, work, data, folds = tiny_cv
    doc = json.loads(cv_file.read_text())
    doc["summary"]["cv_floor"]["f1"] += 0.01
    other = tmp_path / "rgb.json"
    other.write_text(json.dumps(doc))
    with pytest.raises(ResultsError, match="not the ones that made it"):
        sc.main([other], work, data, folds, cameras=sc.CAMERAS[:1], progress=False)
    del doc["gate"]
    other.write_text(json.dumps(doc))
    assert (
        sc.cli(
            [
                str(other),
                "--work",
                str(work),
                "--data",
                str(data),
                "--folds-file",
                str(folds),
                "--out",
                str(tmp_path / "o.json"),
            ]
        )
        == 1
    )
    assert not (tmp_path / "o.json").exists()


def test_collect_members_without_crops_predicts_the_images_alike(tiny_cv, monkeypatch):
    """crops=False (what the study uses) cuts no crop, leaves every item's crops empty and
    predicts the test images exactly as the full collection does. (The synthetic images
    are too small for real glare-free windows, so one stand-in crop is cut per image.)"""
    from lab import selection

    cut: list[str] = []

    def one_crop(image, truth):
        cut.append("crop")
        return [image[: max(1, image.shape[0] // 2), : max(1, image.shape[1] // 2)]]

    monkeypatch.setattr(selection, "glare_free_crops", one_crop)
    from glaredet.dataset import find_samples, load_folds
    from lab.experiments import fold_dir

    cv_file, work, data, folds_file = tiny_cv
    doc = json.loads(cv_file.read_text())
    folds = load_folds(folds_file)
    samples = {s.id: s for s in find_samples(data) if s.complete}
    dirs = [[fold_dir(work, doc["recipe_name"], doc["combo"], k) for k in range(len(folds))]]
    full = selection.collect_members(samples, folds, dirs, progress=False)[0]
    assert len(cut) == len(full) and all(len(it.crops) == 1 for it in full)
    bare = selection.collect_members(samples, folds, dirs, progress=False, crops=False)[0]
    assert len(cut) == len(full)  # none cut the second time
    assert [it.id for it in bare] == [it.id for it in full]
    for a, b in zip(full, bare, strict=True):
        assert b.crops == [] and np.array_equal(a.prob, b.prob)
