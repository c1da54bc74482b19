"""glaredet compare: paired per-image differences of two CV results."""

from __future__ import annotations

import json

import numpy as np
import pytest

from glaredet.cli import main
from glaredet.compare import compare, load_records
from glaredet.errors import GlareDetError


def _record(i: int, fold: int, f1: float, otsu: float) -> dict:
    return {
        "id": f"try_{i:03d}",
        "fold": fold,
        "f1": f1,
        "precision": f1,
        "recall": 1.0,
        "iou": f1 / 2,
        "accuracy": 0.9,
        "otsu": {"f1": otsu, "precision": otsu, "recall": 1.0, "iou": 0.1, "accuracy": 0.8},
    }


def _cv_file(path, f1s, otsus):
    images = [_record(i, i % 2, a, b) for i, (a, b) in enumerate(zip(f1s, otsus, strict=True))]
    path.write_text(json.dumps({"combo": "rgb", "images": images}))
    return path


def test_paired_numbers_match_numpy(tmp_path):
    rng = np.random.default_rng(3)
    a_f1, b_f1 = rng.uniform(0, 1, 12), rng.uniform(0, 1, 12)
    b_f1[0] = a_f1[0]  # one tie
    a_o, b_o = rng.uniform(0, 1, 12), rng.uniform(0, 1, 12)
    a = _cv_file(tmp_path / "a.json", a_f1, a_o)
    b = _cv_file(tmp_path / "b.json", b_f1, b_o)
    rows = {c.rule: c for c in compare(a, b)}
    assert set(rows) == {"default", "otsu"}  # the rules both hold, nothing else
    for rule, (x, y) in {"default": (a_f1, b_f1), "otsu": (a_o, b_o)}.items():
        c, d = rows[rule], y - x
        assert c.n == 12
        assert c.mean_a == pytest.approx(x.mean()) and c.mean_b == pytest.approx(y.mean())
        assert c.mean_diff == pytest.approx(d.mean())
        assert c.se == pytest.approx(d.std(ddof=1) / np.sqrt(12))
        assert (c.wins, c.losses, c.ties) == (
            int((d > 1e-9).sum()),
            int((d < -1e-9).sum()),
            int((abs(d) <= 1e-9).sum()),
        )
        assert c.per_fold == pytest.approx({0: d[0::2].mean(), 1: d[1::2].mean()})
    assert rows["default"].ties == 1
    iou = {c.rule: c for c in compare(a, b, metric="iou")}["default"]
    assert iou.mean_diff == pytest.approx((b_f1 - a_f1).mean() / 2)


def test_only_shared_images_are_paired(tmp_path):
    a = _cv_file(tmp_path / "a.json", [0.5, 0.5, 0.5], [0.1] * 3)
    doc = json.loads(a.read_text())
    doc["images"] = doc["images"][1:]
    b = tmp_path / "b.json"
    b.write_text(json.dumps(doc))
    (c,) = [c for c in compare(a, b) if c.rule == "default"]
    assert c.n == 2 and c.mean_diff == 0.0 and c.ties == 2


def test_fold_records_take_their_files_fold(tmp_path):
    """Fold records stored before the fix say fold 0 for every image; the file knows."""
    for name, shift in (("a", 0.0), ("b", 0.1)):
        d = tmp_path / name
        d.mkdir()
        for k in (2, 5):
            images = [_record(10 * k + i, 0, 0.3 + shift * k, 0.0) for i in range(3)]
            (d / f"fold_{k}.json").write_text(json.dumps({"fold": k, "images": images}))
    assert set(load_records(tmp_path / "a")) == {"fold"}
    (c,) = compare(tmp_path / "a", tmp_path / "b")
    assert c.rule == "fold" and c.n == 6
    assert c.per_fold == pytest.approx({2: 0.2, 5: 0.5})


def test_errors_are_one_clear_line(tmp_path, capsys):
    a = _cv_file(tmp_path / "a.json", [0.5], [0.1])
    parts = tmp_path / "parts"
    parts.mkdir()
    (tmp_path / "bad.json").write_text("[1, 2]")
    (tmp_path / "noimages.json").write_text('{"combo": "rgb"}')
    for other, msg in (
        (tmp_path / "missing.json", "no such result file"),
        (tmp_path / "bad.json", "not a CV result"),
        (tmp_path / "noimages.json", "no per-image records"),
        (parts, "no fold_<k>.json records"),
    ):
        with pytest.raises(GlareDetError, match=msg):
            compare(a, other)
    with pytest.raises(GlareDetError, match="unknown metric"):
        compare(a, a, metric="dice")
    (parts / "fold_0.json").write_text(json.dumps({"fold": 0, "images": [_record(0, 0, 1, 0)]}))
    assert main(["compare", str(a), str(parts)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "share no decision rule" in err


def test_cli_prints_the_table(tmp_path, capsys):
    a = _cv_file(tmp_path / "a.json", [0.2, 0.4], [0.1, 0.1])
    b = _cv_file(tmp_path / "b.json", [0.3, 0.6], [0.1, 0.1])
    assert main(["compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "| default | 2 | 0.3000 | 0.4500 | +0.1500 |" in out
    assert "2 / 0 / 0" in out and "0:+0.100 1:+0.200" in out
