"""lab.index: the table of a results folder's cross-validations, on a hand-made folder."""

import json

from glaredet.training import RECIPES
from lab.index import headline_rows, markdown, stamp_recipe_files


def _image(i, f1, fold=0):
    return {"id": f"i{i}", "fold": fold, "precision": f1, "recall": f1, "f1": f1,
            "accuracy": 1.0, "iou": f1, "tp": 1, "fp": 0, "fn": 0, "tn": 1,
            "otsu": {"precision": 1.0, "recall": 1.0, "f1": 0.25, "accuracy": 1.0,
                     "iou": 1.0, "tp": 1, "fp": 0, "fn": 0, "tn": 1}}  # fmt: skip


def test_rows_of_assembled_files_and_stopped_probes(tmp_path):
    model, tcfg = RECIPES["fast"]
    doc = {
        "recipe_name": "fast",
        "model": model.to_dict(),
        "train": tcfg.to_dict(),
        "combo": "rgb+photometric",
        "images": [_image(0, 0.5), _image(1, 0.7)],
    }
    (tmp_path / "cv_fast").mkdir()
    (tmp_path / "cv_fast" / "rgb+photometric.json").write_text(json.dumps(doc))
    stale = dict(doc, train={**doc["train"], "epochs": 3}, recipe_name="fast")
    (tmp_path / "cv_old").mkdir()
    (tmp_path / "cv_old" / "rgb+photometric.json").write_text(json.dumps(stale))
    probe = tmp_path / "cv_default_r256" / "parts" / "rgb+photometric"
    probe.mkdir(parents=True)
    (probe / "fold_0.json").write_text(json.dumps({"images": [_image(0, 0.4)]}))
    rows = {r["folder"]: r for r in headline_rows(tmp_path)}
    assert rows["cv_fast"]["file"] == "fast.json" and rows["cv_fast"]["images"] == 2
    assert abs(rows["cv_fast"]["default"] - 0.6) < 1e-9 and rows["cv_fast"]["otsu"] == 0.25
    assert rows["cv_fast"]["cv_floor"] is None
    assert rows["cv_old"]["file"] == ""  # an edited recipe matches no file
    assert rows["cv_default_r256"]["file"] == "sep256.json"  # the probe's former name
    assert rows["cv_default_r256"]["combo"] == "rgb+photometric (folds 0 only)"
    table = markdown(list(rows.values()))
    assert table.count("\n") == 4 and "| 0.6000 |" in table
    # --stamp records the matching recipe file in the matching file alone, once
    before = (tmp_path / "cv_old" / "rgb+photometric.json").read_bytes()
    assert stamp_recipe_files(tmp_path) == [tmp_path / "cv_fast" / "rgb+photometric.json"]
    stamped = json.loads((tmp_path / "cv_fast" / "rgb+photometric.json").read_text())
    assert stamped["recipe_file"] == "src/glaredet/recipes/fast.json"
    assert {k: v for k, v in stamped.items() if k != "recipe_file"} == doc
    assert (tmp_path / "cv_old" / "rgb+photometric.json").read_bytes() == before
    assert stamp_recipe_files(tmp_path) == []
