from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import lab.experiments as ex
from glaredet.dataset import make_folds, save_folds
from glaredet.decision import P_MIN_GRID
from glaredet.errors import GlareDetError
from glaredet.metrics import summarize
from glaredet.modelio import read_model_files
from glaredet.training import RECIPES
from lab.report import (
    REPORTED_RESULTS,
    decision_table,
    load_paper_table,
    load_results,
    markdown_table,
    paper_combo,
    paper_comparison,
    write_report,
)
from lab.selection import GROW_LEVELS, WHITE_GRID
from lab.tests.helpers import run_tiny_cv
from tests.helpers import make_synthetic_dataset

PAPER = """representations,precision,precision_std,recall,recall_std,f1,f1_std,accuracy,accuracy_std
RGB,0.4979,0.2875,0.5756,0.2620,0.4352,0.1838,0.8831,0.0836
RGB+G,0.4458,0.2520,0.7616,0.1772,0.4927,0.1894,0.8695,0.0848
"""


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("cv")
    data = make_synthetic_dataset(root / "data", n=6)
    folds = make_folds([f"try_{i:03d}" for i in range(6)], k=2, seed=0)
    save_folds(root / "folds.json", folds)
    return root, data


def _tiny_train():
    return replace(RECIPES["tiny"][1], threads=1)


def test_cv_end_to_end_resume_and_no_leak(setup, monkeypatch):
    root, data = setup
    out = root / "results"
    seen_train: list[set[str]] = []
    real_train = ex.train_prepared

    def spy(prepared, *a, **kw):
        seen_train.append({p.id for p in prepared})
        return real_train(prepared, *a, **kw)

    monkeypatch.setattr(ex, "train_prepared", spy)
    # only fold 0 first: nothing assembled yet
    assert run_tiny_cv(root, data, only_folds=[0], train=_tiny_train()) is None
    assert (out / "parts" / "rgb" / "fold_0.json").exists()
    doc = run_tiny_cv(root, data, train=_tiny_train())
    assert len(seen_train) == 2  # fold 0 was not redone
    folds = json.loads((root / "folds.json").read_text())["folds"]
    for k, ids in enumerate(seen_train):
        assert not ids & set(folds[k if k == 0 else 1])
    assert doc is not None and (out / "rgb.json").exists()
    assert len(doc["images"]) == 6
    rec = doc["images"][0]
    assert {
        "id",
        "fold",
        "precision",
        "recall",
        "f1",
        "accuracy",
        "iou",
        "otsu",
        "fixed_0.5",
        "cv_floor",
        "default_cv_floor",
        "budget_5pct_cv_floor",
        "default_white_cv_floor",
        "budget_5pct_white_cv_floor",
        "cv_floor_grow",
        "default_white_cv_floor_grow",
    } <= set(rec)
    # the growth level: chosen on the other fold per fold, on both for shipping, from the grid
    levels = list(doc["gate"]["cv_floor_grow_to_nested_per_fold"].values())
    assert len(levels) == 2 and set(levels) <= set(GROW_LEVELS)
    assert doc["gate"]["cv_floor_grow_to_chosen_on_all_folds"] in GROW_LEVELS
    table = doc["gate"]["cv_floor_grow_table_all_folds"]
    assert [r["grow_to"] for r in table] == list(GROW_LEVELS)
    # the floor chosen out of fold: per fold on the other fold, and on both for shipping
    gate = doc["gate"]
    assert sorted(gate["cv_floor_p_min_nested_per_fold"]) == ["0", "1"]
    assert gate["cv_floor_p_min_chosen_on_all_folds"] in P_MIN_GRID
    assert len(gate["cv_floor_chosen_on_all_folds"]) == 5
    assert len(gate["cv_floor_budget_5pct_chosen_on_all_folds"]) == 5
    # the white-clipping checks: every choice, nested or on both folds, clips min(R, G, B)
    white = [gate["cv_floor_white_chosen_on_all_folds"]]
    white += [gate["cv_floor_budget_5pct_white_chosen_on_all_folds"]]
    white += list(gate["cv_floor_white_nested_per_fold"].values())
    white += list(gate["cv_floor_budget_5pct_white_nested_per_fold"].values())
    assert len(white) == 6 and all(tuple(g) in WHITE_GRID and g[2] == "min" for g in white)
    assert {"cv_floor", "default_cv_floor"} <= set(doc["summary"])
    # a third run does nothing new
    run_tiny_cv(root, data, train=_tiny_train())
    assert len(seen_train) == 2
    # each fold record's images carry that fold, as the assembled file's do
    for k in (0, 1):
        part = json.loads((root / "results" / "parts" / "rgb" / f"fold_{k}.json").read_text())
        assert part["fold"] == k and {r["fold"] for r in part["images"]} == {k}


def test_report_reproduces_summary(setup, tmp_path):
    root, data = setup
    # runs the CV if the test above has not (finished folds are reused, not redone)
    run_tiny_cv(root, data, train=_tiny_train())
    res = load_results(root / "results")
    doc = json.loads((root / "results" / "rgb.json").read_text())
    s = summarize(doc["images"])
    assert res["rgb"]["summary"]["default"]["f1"] == pytest.approx(s["f1"])
    assert s["f1"] == pytest.approx(np.mean([r["f1"] for r in doc["images"]]))
    (tmp_path / "t1.csv").write_text(PAPER)
    paper = load_paper_table(tmp_path / "t1.csv")
    table = markdown_table(res, paper)
    assert f"{s['f1']:.4f}" in table and "0.4352" in table
    text = write_report(
        [root / "results"], tmp_path / "t1.csv", tmp_path / "R.md", tmp_path / "fig"
    )
    assert (tmp_path / "fig" / "f1.png").exists() and "rgb" in text
    cvf = summarize(doc["images"], key="default_cv_floor")
    assert res["rgb"]["summary"]["default_cv_floor"]["f1"] == pytest.approx(cvf["f1"])
    assert "default_cv_floor: F1" in decision_table(res)
    # a file from before the out-of-fold floor: no such column, no error
    old = {k: v for k, v in res["rgb"].items() if k != "summary"}
    old["summary"] = {k: v for k, v in res["rgb"]["summary"].items() if "cv_floor" not in k}
    assert "cv_floor" not in decision_table({"rgb": old})
    # the figures show only the folder named for them (here one without results: none)
    (tmp_path / "empty").mkdir()
    write_report(
        [root / "results"],
        tmp_path / "t1.csv",
        tmp_path / "R2.md",
        tmp_path / "fig2",
        figures_from=tmp_path / "empty",
    )
    assert (tmp_path / "R2.md").read_text() == text and not (tmp_path / "fig2").exists()


def test_reported_results_are_the_full_cross_validations():
    """`python -m lab report` reads, by default, every committed results/cv* folder that holds
    an assembled CV file, and none of the stopped probes (fold records under parts/ only):
    a finished CV cannot be left out of results/REPORT.md."""
    from pathlib import Path

    results = Path(__file__).resolve().parents[2] / "results"
    full = {
        f"results/{d.name}" for d in results.glob("cv*") if d.is_dir() and any(d.glob("*.json"))
    }
    assert full, "no committed cross-validation results found"
    assert set(REPORTED_RESULTS) == full
    assert len(REPORTED_RESULTS) == len(full)  # each once


def test_cli_report(setup, tmp_path, capsys):
    from lab.cli import main

    root, data = setup
    run_tiny_cv(root, data, train=_tiny_train())  # reused if the tests above ran it
    (tmp_path / "t1.csv").write_text(PAPER)
    res = str(root / "results")
    args = ["report", res, "--paper", str(tmp_path / "t1.csv"), "--out", str(tmp_path / "R.md")]
    rc = main([*args, "--figures", str(tmp_path / "fig"), "--figures-from", res, "--by-size"])
    assert rc == 0 and "rgb" in capsys.readouterr().out
    assert (tmp_path / "R.md").exists()
    assert sorted(f.name for f in (tmp_path / "fig").iterdir()) == [
        "accuracy.png",
        "f1.png",
        "precision.png",
        "recall.png",
    ]
    # an --out that is a directory: one line saying so, non-zero, nothing written into it
    (tmp_path / "d").mkdir()
    bad = [*args[:-1], str(tmp_path / "d"), "--figures", str(tmp_path / "d" / "fig")]
    capsys.readouterr()
    assert main(bad) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a directory" in err[0], err
    assert list((tmp_path / "d").iterdir()) == []


def test_paper_names():
    assert paper_combo("RGB+G") == "rgb+photometric"
    assert paper_combo("G+HSV+C") == "hsv+contrast+photometric"
    assert ex.combo_name(["photometric", "rgb"]) == "rgb+photometric"


def test_baselines(setup, tmp_path):
    root, data = setup
    doc = ex.run_baseline(data, "baseline-v240", root / "folds.json", tmp_path, progress=False)
    assert len(doc["images"]) == 6 and doc["summary"]["default"]["images"] == 6
    img = np.zeros((4, 4, 3), np.uint8)
    img[0, 0] = 250
    assert ex.baseline_mask(img, "baseline-v240").sum() == 1
    assert ex.baseline_mask(img, "baseline-photometric-otsu").shape == (4, 4)
    with pytest.raises(ValueError):
        ex.baseline_mask(img, "nope")


def test_cv_retrains_fold_models_lost_with_a_fresh_checkout(setup, tmp_path, monkeypatch):
    """The fold records are committed, the fold models (runs/) are not: scoring a CV in a
    fresh checkout retrains the models that are missing, and (training being deterministic
    on one machine) gets the same records back; with ``only_folds`` only theirs."""
    import shutil

    root, data = setup

    def run(work, **kw):
        return ex.run_cv(
            data,
            "rgb",
            "tiny",
            root / "folds.json",
            tmp_path / "results",
            work,
            progress=False,
            train_override=_tiny_train(),
            **kw,
        )

    first = run(tmp_path / "work")
    assert first is not None
    trained: list[int] = []
    real_train = ex.train_prepared
    monkeypatch.setattr(
        ex, "train_prepared", lambda p, *a, **kw: trained.append(len(p)) or real_train(p, *a, **kw)
    )
    # a fresh checkout: the records and the assembled file, but fold 1's model gone
    (tmp_path / "results" / "rgb.json").unlink()
    shutil.rmtree(ex.fold_dir(tmp_path / "work", "tiny", "rgb", 1))
    lines: list[str] = []
    again = run(tmp_path / "work", log=lines.append)
    assert len(trained) == 1 and any(
        "fold 1: its record is stored but its model" in s for s in lines
    )
    assert again is not None and again["images"] == first["images"]
    assert (ex.fold_dir(tmp_path / "work", "tiny", "rgb", 1) / "config.json").is_file()
    # nothing lost: nothing retrained
    (tmp_path / "results" / "rgb.json").unlink()
    assert run(tmp_path / "work") is not None and len(trained) == 1
    # --folds: a lost model of a fold not asked for is not retrained, and the file waits
    (tmp_path / "results" / "rgb.json").unlink()
    shutil.rmtree(ex.fold_dir(tmp_path / "work", "tiny", "rgb", 1))
    lines.clear()
    assert run(tmp_path / "work", only_folds=[0], log=lines.append) is None
    assert len(trained) == 1 and not (tmp_path / "results" / "rgb.json").exists()
    assert any("the models of folds [1] are not under" in s for s in lines)
    again = run(tmp_path / "work", only_folds=[1])
    assert len(trained) == 2 and again is not None and again["images"] == first["images"]
    # a retraining stopped part of the way leaves a model: it is no finished fold
    _rewind_checkpoint(ex.fold_dir(tmp_path / "work", "tiny", "rgb", 0))
    assert not ex.has_model(ex.fold_dir(tmp_path / "work", "tiny", "rgb", 0))
    (tmp_path / "results" / "rgb.json").unlink()
    assert run(tmp_path / "work") is not None and len(trained) == 3


def test_cv_keeps_fold_models_for_a_fresh_checkout(setup, tmp_path, monkeypatch):
    """``keep_dir``: each finished fold's model (config and weights, no checkpoint) is kept
    in a committed folder, those trained before it was given too; a fresh checkout without
    ``runs/`` scores the CV from them with the same records, retraining nothing."""
    import shutil

    root, data = setup

    def run(keep=True, **kw):
        kept = tmp_path / "kept" if keep else None
        return run_tiny_cv(root, data, _tiny_train(), out=tmp_path, keep_dir=kept, **kw)

    first = run(keep=False)
    assert first is not None and not (tmp_path / "kept").exists()
    trained: list[int] = []
    real_train = ex.train_prepared
    monkeypatch.setattr(
        ex, "train_prepared", lambda p, *a, **kw: trained.append(len(p)) or real_train(p, *a, **kw)
    )
    (tmp_path / "results" / "rgb.json").unlink()
    assert run(only_folds=[0]) is not None and trained == []
    kept = ex.kept_dir(tmp_path / "kept", "tiny", "rgb", 1)
    assert sorted(p.name for p in kept.iterdir()) == ["config.json", "model.safetensors"]
    # a fresh checkout: the records, the kept models, no work folder
    shutil.rmtree(tmp_path / "work")
    (tmp_path / "results" / "rgb.json").unlink()
    again = run()
    assert trained == [] and again is not None and again["images"] == first["images"]
    assert ex.finished_model(tmp_path / "work", tmp_path / "kept", "tiny", "rgb", 1) == kept
    # a kept model that lost its weights is no finished fold: that fold is retrained
    (kept / "model.safetensors").unlink()
    (tmp_path / "results" / "rgb.json").unlink()
    assert run() is not None and len(trained) == 1
    assert ex.has_model(kept)


def _rewind_checkpoint(d):
    """Set the checkpoint under ``d`` back to epoch 0, as a training stopped at once."""
    from safetensors import safe_open
    from safetensors.numpy import save_file

    path = d / "checkpoint.safetensors"
    with safe_open(str(path), framework="numpy") as f:
        meta, tensors = f.metadata(), {k: f.get_tensor(k) for k in f.keys()}
    state = json.loads(meta["state"])
    assert state["epoch"] == state["train_config"]["epochs"] > 0
    save_file(tensors, str(path), metadata={**meta, "state": json.dumps({**state, "epoch": 0})})


def test_results_of_another_recipe_are_not_reused(setup):
    root, data = setup
    run_tiny_cv(root, data, train=_tiny_train())
    other = replace(_tiny_train(), lr=0.123)
    with pytest.raises(ex.GlareDetError, match="another recipe"):
        run_tiny_cv(root, data, train=other)


def test_frames_flagged_counts_non_empty_masks():
    from lab.report import frames_flagged

    recs = [
        {"tp": 5, "fp": 0, "otsu": {"tp": 0, "fp": 3}},
        {"tp": 0, "fp": 2, "otsu": {"tp": 1, "fp": 0}},
        {"tp": 0, "fp": 0, "otsu": {"tp": 0, "fp": 0}},
        {"tp": 0, "fp": 0, "otsu": {"tp": 0, "fp": 1}},
    ]
    assert frames_flagged(recs) == pytest.approx(0.5)
    assert frames_flagged(recs, "otsu") == pytest.approx(0.75)


def test_paper_comparison_counts_combinations_at_or_above_the_paper():
    paper = {
        "rgb": {"f1": 0.40},
        "hsv": {"f1": 0.50},
        "rgb+photometric": {"f1": 0.45},
    }

    def doc(otsu, floor):
        return {"recipe_name": "r", "summary": {"otsu": {"f1": otsu}, "floor_only": {"f1": floor}}}

    results = {
        "rgb": doc(0.40, 0.41),  # equal counts as at or above
        "hsv": doc(0.45, 0.55),  # below with plain Otsu, above with the floor
        "contrast+photometric": doc(0.9, 0.9),  # not in the paper: not compared
    }
    table, beat, beat_floor, n = paper_comparison(results, paper)
    assert (beat, beat_floor, n) == (1, 2, 2)
    assert "| `hsv` | r | 0.5000 | 0.4500 | -0.0500 | 0.5500 | +0.0500 |" in table
    assert "contrast+photometric" not in table


def test_ensemble_cv_of_one_model_twice_is_that_model(setup, tmp_path):
    root, data = setup
    doc = run_tiny_cv(root, data, train=_tiny_train())  # reused if the tests above ran it
    ens = ex.run_ensemble_cv(
        data,
        [("tiny", "rgb"), ("tiny", ["rgb"])],
        root / "folds.json",
        tmp_path,
        root / "work",
        progress=False,
    )
    assert ens["combo"] == "ensemble-tiny.rgb-tiny.rgb"
    assert (tmp_path / "ensemble-tiny.rgb-tiny.rgb.json").exists()
    assert [m["combo"] for m in ens["members"]] == ["rgb", "rgb"]
    assert ens["images"] == doc["images"] and ens["summary"] == doc["summary"]
    # the report lists it beside the combinations
    assert "ensemble-tiny.rgb-tiny.rgb" in load_results(tmp_path)
    with pytest.raises(ex.GlareDetError, match="python -m lab cv"):
        ex.run_ensemble_cv(
            data,
            [("tiny", "rgb"), ("tiny", "hsv")],
            root / "folds.json",
            tmp_path,
            root / "work",
            progress=False,
        )


def test_cli_cv_ensemble(setup, tmp_path, capsys):
    from lab.cli import main

    root, data = setup
    run_tiny_cv(root, data, train=_tiny_train())
    common = ["cv-ensemble", "--data", str(data), "--folds-file", str(root / "folds.json")]
    common += ["--work", str(root / "work"), "--out", str(tmp_path)]
    assert main([*common, "--members", "tiny"]) == 2
    assert "RECIPE:REPRESENTATIONS" in capsys.readouterr().err
    assert main([*common, "--members", "tiny:rgb", "--name", "one"]) == 0
    assert "one: per-image F1" in capsys.readouterr().out
    assert (tmp_path / "one.json").exists()
    assert main([*common, "--members", "tiny:photometric"]) == 1
    assert (
        "no fold model" in capsys.readouterr().err
        and not (tmp_path / "ensemble-tiny.photometric.json").exists()
    )


def _committed_cv_files():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "results"
    out = []
    for f in sorted(root.glob("cv*/*.json")):
        doc = json.loads(f.read_text())
        one_network = "model" in doc and "members" not in doc and "members" not in doc["model"]
        if doc.get("recipe_name") and one_network:
            out.append(pytest.param(doc, id=f"{f.parent.name}/{f.name}"))
    return out


@pytest.mark.parametrize("doc", _committed_cv_files())
def test_committed_cv_files_match_their_recipes_as_committed(doc):
    """A committed CV file is the output of the committed code: the model and training
    configs it stores are its named recipe's today (an edited recipe would need its CV
    rerun), up to ``threads`` and fields added later at their neutral value."""
    from glaredet.training import recipe_identity
    from lab.recipes import recipe

    model, tcfg = recipe(doc["recipe_name"], doc["model"]["representations"])
    assert doc["model"] == model.to_dict()
    assert recipe_identity(doc["train"]) == tcfg.identity()
    from lab.recipes import current_name, recipe_path

    # and it records the file of that recipe (python -m lab.index --stamp for older files)
    assert doc["recipe_file"] == recipe_path(current_name(doc["recipe_name"]))


def test_the_committed_cv_files_are_found():
    # the shipped default's (and its CV again, fold models kept), its finished students'
    # (results/cv_student_*) and the 128-px one's network without a teacher, fast's (and
    # its CV again, fold models kept), the 15 of the Table I ablation, and RGB and HSV under
    # the first ablation recipe (results/cv)
    assert len(_committed_cv_files()) == 31


def test_cv_without_a_validation_set_trains_on_every_training_image(setup, tmp_path):
    """val_fraction=0: every training-fold image trains, the last epoch is kept, and the
    stored records are strict JSON (no NaN for the absent validation F1)."""
    root, data = setup
    train = replace(_tiny_train(), val_fraction=0.0, epochs=2)
    doc = ex.run_cv(
        data,
        "rgb",
        "tiny",
        root / "folds.json",
        tmp_path / "results",
        tmp_path / "work",
        progress=False,
        train_override=train,
    )
    assert doc is not None and len(doc["images"]) == 6
    for part in sorted((tmp_path / "results" / "parts" / "rgb").glob("fold_*.json")):
        stored = json.loads(part.read_text(), parse_constant=pytest.fail)
        assert stored["best_epoch"] == 2
    info = read_model_files(tmp_path / "work" / "tiny" / "rgb" / "fold_0").training
    assert info["val_ids"] == [] and info["train_ids"] == 3
    json.loads((tmp_path / "results" / "rgb.json").read_text(), parse_constant=pytest.fail)


def test_cv_distils_from_the_teachers_models_of_the_same_fold(setup, tmp_path, monkeypatch):
    """A distilled recipe's fold k learns from its teachers' fold-k models (trained without
    fold k's test images), and asks for them when they are not there."""
    root, data = setup
    teacher = replace(_tiny_train(), epochs=1)
    student = replace(teacher, distill_weight=1.0, teachers="tiny")
    monkeypatch.setitem(RECIPES, "tiny-student", (RECIPES["tiny"][0], student))
    work = tmp_path / "work"

    def cv(recipe_name):
        return ex.run_cv(
            data,
            "rgb",
            recipe_name,
            root / "folds.json",
            tmp_path / recipe_name,
            work,
            progress=False,
        )

    with pytest.raises(GlareDetError, match=r"no teacher model .*--recipe tiny"):
        cv("tiny-student")
    monkeypatch.setitem(RECIPES, "tiny", (RECIPES["tiny"][0], teacher))
    assert cv("tiny") is not None
    doc = cv("tiny-student")
    assert doc is not None and len(doc["images"]) == 6
    for k in range(2):
        info = read_model_files(work / "tiny-student" / "rgb" / f"fold_{k}").training
        assert info["teacher_dirs"] == [str(work / "tiny" / "rgb" / f"fold_{k}")]
    # a smaller student (32 px) of the 48-px teacher: its fold's images prepared again
    small = replace(RECIPES["tiny"][0], input_size=32)
    monkeypatch.setitem(RECIPES, "tiny-small", (small, replace(student, crop=24)))
    doc = cv("tiny-small")
    assert doc is not None and len(doc["images"]) == 6
    for k in range(2):
        files = read_model_files(work / "tiny-small" / "rgb" / f"fold_{k}")
        assert files.model.input_size == 32
        assert files.training["teacher_dirs"] == [str(work / "tiny" / "rgb" / f"fold_{k}")]


def test_a_student_of_fewer_representations_learns_from_the_teachers_own(
    setup, tmp_path, monkeypatch
):
    """A student reading RGB alone, of a teacher recipe CV'd only on RGB + HSV: each fold
    learns from the teacher's model of its own representations, of the same fold."""
    root, data = setup
    teacher = replace(_tiny_train(), epochs=1)
    two = replace(RECIPES["tiny"][0], representations=("rgb", "hsv"))
    monkeypatch.setitem(RECIPES, "tiny-two", (two, teacher))
    student = replace(teacher, distill_weight=1.0, teachers="tiny-two")
    monkeypatch.setitem(RECIPES, "tiny-one", (RECIPES["tiny"][0], student))
    work = tmp_path / "work"
    for name, combo in (("tiny-two", ["rgb", "hsv"]), ("tiny-one", ["rgb"])):
        doc = ex.run_cv(
            data, combo, name, root / "folds.json", tmp_path / name, work, progress=False
        )
        assert doc is not None and len(doc["images"]) == 6
    for k in range(2):
        files = read_model_files(work / "tiny-one" / "rgb" / f"fold_{k}")
        assert files.model.representations == ("rgb",)
        assert files.training["teacher_dirs"] == [str(work / "tiny-two" / "rgb+hsv" / f"fold_{k}")]


def test_cv_with_extra_sources_adds_them_to_every_fold_and_records_them(setup, tmp_path):
    """--extra-sources: the manifest's box and glare-free frames join each fold's training
    (never its test images, which stay the release's), and the record names them."""
    from tests.helpers import mixed_sources

    root, data = setup
    manifest = mixed_sources(tmp_path / "src")
    work = tmp_path / "work"
    doc = ex.run_cv(
        data, "rgb", "tiny", root / "folds.json", tmp_path / "results", work,
        progress=False, train_override=_tiny_train(), extra_sources=manifest,
    )  # fmt: skip
    assert doc is not None and len(doc["images"]) == 6
    want = {"boxes": 2, "free": 1, "masks": 1, "train-only": 1}
    assert doc["extra_sources"] == want and doc["folds"][0]["recipe"]["extra_sources"] == want
    info = json.loads((ex.fold_dir(work, "tiny", "rgb", 0) / "config.json").read_text())
    seen = set(info["training"]["trained_on"]) | set(info["training"]["val_ids"])
    assert {"boxes/sun", "free/white_wall", "masks/a"} <= seen
    assert not seen & set(json.loads((root / "folds.json").read_text())["folds"][0])


def test_partial_study_of_a_finished_cv_gives_back_its_cv_floor(setup, tmp_path, capsys):
    """lab.studies.partial --reference-cv on the CV's own fold models: each fold at the
    floor that CV chose out of fold is its stored cv_floor, image by image; the fold
    models are found among the kept ones too."""
    import shutil

    from lab.studies import partial

    root, data = setup
    doc = run_tiny_cv(root, data, _tiny_train(), out=tmp_path, keep_dir=tmp_path / "kept")
    assert doc is not None
    shutil.rmtree(tmp_path / "work")  # a fresh checkout: the kept models only
    args = ["--data", str(data), "--work", str(tmp_path / "work"), "--keep", str(tmp_path / "kept")]
    args += ["--folds-file", str(root / "folds.json"), "--combo", "rgb", "--folds", "0,1"]
    args += ["--recipes", "tiny", "--reference-cv", str(tmp_path / "results" / "rgb.json")]
    assert partial.main([*args, "--out", str(tmp_path / "p.json")]) == 0
    got = json.loads((tmp_path / "p.json").read_text())
    same = got["against_reference"]["tiny"]
    assert (same["minus_reference"], same["higher"], same["lower"]) == (0.0, 0, 0)
    assert got["reference_cv"]["cv_floor_f1"] == round(doc["summary"]["cv_floor"]["f1"], 4)
    assert "paired against its stored cv_floor" in capsys.readouterr().out
    with pytest.raises(GlareDetError, match="no finished fold 0 of other"):
        partial.main([*args[:-4], "--recipes", "other"])


def test_cv_folds_start_from_the_init_recipes_fold_models(setup, tmp_path, monkeypatch):
    """init_recipe: each fold's training starts from that recipe's model of the same fold
    (never another fold's), which must be trained first; glaredet's own training refuses
    such a recipe without a model to start from."""
    from glaredet.training import RECIPES

    root, data = setup
    work = tmp_path / "work"
    tiny_model, _ = RECIPES["tiny"]
    monkeypatch.setitem(RECIPES, "tiny", (tiny_model, _tiny_train()))
    monkeypatch.setitem(
        RECIPES, "tiny-ft", (tiny_model, replace(_tiny_train(), init_recipe="tiny"))
    )
    starts: list[object] = []
    real_train = ex.train_prepared
    monkeypatch.setattr(
        ex, "train_prepared", lambda *a, **kw: starts.append(kw.get("init")) or real_train(*a, **kw)
    )

    def cv(name):
        return ex.run_cv(
            data, "rgb", name, root / "folds.json", tmp_path / name, work, progress=False
        )

    with pytest.raises(GlareDetError, match=r"no model to start from .*--recipe tiny"):
        cv("tiny-ft")
    assert cv("tiny") is not None and starts == [None, None]
    assert cv("tiny-ft") is not None
    assert starts[2:] == [ex.fold_dir(work, "tiny", "rgb", k) for k in range(2)]
    from glaredet.training import prepare

    samples = [s for s in ex.find_samples(data) if s.complete][:3]
    with pytest.raises(GlareDetError, match="fine-tunes a trained 'tiny' model"):
        ex.train_prepared(
            prepare(samples, tiny_model.input_size, progress=False), tiny_model,
            replace(_tiny_train(), init_recipe="tiny"), tmp_path / "x", progress=False,
        )  # fmt: skip
