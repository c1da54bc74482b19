"""The shipped models' decisions are the ones their cross-validations chose."""

import json
from pathlib import Path

import pytest

from glaredet.detector import pretrained_dir
from lab.report import SHIPPED_CV_FILES
from lab.selection import GROW_ALL_KEY


@pytest.mark.parametrize("name", sorted(SHIPPED_CV_FILES))
def test_shipped_decision_is_the_cross_validated_choice(name):
    """A shipped model's decision is the one chosen on all 199 out-of-fold images of its
    8-fold CV (its recipe's, or its members' averaged for the ensemble): the CV's floor
    p_min and the white-clipping checks chosen at it (``set-decision --floor cv --checks
    white``); the default's found regions also grow to the level the CV chose for its
    recall (``--grow``), the others' do not."""
    results = Path(__file__).parents[2] / "results"
    cv = json.loads((results.parent / SHIPPED_CV_FILES[name]).read_text())
    dec = json.loads((pretrained_dir(name) / "config.json").read_text())["decision"]
    assert dec["method"] == "otsu+floor"
    assert dec["p_min"] == cv["gate"]["cv_floor_p_min_chosen_on_all_folds"]
    chosen = cv["gate"]["cv_floor_white_chosen_on_all_folds"]
    grow = cv["gate"][GROW_ALL_KEY] if name == "default" else 1.0
    assert dec.get("grow_to", 1.0) == grow and (grow < 1.0) == (name == "default")
    gate = dict(zip(cv["gate"]["fields"], chosen, strict=True))
    assert {k: dec[k] for k in gate} == gate and dec["saturation_channel"] == "min"
