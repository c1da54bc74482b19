"""Per-image metrics by glare size: bins, means and errors from stored CV records."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from glaredet.errors import ResultsError
from lab.bysize import glare_share, load_records, size_figure, size_rows, size_table
from lab.report import SHIPPED_CV_FILES

ROOT = Path(__file__).parents[2]


def _rec(i: int, truth: int, tp: int, fp: int, total: int = 1000) -> dict:
    """A record whose glare covers ``truth`` of ``total`` pixels, found as ``tp`` + ``fp``."""
    fn = truth - tp
    tn = total - tp - fp - fn
    p = tp / (tp + fp) if tp + fp else 0.0
    r = tp / truth if truth else 0.0
    f1 = 2 * tp / (2 * tp + fp + fn) if 2 * tp + fp + fn else 0.0
    rule = {"precision": p, "recall": r, "f1": f1, "tp": tp, "fp": fp, "fn": fn, "tn": tn}
    return {
        "id": f"try_{i:03d}",
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "tn": tn,
        "cv_floor": rule,
        # the first image's mask is empty under the shipped rule
        "default_white_cv_floor": {**rule, "tp": 0, "fp": 0, "f1": 0.0} if i == 0 else rule,
    }


RECORDS = [
    _rec(0, 5, 5, 15),  # 0.5% of the frame: bin 0-1%, P 0.25, R 1, F1 0.4
    _rec(1, 10, 5, 0),  # exactly 1%: the second bin (bins are closed below)
    _rec(2, 20, 10, 10),  # 2%: P 0.5, R 0.5, F1 0.5
    _rec(3, 1000, 500, 0),  # the whole frame: the last bin is closed above
]


def test_glare_share():
    assert glare_share(RECORDS[0]) == 0.005 and glare_share(RECORDS[3]) == 1.0
    assert glare_share({"tp": 0, "fp": 0, "fn": 0, "tn": 0}) == 0.0


def test_size_rows_bins_and_means():
    rows = size_rows(RECORDS, "cv_floor")
    assert [r["bin"] for r in rows] == ["0%-1%", "1%-3%", "3%-10%", "10%-30%", "30%-100%"]
    assert [r["images"] for r in rows] == [1, 2, 0, 0, 1]
    assert rows[0]["f1"] == pytest.approx(0.4) and rows[0]["precision"] == pytest.approx(0.25)
    # bin 1-3%: F1 of 5/10 found without false positives (2/3) and of 0.5, averaged per image
    assert rows[1]["f1"] == pytest.approx((2 / 3 + 0.5) / 2)
    assert rows[1]["recall"] == pytest.approx(0.5)
    assert math.isnan(rows[2]["f1"]) and math.isnan(rows[2]["flagged"])
    assert rows[4]["recall"] == pytest.approx(0.5) and rows[4]["flagged"] == 1.0
    shipped = size_rows(RECORDS, "default_white_cv_floor")
    assert shipped[0]["flagged"] == 0.0 and shipped[0]["f1"] == 0.0  # its mask was empty


def test_size_rows_names_a_missing_rule():
    with pytest.raises(ResultsError, match=r"'otsu'.*try_000"):
        size_rows(RECORDS, "otsu")


def test_load_records_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ResultsError, match=r"bad\.json: cannot read"):
        load_records(bad)
    with pytest.raises(ResultsError, match="cannot read"):
        load_records(tmp_path / "absent.json")
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"images": []}))
    with pytest.raises(ResultsError, match="no per-image records"):
        load_records(empty)
    old = tmp_path / "old.json"
    old.write_text(
        json.dumps({"images": [{k: v for k, v in RECORDS[0].items() if k != "cv_floor"}]})
    )
    with pytest.raises(ResultsError, match=r"old\.json: records without 'cv_floor'"):
        load_records(old)


def test_table_and_figure(tmp_path):
    table = size_table({"a": RECORDS, "b": RECORDS[1:]})
    lines = table.splitlines()
    assert len(lines) == 2 + 5
    assert lines[2].startswith("| 0%-1% | 1 / 0 | 0.400 (0.250 / 1.000) | 0.000, 0% | — | — |")
    assert lines[3].startswith("| 1%-3% | 2 |")  # both models hold both images
    out = size_figure({"a": RECORDS}, tmp_path / "f" / "by_size.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in out.parent.iterdir()] == ["by_size.png"]  # no temporary left


@pytest.mark.parametrize("name", sorted(SHIPPED_CV_FILES))
def test_shipped_cv_files_hold_every_test_image(name):
    """The committed CV files the report shows by glare size: 199 records with both rules."""
    recs = load_records(ROOT / SHIPPED_CV_FILES[name])
    assert len(recs) == 199
    assert sum(r["images"] for r in size_rows(recs, "cv_floor")) == 199


def test_cli_report_by_size(tmp_path, capsys):
    from lab.cli import main

    (tmp_path / "r").mkdir()
    (tmp_path / "t1.csv").write_text("representations,f1\n")
    f = tmp_path / "cv.json"
    f.write_text(json.dumps({"images": RECORDS}))
    base = ["report", str(tmp_path / "r"), "--paper", str(tmp_path / "t1.csv")]
    base += ["--figures", str(tmp_path / "fig")]
    assert main([*base, "--out", str(tmp_path / "R.md"), "--by-size", f"mine={f}"]) == 0
    assert "mine: F1 Otsu + floor" in (tmp_path / "R.md").read_text()
    assert (tmp_path / "fig" / "by_size.png").exists()
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "R2.md"), "--by-size", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NAME=FILE" in err[0] and not (tmp_path / "R2.md").exists()
    assert main([*base, "--out", str(tmp_path / "R3.md"), "--by-size"]) == 0
    assert "by the size" not in (tmp_path / "R3.md").read_text()
