"""Bright is not glare: the shipped model's false-alarm rate on glare-free images."""

from __future__ import annotations

import numpy as np
import pytest

from glaredet import GlareDetector
from glaredet.detector import PRETRAINED
from glaredet.synthetic import GLARE_FREE_KINDS, glare_free_scene
from lab.glarefree import false_alarm_rate, glare_free_crops, held_out_crops

# Synthetic bright scenes (overcast, clouds, a white car and wall, snow): the 5% target.
MAX_FALSE_ALARMS = 0.05
# Real glare-free crops cut from glare photos: the 8-fold CV of each shipped model's recipe
# and decision measured their false-alarm rate (173 crops; results/cv_default_r256_lite0,
# results/cv_fast_rerun, "false_alarm_rate"); the shipped
# weights flag at most 1 of the crops of their held-out images (results/bench_false_alarms.json).
# This bound guards against regressions (see docs/RESULTS.md).
MAX_FALSE_ALARMS_REAL_CROPS = 0.10


@pytest.fixture(scope="module", params=list(PRETRAINED))
def detector(request):
    return GlareDetector.from_pretrained(request.param)


def test_glare_free_crops_hold_no_glare():
    img = np.zeros((200, 300, 3), np.uint8)
    mask = np.zeros((200, 300), bool)
    mask[10:40, 10:40] = True
    crops = list(glare_free_crops(img, mask, fraction=0.3, max_crops=3))
    assert crops and all(c.shape == (60, 90, 3) for c in crops)
    assert list(glare_free_crops(img, np.ones((200, 300), bool))) == []


def test_overexposed_scenes_clip_whites_and_nothing_else():
    for kind in GLARE_FREE_KINDS:
        plain = glare_free_scene(kind, seed=1)
        assert (plain.min(axis=2) == 255).mean() < 0.001  # hardly anything clips
        assert np.array_equal(glare_free_scene(kind, seed=1, exposure=1.0), plain)
        over = glare_free_scene(kind, seed=1, exposure=1.2)
        assert over.shape == plain.shape and over.dtype == np.uint8
        assert (over.min(axis=2) == 255).mean() > 0.005  # white things clip
        assert (over >= plain).all()
    with pytest.raises(ValueError, match="exposure"):
        glare_free_scene("snow", exposure=0)


def test_synthetic_glare_free_scenes(detector):
    scenes = [glare_free_scene(k, seed=s) for k in GLARE_FREE_KINDS for s in range(5)]
    rate, alarms, n = false_alarm_rate(detector, scenes)
    assert n == 20
    assert rate <= MAX_FALSE_ALARMS, f"{alarms}/{n} glare-free synthetic scenes flagged"


# Over-exposed glare-free scenes (x1.2: white clouds, car, wall and snow clip): a known
# weakness (README, Known limits). The white-clipping check alone let 11 (default) and 15
# (fast) of the 20 through; with the surround check 5 and 6 are flagged. This bound guards it.
MAX_FALSE_ALARMS_OVEREXPOSED = 0.35


def test_overexposed_glare_free_scenes(detector):
    scenes = [glare_free_scene(k, seed=s, exposure=1.2) for k in GLARE_FREE_KINDS for s in range(5)]
    rate, alarms, n = false_alarm_rate(detector, scenes)
    assert rate <= MAX_FALSE_ALARMS_OVEREXPOSED, f"{alarms}/{n} over-exposed scenes flagged"


def test_real_glare_free_crops_of_held_out_images(detector, dataset_dir):
    """Crops with no glare (and a margin) from the images the shipped model held out."""
    val_ids = set(detector.info["val_ids"])  # the training record of its config.json
    assert val_ids, "the shipped model records its held-out validation images"
    crops = held_out_crops(dataset_dir, val_ids)
    assert len(crops) >= 10
    rate, alarms, n = false_alarm_rate(detector, crops)
    assert rate <= MAX_FALSE_ALARMS_REAL_CROPS, f"{alarms}/{n} glare-free crops flagged"


def test_cameras_that_clip_below_255():
    from glaredet.synthetic import limited_range, tinted_highlights

    img = np.random.default_rng(0).integers(0, 256, (5, 6, 3), dtype=np.uint8)
    lim = limited_range(img)
    assert lim.dtype == np.uint8 and lim.min() >= 16 and lim.max() <= 235
    assert limited_range(np.full((1, 1, 3), 255, np.uint8)).max() == 235
    tint = tinted_highlights(np.full((2, 2, 3), 255, np.uint8), (1.0, 0.9, 0.8))
    assert tint[0, 0].tolist() == [255, 230, 204]
    for bad in ((1.0, 1.0), (1.0, 0.0, 1.0), (1.2, 1.0, 1.0)):
        with pytest.raises(ValueError, match="gains"):
            tinted_highlights(img, bad)
