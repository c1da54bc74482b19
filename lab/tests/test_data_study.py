"""lab/studies/data.py (the learning curve) on a hand-made results folder: which
probes count as shares, their training images, and the gain per doubling by hand."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from lab.studies import data as sd
from lab.studies import seeds as ss

_PROJECT_PROBE_SEEDS = dict(ss.PROBE_SEEDS)


@pytest.fixture(autouse=True)
def _no_probe_seeds(monkeypatch):
    """The hand-made folders hold one training of each probe unless a test says more (the
    project's own second seeds, ``study_seeds.PROBE_SEEDS``, are not among them)."""
    monkeypatch.setattr(ss, "PROBE_SEEDS", {})


def _parts(
    results: Path,
    name: str,
    by_fold: dict[int, list[float]],
    share: float = 1.0,
    cv: float | None = None,
    per_fold: int = 4,
) -> None:
    """Fold records of ``cv_default_r256<name>``: fold k tests ``per_fold`` images from
    ``try_<per_fold * k>`` on with these per-image F1s (padded with the last), trained with
    ``share``; with ``cv``, also the CV file, its ``cv_floor`` and ``otsu`` F1s each ``cv``
    above."""
    d = results / f"cv_default_r256{name}" / "parts" / ss.COMBO
    d.mkdir(parents=True)
    train = {"seed": 1} | ({"train_share": share} if share < 1 else {})
    every = []
    for k, f1s in by_fold.items():
        ids = [f"try_{per_fold * k + i:03d}" for i in range(per_fold)]
        f1s = f1s + f1s[-1:] * (per_fold - len(f1s))
        images = [{"id": i, "fold": k, "f1": x} for i, x in zip(ids, f1s, strict=True)]
        doc = {"fold": k, "recipe": {"train": train}, "test_ids": ids, "images": images}
        (d / f"fold_{k}.json").write_text(json.dumps(doc))
        every += images
    if cv is not None:
        nested = [r | {rule: {"f1": r["f1"] + cv} for rule in ("cv_floor", "otsu")} for r in every]
        (d.parent.parent / f"{ss.COMBO}.json").write_text(json.dumps({"images": nested}))


def _run(results: Path) -> dict:
    """study_data on a hand-made folder, its JSON and figure written into it."""
    return sd.main(
        [
            "--results",
            str(results),
            "--out",
            str(results / "s.json"),
            "--figure",
            str(results / "f.png"),
        ]
    )


def _three_points(
    results: Path, more: Sequence[tuple[str, float, float, float | None, float]] = ()
) -> None:
    """8 images a fold: the full share trains on 8, the half on 4, the quarter on 2; under
    both rules the quarter reads 0.15, the half 0.25, the seeds 0.45 (one training's std
    0.05). ``more``: further (name, fold 0 F1, fold 1 F1, CV offset, share) probes."""
    for name, fold_0, fold_1, cv, share in (
        ("", 0.4, 0.2, 0.1, 1.0),
        ("_s2", 0.5, 0.2, 0.1, 1.0),
        ("_s3", 0.6, 0.2, 0.1, 1.0),
        ("_half", 0.3, 0.1, 0.05, 0.5),
        ("_quarter", 0.2, 0.0, 0.05, 0.25),
        *more,
    ):
        _parts(results, name, {0: [fold_0], 1: [fold_1]}, share, cv, per_fold=8)


def test_learning_curve_from_the_fold_records(tmp_path, capsys):
    # the seeds as in test_study_seeds: fold means 0.4/0.5/0.6 and 0.2, so the full share's
    # F1 is 0.35 and one training's std 0.05; each fold trains on the other fold's 4 images
    _parts(tmp_path, "", {0: [0.4], 1: [0.2]})
    _parts(tmp_path, "_s2", {0: [0.5], 1: [0.2]})
    _parts(tmp_path, "_s3", {0: [0.6], 1: [0.2]})
    _parts(tmp_path, "_x", {0: [0.7], 1: [0.3]})  # a probe on every image: not a share
    _parts(tmp_path, "_half", {0: [0.3], 1: [0.1]}, share=0.5)  # 2 of the 4 images
    assert sd.shares(tmp_path) == ["half"]
    assert sd.training_images(tmp_path, "") == (4.0, 1.0)
    assert sd.training_images(tmp_path, "half") == (2.0, 0.5)
    fig = tmp_path / "fig" / "curve.png"
    out = tmp_path / "study.json"
    res = sd.main(["--results", str(tmp_path), "--out", str(out), "--figure", str(fig)])
    assert json.loads(out.read_text()) == res
    assert not fig.exists()  # the figure draws full CVs only
    row = res["shares"]["half"]
    assert row["train_share"] == 0.5 and row["training_images"] == 2.0
    assert set(row) == {"train_share", "training_images", "fold"}  # no CV files yet
    r = row["fold"]
    assert r["f1"] == 0.2 and r["full_f1"] == 0.35 and r["difference"] == pytest.approx(-0.15)
    se = round(0.05 * (1 / 3 + 1) ** 0.5, 4)
    assert r["std_error"] == pytest.approx(se)
    # one doubling from 2 to 4 images gains 0.15; 0.60 is (0.60 - 0.35) / 0.15 doublings on
    assert r["gain_per_doubling"] == pytest.approx(0.15)
    assert r["doublings_needed"] == pytest.approx(round(0.25 / 0.15, 2))
    assert r["images_needed"] == round(4 * 2 ** (0.25 / 0.15))
    fast = 0.15 + 2 * se
    assert r["images_needed_at_gain_plus_2se"] == round(4 * 2 ** (0.25 / fast))
    table = capsys.readouterr().out
    assert "| `default-r256-half` | fold | 2 | 0.2000 | 0.3500 | -0.1500 |" in table


def test_full_cvs_give_the_headline_rules_and_the_figure(tmp_path):
    _parts(tmp_path, "", {0: [0.4], 1: [0.2]}, cv=0.1)
    _parts(tmp_path, "_s2", {0: [0.5], 1: [0.2]}, cv=0.1)
    _parts(tmp_path, "_s3", {0: [0.6], 1: [0.2]}, cv=0.1)
    _parts(tmp_path, "_half", {0: [0.3], 1: [0.1]}, share=0.5, cv=0.05)
    fig = tmp_path / "fig" / "curve.png"
    res = sd.main(
        ["--results", str(tmp_path), "--out", str(tmp_path / "s.json"), "--figure", str(fig)]
    )
    row = res["shares"]["half"]
    assert set(row) == {"train_share", "training_images", "cv_floor", "otsu", "fold"}
    for rule in sd.RULES:  # 0.05 less gained than the seeds' 0.1: 0.15 + 0.05 a doubling
        assert row[rule]["f1"] == pytest.approx(0.25)
        assert row[rule]["gain_per_doubling"] == pytest.approx(0.2)
        assert row[rule]["images_needed"] == round(4 * 2 ** ((0.6 - 0.45) / 0.2))
    assert fig.read_bytes().startswith(b"\x89PNG") and not list(fig.parent.glob("*.tmp*"))


def test_a_line_through_three_points(tmp_path, capsys):
    # (_three_points) 0.10 gained from the quarter to the half, 0.20 from the half to the full share
    _three_points(tmp_path)
    assert sd.family(tmp_path) == {"": (8.0, 1.0), "half": (4.0, 0.5), "quarter": (2.0, 0.25)}
    res = _run(tmp_path)
    s = 0.05
    for rule in sd.RULES:
        f = res["fit"][rule]
        assert f["shares"] == ["quarter", "half"]
        # the reference: numpy's weighted least squares, weights 1 / sigma (3 seeds' mean)
        x, y = np.array([1.0, 2.0, 3.0]), np.array([0.15, 0.25, 0.45])
        sigma = np.array([s, s, s / np.sqrt(3)])
        slope, intercept = np.polyfit(x, y, 1, w=1 / sigma)
        assert f["gain_per_doubling"] == pytest.approx(slope, abs=1e-4)
        assert f["gain_per_doubling"] == pytest.approx(0.5 / 3.2, abs=1e-4)  # by hand
        assert f["gain_std_error"] == pytest.approx(s / np.sqrt(3.2), abs=1e-4)
        assert f["fitted_full_f1"] == pytest.approx(intercept + 3 * slope, abs=1e-4)
        # the fitted line meets 0.60 one doubling on: 0.44375 + 0.15625 = 0.60
        assert f["doublings_needed"] == pytest.approx(1.0, abs=0.01)
        assert f["images_needed"] == 16
        seg = f["segments"]
        assert [(g["from"], g["to"]) for g in seg] == [("quarter", "half"), ("half", "full")]
        assert seg[0]["gain_per_doubling"] == pytest.approx(0.10)
        assert seg[0]["std_error"] == pytest.approx(round(s * np.sqrt(2), 4))
        assert seg[1]["gain_per_doubling"] == pytest.approx(0.20)
        assert seg[1]["std_error"] == pytest.approx(round(s * np.sqrt(4 / 3), 4))
        # steeper toward more images: +0.10, with the middle point counted twice
        assert res["fit"][rule]["flattening"]["difference"] == pytest.approx(0.10)
        assert f["flattening"]["std_error"] == pytest.approx(round(s * np.sqrt(16 / 3), 4))
    table = capsys.readouterr().out
    assert "| cv_floor | quarter, half, full | +0.156" in table
    assert (
        "quarter to half +0.1000 ± 0.0707; half to full +0.2000 ± 0.0577 | +0.1000 ± 0.1155 |"
        in table
    )
    assert (tmp_path / "f.png").read_bytes().startswith(b"\x89PNG")


def test_a_share_with_two_trainings_weighs_twice(tmp_path, monkeypatch):
    # as the three-point test, the half trained twice (its seed 2 reads the same): the
    # half's variance is s^2 / 2, and half_s2 is no share of its own
    monkeypatch.setattr(ss, "PROBE_SEEDS", {"half": ("half_s2",)})
    _three_points(tmp_path, [("_half_s2", 0.3, 0.1, 0.05, 0.5)])
    assert set(sd.family(tmp_path)) == {"", "half", "quarter"}
    res = _run(tmp_path)
    s = 0.05
    for rule in sd.RULES:
        assert res["shares"]["half"][rule]["trainings"] == 2
        assert res["shares"]["quarter"][rule]["trainings"] == 1
        f = res["fit"][rule]
        sigma = np.array([s, s / np.sqrt(2), s / np.sqrt(3)])
        slope, _ = np.polyfit([1.0, 2.0, 3.0], [0.15, 0.25, 0.45], 1, w=1 / sigma)
        assert f["gain_per_doubling"] == pytest.approx(slope, abs=1e-4)
        assert f["segments"][0]["std_error"] == pytest.approx(round(s * np.sqrt(1.5), 4))
        assert f["segments"][1]["std_error"] == pytest.approx(round(s * np.sqrt(1 / 2 + 1 / 3), 4))


def test_two_shares_of_as_many_images_want_a_seed_entry(tmp_path):
    for name, f1s, share in (("", [0.4], 1.0), ("_s2", [0.5], 1.0), ("_s3", [0.6], 1.0)):
        _parts(tmp_path, name, {0: f1s, 1: [0.2]}, share, 0.1)
    _parts(tmp_path, "_half", {0: [0.3], 1: [0.1]}, share=0.5, cv=0.05)
    _parts(tmp_path, "_half_s2", {0: [0.3], 1: [0.1]}, share=0.5, cv=0.05)  # not declared
    with pytest.raises(ValueError, match="PROBE_SEEDS"):
        sd.main(["--results", str(tmp_path), "--out", str(tmp_path / "s.json")])
    assert not (tmp_path / "s.json").exists()


def test_one_share_has_no_line(tmp_path):
    _parts(tmp_path, "", {0: [0.4], 1: [0.2]}, cv=0.1)
    _parts(tmp_path, "_s2", {0: [0.5], 1: [0.2]}, cv=0.1)
    _parts(tmp_path, "_s3", {0: [0.6], 1: [0.2]}, cv=0.1)
    _parts(tmp_path, "_half", {0: [0.3], 1: [0.1]}, share=0.5, cv=0.05)
    res = _run(tmp_path)
    assert res["fit"] == {}


def test_no_gain_means_no_number_of_images(tmp_path):
    _parts(tmp_path, "", {0: [0.4], 1: [0.2]})
    _parts(tmp_path, "_s2", {0: [0.5], 1: [0.2]})
    _parts(tmp_path, "_s3", {0: [0.6], 1: [0.2]})
    _parts(tmp_path, "_half", {0: [0.6], 1: [0.3]}, share=0.5)  # higher on half the images
    res = _run(tmp_path)
    r = res["shares"]["half"]["fold"]
    assert r["gain_per_doubling"] < 0 and r["images_needed"] is None
    assert r["doublings_needed"] is None


def test_a_second_training_without_its_cv_file_counts_under_the_folds_own_floors(
    tmp_path, monkeypatch
):
    # the quarter trained twice, its second training's CV file not assembled (fold records
    # only): two trainings under `fold`, one under the CV file's rules; a share with some
    # folds only is in the table but not on the line
    monkeypatch.setattr(ss, "PROBE_SEEDS", {"quarter": ("quarter_s2",)})
    _three_points(tmp_path, [("_quarter_s2", 0.3, 0.0, None, 0.25)])
    _parts(tmp_path, "_eighth", {0: [0.1]}, share=0.125, per_fold=8)
    res = _run(tmp_path)
    q = res["shares"]["quarter"]
    assert q["fold"]["trainings"] == 2 and q["cv_floor"]["trainings"] == 1
    assert set(res["shares"]["eighth"]) == {"train_share", "training_images", "fold"}
    # the two quarters' fold means 0.2 / 0.3 and 0.0 / 0.0: pooled variance 0.0025, one
    # training's std sqrt(0.0025 * (0.5**2 + 0.5**2)), the quarter's own, not the seeds'
    own = np.sqrt(0.0025 * 0.5)
    assert q["fold"]["training_std"] == pytest.approx(own, abs=1e-4)
    assert q["cv_floor"]["training_std"] == q["cv_floor"]["one_training_std"] == 0.05
    s = 0.05
    x = np.array([1.0, 2.0, 3.0])
    for rule, y, sigma in (
        ("cv_floor", [0.15, 0.25, 0.45], [s, s, s / np.sqrt(3)]),
        ("fold", [0.125, 0.20, 0.35], [own / np.sqrt(2), s, s / np.sqrt(3)]),
    ):
        f = res["fit"][rule]
        assert f["shares"] == ["quarter", "half"]
        w = 1 / np.array(sigma) ** 2
        slope, _ = np.polyfit(x, y, 1, w=np.sqrt(w))
        assert f["gain_per_doubling"] == pytest.approx(slope, abs=1e-4)
        se = 1 / np.sqrt(np.sum(w * (x - np.average(x, weights=w)) ** 2))
        assert f["gain_std_error"] == pytest.approx(se, abs=1e-4)
