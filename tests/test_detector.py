from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from glaredet import GlareDetector, GlareResult
from glaredet.decision import DecisionConfig
from glaredet.detector import PRETRAINED, pretrained_dir
from glaredet.errors import InvalidImageError, UnknownNameError
from glaredet.io import to_rgb8
from glaredet.model import ModelConfig, build_model
from glaredet.modelio import save_model
from glaredet.synthetic import example_scene, night_scene
from glaredet.training import SHIPPED_DEFAULT_RECIPE, recipe, recipe_identity

GOLDEN_DIR = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def random_model_dir(tmp_path_factory):
    torch.manual_seed(0)
    net = build_model(ModelConfig(("rgb", "photometric"), width=4, depth=3, input_size=64))
    return save_model(tmp_path_factory.mktemp("m") / "model", net, DecisionConfig())


@pytest.fixture(scope="module")
def shipped():
    return GlareDetector.from_pretrained()


@pytest.mark.parametrize("hw", [(1, 1), (1, 9), (7, 3), (31, 17), (480, 640), (5000, 40)])
def test_any_size_gives_mask_of_input_size(random_model_dir, hw):
    det = GlareDetector.load(random_model_dir)
    img = np.random.default_rng(0).integers(0, 256, (*hw, 3), dtype=np.uint8)
    r = det.detect(img)
    assert isinstance(r, GlareResult)
    assert r.mask.shape == hw and r.mask.dtype == bool
    assert r.probability.shape == hw and r.probability.dtype == np.float32
    assert 0 <= r.probability.min() and r.probability.max() <= 1
    assert r.feature_mask(3).shape == hw


def test_large_image(random_model_dir):
    det = GlareDetector.load(random_model_dir)
    r = det.detect(np.zeros((3456, 5184, 3), np.uint8))
    assert r.mask.shape == (3456, 5184)


def test_bad_arrays(random_model_dir):
    det = GlareDetector.load(random_model_dir)
    with pytest.raises(InvalidImageError, match="to_rgb8"):
        det.detect(np.zeros((10, 10), np.uint8))
    with pytest.raises(InvalidImageError):
        det.detect(np.zeros((10, 10, 3), np.float64))
    # the documented conversion makes them work
    assert det.detect(to_rgb8(np.zeros((10, 10), np.uint16))).mask.shape == (10, 10)


def test_unknown_pretrained():
    with pytest.raises(UnknownNameError, match="default"):
        GlareDetector.from_pretrained("huge")


# --------------------------------------------------------------- the shipped model
def test_shipped_config_records_the_recipe():
    cfg = json.loads((pretrained_dir() / "config.json").read_text())
    assert cfg["format"] == "glaredet-model"
    assert cfg["model"]["representations"] == ["rgb", "photometric"]
    t = cfg["training"]
    assert t["recipe"]["epochs"] >= 1 and t["dataset_version"].endswith("27d26f9")
    # trained by the shipped "default" recipe (its name then: default-r256-lite0)
    model, tcfg = recipe(SHIPPED_DEFAULT_RECIPE)
    assert t["images"] == 199 and t["recipe_name"] == "default-r256-lite0"
    assert cfg["model"] == model.to_dict()
    assert recipe_identity(t["recipe"]) == tcfg.identity()
    assert {"method", "p_min", "min_area"} <= set(cfg["decision"])
    size = sum(p.stat().st_size for p in pretrained_dir().iterdir())
    # the weights once (4.7 MB with the pretrained encoder): model.onnx reads them from
    # model.safetensors, holding the graph only
    assert size < 5_500_000


def test_the_shipped_weights_fit_the_wheel_budget():
    """Every shipped model together stays within 12 MB, each ONNX file a graph that reads
    its weights from the safetensors beside it."""
    total = 0
    for name in PRETRAINED:
        d = pretrained_dir(name)
        total += sum(p.stat().st_size for p in d.iterdir())
        assert (d / "model.onnx").stat().st_size < 0.2 * (d / "model.safetensors").stat().st_size
    assert total <= 12_000_000


@pytest.mark.parametrize("name", PRETRAINED)
def test_shipped_golden(name):
    """A stored input and a shipped model's probabilities for it (see make_golden.py)."""
    g = np.load(GOLDEN_DIR / f"golden_{name}.npz")
    prob = GlareDetector.from_pretrained(name).probability(g["image"])
    np.testing.assert_allclose(prob, g["probability"], atol=2e-4)


@pytest.mark.parametrize("name", PRETRAINED)
def test_shipped_finds_oncoming_headlights_at_night(name):
    """Headlights are glare too (the dataset is mostly sun): both lamps of a car at night,
    each 2.5% of the long side, are found, and the dark road and sky are left alone."""
    image, truth = night_scene(1280, 720, radius=0.025, seed=1)
    r = GlareDetector.from_pretrained(name).detect(image)
    assert r.has_glare and len(r.regions) >= 1
    assert r.mask[truth].mean() > 0.95
    rows = np.nonzero(r.mask.any(axis=1))[0]
    assert rows.min() > 0.3 * image.shape[0] and rows.max() < 0.8 * image.shape[0]


def test_small_headlights_are_masked_in_a_stream_but_do_not_blind(shipped):
    """Lamps of 0.6% of the width, 0.04% of a 720p frame (their bloom under the decision's
    min_area): the frame is not reported blinded, but a stream (where the per-frame minimum
    area is left to the hysteresis) still keeps features off them. (From a radius of 0.8%
    the shipped default's bloom reaches min_area and flags the frame:
    benchmarks/bench_headlights.py.)"""
    image, truth = night_scene(1280, 720, radius=0.006, seed=2)
    assert 0 < truth.mean() < shipped.decision.min_area
    assert not shipped.detect(image).has_glare
    last = list(shipped.stream([image] * 4, fps=30))[-1]
    assert not last.has_glare
    assert (last.feature_mask(0)[truth] == 0).mean() > 0.8
    assert (last.feature_mask()[truth] == 0).mean() > 0.95  # the default 8-px margin


def test_night_scene():
    image, truth = night_scene(320, 240, radius=0.05, seed=0)
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    assert truth.any() and (image[truth] >= 235).all()
    assert np.median(image[:60]) < 40 and np.median(image[-60:]) < 40  # dark sky and road
    with pytest.raises(ValueError, match="radius"):
        night_scene(radius=0)


def test_shipped_finds_the_sun_in_the_example(shipped):
    image, truth = example_scene()
    r = shipped.detect(image)
    assert r.has_glare
    # the sun's centre is glare, the road in front of the camera is not
    ys, xs = np.nonzero(image.min(axis=2) == 255)
    assert r.mask[int(ys.mean()), int(xs.mean())]
    assert not r.mask[-5:, :].any()
    assert r.regions and r.regions[0].area > 0.005 * truth.size


@pytest.mark.parametrize("camera, level", [("limited", 235), ("tinted", 230)])
def test_a_camera_that_clips_below_255_is_found_with_its_white_level(shipped, camera, level):
    """Limited-range video clips every channel at 235: no pixel reaches the shipped
    checks (a channel at full scale) until the white level says where the camera clips.
    White balance after clipping leaves highlights tinted, (255, 242, 230): their red
    channel is still at full scale, so they are found either way."""
    from dataclasses import replace

    from glaredet.synthetic import (
        GLARE_FREE_KINDS,
        glare_free_scene,
        limited_range,
        tinted_highlights,
    )

    cam = limited_range if camera == "limited" else tinted_highlights
    image, truth = example_scene()
    as_shipped = shipped.detect(cam(image))
    if camera == "limited":
        assert not as_shipped.has_glare  # no pixel reaches the clipping checks
    else:
        assert as_shipped.has_glare and as_shipped.mask[truth].mean() > 0.5
    det = GlareDetector.from_pretrained()
    det.decision = replace(det.decision, white_level=level)
    r = det.detect(cam(image))
    assert r.has_glare and r.mask[truth].mean() > 0.5
    assert not any(det.detect(cam(glare_free_scene(k))).has_glare for k in GLARE_FREE_KINDS)
    assert not any(shipped.detect(cam(glare_free_scene(k))).has_glare for k in GLARE_FREE_KINDS)


def test_a_12bit_mono_camera_file_is_read_and_its_glare_found(shipped, tmp_path):
    import cv2
    from PIL import Image

    from glaredet.io import read_image

    image, truth = example_scene()
    mono12 = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.uint32) * 4095 // 255
    Image.fromarray(mono12.astype(np.uint16)).save(tmp_path / "mono12.png")
    r = shipped.detect(read_image(tmp_path / "mono12.png"))
    assert r.has_glare and r.mask[truth].mean() > 0.5
