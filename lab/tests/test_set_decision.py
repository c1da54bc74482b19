"""``python -m lab set-decision``: a model's decision checks, as a cross-validation chose them."""

import torch

from glaredet.model import ModelConfig, build_model


def test_set_decision_from_cv(tmp_path):
    import json as _json

    from glaredet.decision import DecisionConfig
    from glaredet.modelio import read_model_files, save_model
    from lab.cli import main

    torch.manual_seed(0)
    d = save_model(
        tmp_path / "m",
        build_model(ModelConfig(("rgb",), width=2, depth=2, input_size=32)),
        DecisionConfig(p_min=0.6),
    )
    cv = tmp_path / "cv.json"
    cv.write_text(_json.dumps({"gate": {"chosen_on_all_folds": [0.02, 0.05, "min", 235]}}))
    assert main(["set-decision", str(d), "--from-cv", str(cv)]) == 0
    got = read_model_files(d).decision
    assert (got.p_min, got.min_area, got.min_saturated) == (0.6, 0.02, 0.05)
    assert (got.saturation_channel, got.saturation_level) == ("min", 235)
    assert got.max_surround == 256  # a gate stored before the surround check: no check
    gate = [0.02, 0.05, "min", 235, 240]
    cv.write_text(_json.dumps({"gate": {"chosen_on_all_folds": gate}}))
    assert main(["set-decision", str(d), "--from-cv", str(cv)]) == 0
    assert read_model_files(d).decision.max_surround == 240
    budget = [0.01, 0.005, "max", 250, 250]
    cv.write_text(
        _json.dumps(
            {"gate": {"chosen_on_all_folds": gate, "budget_5pct_chosen_on_all_folds": budget}}
        )
    )
    assert main(["set-decision", str(d), "--from-cv", str(cv), "--rule", "alarm-budget"]) == 0
    got = read_model_files(d).decision
    assert (got.min_area, got.saturation_channel, got.max_surround) == (0.01, "max", 250)
    # --floor cv: the floor and the checks chosen at it on the CV's out-of-fold images
    at_floor = [0.005, 0.005, "min", 245, 240]
    cv.write_text(
        _json.dumps(
            {
                "gate": {
                    "chosen_on_all_folds": gate,
                    "cv_floor_chosen_on_all_folds": at_floor,
                    "cv_floor_p_min_chosen_on_all_folds": 0.7,
                }
            }
        )
    )
    assert main(["set-decision", str(d), "--from-cv", str(cv), "--floor", "cv"]) == 0
    got = read_model_files(d).decision
    assert (got.p_min, got.min_area, got.saturation_level) == (0.7, 0.005, 245)
    assert got.max_surround == 240
    budget_at = [0.01, 0.005, "max", 250, 250]
    doc = _json.loads(cv.read_text())
    doc["gate"]["cv_floor_budget_5pct_chosen_on_all_folds"] = budget_at
    cv.write_text(_json.dumps(doc))
    args = ["set-decision", str(d), "--from-cv", str(cv), "--floor", "cv", "--rule", "alarm-budget"]
    assert main(args) == 0
    got = read_model_files(d).decision
    assert (got.p_min, got.min_area, got.saturation_channel) == (0.7, 0.01, "max")
    # --checks white: the white-clipping checks chosen at the CV's floor
    args = ["set-decision", str(d), "--from-cv", str(cv), "--floor", "cv", "--checks", "white"]
    before = (d / "config.json").read_bytes()
    assert main(args) == 2  # a file assembled before the white-clipping choice
    assert main([*args[:-4], "--checks", "white"]) == 2  # the white checks need --floor cv
    assert (d / "config.json").read_bytes() == before
    doc["gate"]["cv_floor_white_chosen_on_all_folds"] = [0.02, 0.005, "min", 250, 256]
    doc["gate"]["cv_floor_budget_5pct_white_chosen_on_all_folds"] = [0.01, 0.02, "min", 245, 240]
    cv.write_text(_json.dumps(doc))
    assert main(args) == 0
    got = read_model_files(d).decision
    assert (got.p_min, got.min_area, got.saturation_level, got.max_surround) == (
        0.7,
        0.02,
        250,
        256,
    )
    assert main([*args, "--rule", "alarm-budget"]) == 0
    got = read_model_files(d).decision
    assert (got.min_saturated, got.saturation_level, got.max_surround) == (0.02, 245, 240)
    before = (d / "config.json").read_bytes()
    # a file assembled before the out-of-fold floor existed: refused, the model unchanged
    cv.write_text(_json.dumps({"gate": {"chosen_on_all_folds": gate}}))
    assert main(["set-decision", str(d), "--from-cv", str(cv), "--floor", "cv"]) == 2
    assert (d / "config.json").read_bytes() == before
    cv.write_text("{}")
    assert main(["set-decision", str(d), "--from-cv", str(cv)]) == 2
    cv.write_text(_json.dumps({"gate": {"chosen_on_all_folds": gate}}))
    assert main(["set-decision", str(d), "--from-cv", str(cv), "--p-min", "1.5"]) == 2
    assert (d / "config.json").read_bytes() == before
    assert main(["set-decision", str(d), "--from-cv", str(cv), "--p-min", "0.65"]) == 0
    got = read_model_files(d).decision
    assert (got.p_min, got.min_area, got.max_surround) == (0.65, 0.02, 240)
    before = (d / "config.json").read_bytes()
    cv.write_text("{not json")
    assert main(["set-decision", str(d), "--from-cv", str(cv)]) == 2
    assert (d / "config.json").read_bytes() == before
    # --grow: the growth level chosen on all folds, with the floor and checks
    args = ["set-decision", str(d), "--from-cv", str(cv), "--floor", "cv", "--checks", "white"]
    cv.write_text(_json.dumps(doc))
    assert main([*args, "--grow"]) == 2  # assembled before the growth level existed
    assert (d / "config.json").read_bytes() == before
    doc["gate"]["cv_floor_grow_to_chosen_on_all_folds"] = 0.3
    cv.write_text(_json.dumps(doc))
    assert main([*args, "--grow"]) == 0
    got = read_model_files(d).decision
    assert (got.p_min, got.grow_to, got.min_area) == (0.7, 0.3, 0.02)
    assert main(args) == 0 and read_model_files(d).decision.grow_to == 1.0


def test_set_decision_rules_are_named_by_what_they_choose(tmp_path, capsys):
    import json as _json

    import pytest

    from glaredet.decision import DecisionConfig
    from glaredet.modelio import read_model_files, save_model
    from lab.cli import main

    d = save_model(
        tmp_path / "m",
        build_model(ModelConfig(("rgb",), width=2, depth=2, input_size=32)),
        DecisionConfig(p_min=0.6),
    )
    gate = [0.02, 0.05, "min", 235, 240]
    budget = [0.01, 0.005, "max", 250, 250]
    cv = tmp_path / "cv.json"
    doc = {"gate": {"chosen_on_all_folds": gate, "budget_5pct_chosen_on_all_folds": budget}}
    cv.write_text(_json.dumps(doc))
    assert main(["set-decision", str(d), "--from-cv", str(cv), "--rule", "f1-minus-alarms"]) == 0
    assert read_model_files(d).decision.min_area == 0.02
    with pytest.raises(SystemExit):  # the old names are gone: "default" is the shipped model
        main(["set-decision", str(d), "--from-cv", str(cv), "--rule", "default"])
    assert "invalid choice" in capsys.readouterr().err
