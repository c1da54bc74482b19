"""lab/studies/seeds.py on a hand-made results folder: which probes it finds, and its
numbers against lab.compare.seed_spread's by hand."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lab.studies import seeds as ss


def _parts(results: Path, name: str, by_fold: dict[int, list[float]], side: bool = False) -> None:
    """Fold records of ``cv_default_r256<name>`` with these per-image F1s (and with
    ``side``, precision = F1 and recall = 1 - F1)."""
    d = results / f"cv_default_r256{name}" / "parts" / ss.COMBO
    d.mkdir(parents=True)
    for k, f1s in by_fold.items():
        images = [
            {"id": f"try_{10 * k + i:03d}", "fold": k, "f1": x}
            | ({"precision": x, "recall": 1 - x} if side else {})
            for i, x in enumerate(f1s)
        ]
        (d / f"fold_{k}.json").write_text(json.dumps({"fold": k, "images": images}))


def test_probes_and_their_spread(tmp_path, capsys):
    # the baseline's three seeds on two folds of two images: fold means 0.4/0.5/0.6 and
    # 0.2/0.2/0.2, so the pooled between-seed variance is (0.01 + 0) / 2 = 0.005 and one
    # training's std sqrt(0.005 * (0.5**2 + 0.5**2)) = 0.05
    _parts(tmp_path, "", {0: [0.4, 0.4], 1: [0.2, 0.2]})
    _parts(tmp_path, "_s2", {0: [0.5, 0.5], 1: [0.2, 0.2]})
    _parts(tmp_path, "_s3", {0: [0.6, 0.6], 1: [0.2, 0.2]})
    _parts(tmp_path, "_x", {0: [0.7, 0.7], 1: [0.3, 0.3]})  # a probe, one training
    _parts(tmp_path, "_y", {1: [0.2, 0.2]})  # a probe of fold 1 only
    (tmp_path / "cv_default_r256_z" / "parts" / ss.COMBO).mkdir(parents=True)  # none yet
    out = tmp_path / "study.json"
    fig = tmp_path / "fig" / "probes.png"
    res = ss.main(["--results", str(tmp_path), "--out", str(out), "--figure", str(fig)])
    assert fig.read_bytes().startswith(b"\x89PNG") and not list(fig.parent.glob("*.tmp*"))
    assert ss.probes(tmp_path) == ["x", "y"]
    assert json.loads(out.read_text()) == res
    x = res["probes"]["x"]
    assert set(x) == {"fold"}  # no CV files: no cv_floor
    r = x["fold"]
    assert "precision" not in r and "recall" not in r  # the records hold F1 alone
    assert r["baseline_each"] == [0.3, 0.35, 0.4] and r["probe"] == 0.5
    assert r["one_training_std"] == pytest.approx(0.05)
    assert r["difference"] == pytest.approx(0.15)
    assert r["std_error"] == pytest.approx(round(0.05 * (1 / 3 + 1) ** 0.5, 4))
    y = res["probes"]["y"]["fold"]  # on fold 1 the seeds agree exactly, as does y
    assert y["folds"] == [1] and y["difference"] == 0.0 and y["std_error"] == 0.0
    assert y["z"] is None
    table = capsys.readouterr().out
    assert "| `default-r256-x` | fold | 0-1 (4) | 0.5000 | 0.3500 | +0.1500 |" in table


def test_precision_and_recall_beside_f1_where_the_records_hold_them(tmp_path, capsys):
    for name, by_fold in (
        ("", {0: [0.4, 0.4], 1: [0.2, 0.2]}),
        ("_s2", {0: [0.5, 0.5], 1: [0.2, 0.2]}),
        ("_s3", {0: [0.6, 0.6], 1: [0.2, 0.2]}),
        ("_x", {0: [0.7, 0.7], 1: [0.3, 0.3]}),
    ):
        _parts(tmp_path, name, by_fold, side=True)
    res = ss.main(
        [
            "--results",
            str(tmp_path),
            "--out",
            str(tmp_path / "study.json"),
            "--figure",
            str(tmp_path / "f.png"),
        ]
    )
    r = res["probes"]["x"]["fold"]
    # precision moves as F1 does, recall the opposite way, with the same spread
    assert r["precision"]["difference"] == pytest.approx(r["difference"])
    assert r["recall"]["difference"] == pytest.approx(-r["difference"])
    assert r["recall"]["std_error"] == pytest.approx(r["std_error"])
    # z = 0.15 / (0.05 * sqrt(1/3 + 1)) = 2.6
    assert r["precision"]["z"] == pytest.approx(-r["recall"]["z"]) == pytest.approx(2.6)
    assert "images" not in r["precision"]  # shared with the F1 row
    assert (
        "| `default-r256-x` | fold | +0.1500 (+2.6) | -0.1500 (-2.6) |" in capsys.readouterr().out
    )
