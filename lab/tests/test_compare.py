"""python -m lab compare: paired per-image differences of two CV results."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from glaredet.errors import GlareDetError
from lab.cli import main
from lab.compare import compare, load_records, seed_spread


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
    assert "Give --seeds" in out  # one training of A: the hint on training noise


def _trainings(tmp_path, name, rows):
    """One CV file per row of per-image F1s (Otsu's the same), named NAME_<j>.json."""
    return [_cv_file(tmp_path / f"{name}_{j}.json", f1s, f1s) for j, f1s in enumerate(rows)]


def test_seed_spread_matches_numpy(tmp_path):
    """B's trainings against A's: the means, one training's spread from the folds' spread
    between trainings and the per-fold range, computed again with numpy (ddof 1), for one
    training of B and for three; 11 images, so the folds (i % 2) hold 6 and 5."""
    rng = np.random.default_rng(7)
    a_rows, b_rows = rng.uniform(0, 1, (3, 11)), rng.uniform(0, 1, (3, 11))
    a = _trainings(tmp_path, "a", a_rows)
    b = _trainings(tmp_path, "b", b_rows)
    am, bm = a_rows.mean(axis=1), b_rows.mean(axis=1)
    w2 = (6 / 11) ** 2 + (5 / 11) ** 2

    def one_training_std(rows):
        per_fold = [rows[:, f::2].mean(axis=1).var(ddof=1) for f in (0, 1)]
        return np.sqrt(np.mean(per_fold) * w2)

    for nb in (1, 3):
        rows = {c.rule: c for c in seed_spread(a, b[:nb])}
        assert set(rows) == {"default", "otsu"}
        c = rows["default"]
        assert c.n == 11 and c.a_means == pytest.approx(tuple(am))
        assert c.mean_a == pytest.approx(am.mean()) and c.mean_b == pytest.approx(bm[:nb].mean())
        assert c.a_std == pytest.approx(one_training_std(a_rows))
        if nb == 1:
            assert math.isnan(c.b_std)
            se = one_training_std(a_rows) * np.sqrt(1 / 3 + 1)
        else:
            assert c.b_std == pytest.approx(one_training_std(b_rows))
            se = np.sqrt(one_training_std(a_rows) ** 2 / 3 + one_training_std(b_rows) ** 2 / 3)
        assert c.se == pytest.approx(se) and c.z == pytest.approx(c.diff / se)
        for f in (0, 1):
            fa, fb = a_rows[:, f::2].mean(axis=1), b_rows[:nb, f::2].mean(axis=1)
            assert c.per_fold[f] == pytest.approx(
                (fa.min() - fa.mean(), fa.max() - fa.mean(), fb.mean() - fa.mean())
            )
        assert c.within == (am.min() <= c.mean_b <= am.max())


def test_seed_spread_pairs_only_images_every_training_scored(tmp_path):
    a = _trainings(tmp_path, "a", [[0.2, 0.4, 0.6], [0.4, 0.6, 0.8]])
    doc = json.loads(a[1].read_text())
    doc["images"] = doc["images"][:2]
    a[1].write_text(json.dumps(doc))
    (b,) = _trainings(tmp_path, "b", [[0.5, 0.5, 0.0]])
    (c,) = [c for c in seed_spread(a, [b]) if c.rule == "default"]
    assert c.n == 2 and c.a_means == pytest.approx((0.3, 0.5)) and c.mean_b == 0.5
    assert c.within  # B's mean equals A's highest


def test_seed_spread_of_identical_trainings(tmp_path):
    a = _trainings(tmp_path, "a", [[0.3, 0.5]] * 2)
    (same,) = _trainings(tmp_path, "s", [[0.3, 0.5]])
    (up,) = _trainings(tmp_path, "u", [[0.4, 0.6]])
    assert math.isnan(seed_spread(a, [same])[0].z)
    assert seed_spread(a, [up])[0].z == math.inf


def test_seed_spread_errors_and_cli(tmp_path, capsys):
    a = _trainings(tmp_path, "a", [[0.2, 0.4], [0.3, 0.5]])
    b = _trainings(tmp_path, "b", [[0.4, 0.6], [0.5, 0.5]])
    with pytest.raises(GlareDetError, match="at least two trainings of A"):
        seed_spread(a[:1], b)
    with pytest.raises(GlareDetError, match="unknown metric"):
        seed_spread(a, b, metric="dice")
    assert main(["compare", str(a[0]), str(b[0]), "--b-seeds", str(b[1])]) == 1
    cap = capsys.readouterr()
    assert "--b-seeds needs --seeds" in cap.err and cap.out == ""  # nothing printed first
    argv = ["compare", str(a[0]), str(b[0]), "--seeds", str(a[1]), "--b-seeds", str(b[1])]
    assert main(argv) == 0
    out = capsys.readouterr().out
    # one image a fold; A's fold means differ by 0.1 between trainings (variance 0.005),
    # so one training's std is sqrt(0.005 * (0.25 + 0.25)) = 0.05; B's folds: 0.4, 0.5 and
    # 0.6, 0.5 (variance 0.005 and 0.005): 0.05 too; se = sqrt(0.05**2 / 2 * 2) = 0.05
    assert "| default | 2 | 0.3000, 0.4000 | 0.3500 | 0.0500 | 0.5000, 0.5000 | 0.5000 |" in out
    assert "+0.1500 | 0.0500 | +3.0 | no |" in out
