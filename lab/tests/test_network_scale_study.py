"""Deciding at network scale against the decision at the output size (the reference kept
in lab.studies.network_scale), on generated scenes."""

from __future__ import annotations

import numpy as np
import pytest

from glaredet import GlareDetector
from glaredet.decision import DecisionConfig, decide
from glaredet.preprocess import resize_long_side
from glaredet.synthetic import GLARE_FREE_KINDS, example_scene, glare_free_scene, night_scene
from lab.studies.network_scale import compare, decide_at_output_size, summarise

# the bound stated in docs/DESIGN.md, Decision: on generated scenes the masks agree to this IoU
IOU_BOUND = 0.99


def scenes() -> list[np.ndarray]:
    out = []
    for w, h in ((640, 480), (1280, 720), (97, 61)):
        out += [example_scene(w, h, seed=s)[0] for s in range(2)]
        out += [glare_free_scene(k, w, h) for k in GLARE_FREE_KINDS]
        out.append(night_scene(w, h)[0])
    return out


@pytest.mark.parametrize("name", ["default", "fast"])
def test_network_scale_decision_keeps_has_glare_and_the_masks(name):
    det = GlareDetector.from_pretrained(name)
    rows = []
    for image in scenes():
        small = resize_long_side(image, det.config.input_size)
        size = (image.shape[1], image.shape[0])
        ref = decide_at_output_size(det.probability(image), det.decision, size, small)
        rows.append(compare(det.detect(image), ref))
    assert all(r["agree"] for r in rows)
    ious = [r["iou"] for r in rows if r["iou"] is not None]
    assert len(ious) >= 9 and min(ious) >= IOU_BOUND  # every glare scene at three sizes
    assert summarise(rows)["has_glare_agree"] == 1.0


def test_the_reference_grows_and_labels_at_the_output_size():
    """The reference is the earlier path: at the map's own size it is decide itself."""
    rng = np.random.default_rng(3)
    prob = np.clip(rng.normal(0.3, 0.3, (40, 60)), 0, 1).astype(np.float32)
    d = DecisionConfig(p_min=0.6, min_area=0.0, min_saturated=0, grow_to=0.4)
    ref = decide_at_output_size(prob, d, (60, 40))
    new = decide(prob, d)
    assert np.array_equal(ref.mask, new.mask) and ref.regions == new.regions
    assert ref.found_fraction == new.found_fraction
