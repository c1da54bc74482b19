"""The shipped models' decisions are the ones their cross-validations chose, with the
white-clipping rule that the other cameras' frames chose (``lab.studies.white_channel``)."""

import json
from pathlib import Path

import pytest

from glaredet.detector import pretrained_dir
from lab.report import SHIPPED_CV_FILES
from lab.selection import GROW_ALL_KEY

# the white-clipping rule of both shipped models (set-decision --white max@254): a region
# is washed out where a channel is within a code value of full scale
SHIPPED_WHITE = {"saturation_channel": "max", "saturation_level": 254}


@pytest.mark.parametrize("name", sorted(SHIPPED_CV_FILES))
def test_shipped_decision_is_the_cross_validated_choice(name):
    """A shipped model's decision is the one chosen on all 199 out-of-fold images of its
    8-fold CV (its recipe's, or its members' averaged for the ensemble): the CV's floor
    p_min and the white-clipping checks chosen at it (``set-decision --floor cv --checks
    white``), the white-clipping rule then read as :data:`SHIPPED_WHITE` (``--white``);
    the default's found regions also grow to the level the CV chose for its recall
    (``--grow``), the others' do not."""
    results = Path(__file__).parents[2] / "results"
    cv = json.loads((results.parent / SHIPPED_CV_FILES[name]).read_text())
    dec = json.loads((pretrained_dir(name) / "config.json").read_text())["decision"]
    assert dec["method"] == "otsu+floor"
    assert dec["p_min"] == cv["gate"]["cv_floor_p_min_chosen_on_all_folds"]
    chosen = cv["gate"]["cv_floor_white_chosen_on_all_folds"]
    grow = cv["gate"][GROW_ALL_KEY] if name == "default" else 1.0
    assert dec.get("grow_to", 1.0) == grow and (grow < 1.0) == (name == "default")
    gate = dict(zip(cv["gate"]["fields"], chosen, strict=True))
    assert gate["saturation_channel"] == "min"  # the CV's grid: every channel clipped
    gate.update(SHIPPED_WHITE)
    assert {k: dec[k] for k in gate} == gate


@pytest.mark.parametrize("name", sorted(SHIPPED_CV_FILES))
def test_the_shipped_white_rule_is_the_one_the_other_cameras_were_measured_with(name):
    """The committed study of the white-clipping rule measured the rule that ships, beside
    the CV's own (min@245), each on the same frames."""
    results = Path(__file__).parents[2] / "results"
    study = "study_white_channel.json" if name == "default" else f"study_white_channel_{name}.json"
    path = results / study
    doc = json.loads(path.read_text())
    rules = doc["rules"]
    assert rules["max@254"] == SHIPPED_WHITE and "min@245" in rules
    assert doc["model"] == name
