"""Data sources: the readers on tiny generated sources (every problem the report names),
grouping and grouped folds, the manifest, and the shared sources when present."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from glaredet.cli import main
from glaredet.errors import DatasetError
from glaredet.sources import grouped_folds, original_name, read_manifest
from glaredet.sources.folders import read_frames, read_mask_pairs
from glaredet.sources.groups import group_frames
from glaredet.sources.items import Box
from glaredet.sources.yolo import parse_label_line, read_class_names, read_yolo

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def _png(path: Path, value: int = 0, size: tuple[int, int] = (8, 6)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(value)
    Image.fromarray(rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)).save(path)
    return path


def _yolo(root: Path) -> Path:
    (root / "data.yaml").parent.mkdir(parents=True, exist_ok=True)
    (root / "data.yaml").write_text("names:\n- headlights\n- sun\nnc: 2\n")
    labels = {
        "good": "1 0.5 0.5 0.2 0.2\n0 0.1 0.1 0.1 0.1\n",
        "empty": "",
        "four": "1 0.5 0.5 0.2\n",
        "negative": "1 0.5 0.5 -0.2 0.2\n",
        "class5": "5 0.5 0.5 0.2 0.2\n",
        "outside": "1 0.95 0.5 0.3 0.2\n",
    }
    for i, (stem, text) in enumerate(labels.items()):
        _png(root / "train" / "images" / f"{stem}.png", i)
        (root / "train" / "labels").mkdir(parents=True, exist_ok=True)
        (root / "train" / "labels" / f"{stem}.txt").write_text(text)
    _png(root / "train" / "images" / "unlabelled.png", 9)
    (root / "train" / "labels" / "orphan.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    return root


def test_yolo_reader_reports_every_problem_and_keeps_the_good_frames(tmp_path):
    r = read_yolo(_yolo(tmp_path / "y"), {"sun": True, "headlights": False})
    kinds = {(p.id, p.kind, p.usable) for p in r.problems}
    assert ("train/four", "bad label", False) in kinds
    assert ("train/negative", "bad label", False) in kinds
    assert ("train/class5", "bad label", False) in kinds
    assert ("train/unlabelled", "missing label", False) in kinds
    assert ("train/empty", "empty label", True) in kinds
    assert ("train/outside", "box outside the image", True) in kinds
    assert ("orphan", "label without image", True) in kinds
    frames = {f.id: f for f in r.frames}
    assert sorted(frames) == ["train/empty", "train/good", "train/outside"]
    assert frames["train/empty"].glare is False and frames["train/good"].glare is True
    good = frames["train/good"].boxes
    assert [(b.cls, b.glare) for b in good] == [("sun", True), ("headlights", False)]
    assert r.counts == {"files": 7, "empty labels": 1, "headlights boxes": 1, "sun boxes": 2}


def test_label_lines_and_class_names_say_what_is_wrong(tmp_path):
    names = ["headlights", "sun"]
    assert parse_label_line("1 0.5 0.5 0.2 0.1", names) == ("sun", 0.5, 0.5, 0.2, 0.1)
    for line, why in [
        ("1 0.5 0.5 0.2", "4 fields"),
        ("1 0.5 0.5 -0.2 0.1", "above 0"),
        ("2 0.5 0.5 0.2 0.1", "class id 2"),
        ("x 0.5 0.5 0.2 0.1", "not numbers"),
    ]:
        with pytest.raises(ValueError, match=why):
            parse_label_line(line, names)
    y = tmp_path / "data.yaml"
    y.write_text("nc: 2\nnames: ['a', \"b\"]\n")
    assert read_class_names(y) == ["a", "b"]
    y.write_text("names:\n  0: a\n  1: b\n")
    assert read_class_names(y) == ["a", "b"]
    y.write_text("nc: 2\n")
    with pytest.raises(DatasetError, match="no class names"):
        read_class_names(y)
    with pytest.raises(DatasetError, match=r"not in data\.yaml"):
        read_yolo(_yolo(tmp_path / "y"), {"car": True})


def test_a_box_in_pixels_stays_inside_the_image():
    assert Box("sun", 0.5, 0.5, 0.5, 0.5).pixels(8, 4) == (2, 1, 6, 3)
    assert Box("sun", 0.99, 0.0, 0.5, 0.001).pixels(8, 4) == (5, 0, 8, 1)


def test_frames_and_mask_pairs(tmp_path):
    _png(tmp_path / "f" / "drive1" / "a.png", 1)
    _png(tmp_path / "f" / "drive1" / "b.png", 2)
    (tmp_path / "f" / "drive2").mkdir()
    (tmp_path / "f" / "drive2" / "broken.jpg").write_bytes(b"not an image")
    r = read_frames(tmp_path / "f")
    assert [f.id for f in r.frames] == ["drive1/a", "drive1/b"]
    assert all(f.glare is False for f in r.frames)
    assert [(p.id, p.kind) for p in r.problems] == [("drive2/broken", "unreadable image")]
    m = tmp_path / "m"
    _png(m / "images" / "one.png", 1)
    _png(m / "masks" / "one.png", 1, size=(16, 12))
    _png(m / "images" / "two.jpg", 2)
    _png(m / "masks" / "three.png", 3)
    r = read_mask_pairs(m)
    assert [f.id for f in r.frames] == ["one"] and r.frames[0].mask == m / "masks" / "one.png"
    kinds = {(p.id, p.kind, p.usable) for p in r.problems}
    assert kinds == {
        ("one", "mask size differs", True),
        ("two", "missing mask", False),
        ("three", "mask without image", True),
    }


def test_groups_join_versions_clips_and_identical_files(tmp_path):
    assert original_name("Screenshot-12-_png.rf.0a1b") == "Screenshot-12-"
    assert original_name("car_jpg.rf.ff00") == original_name("car_jpg.rf.00ff") == "car"
    same = _png(tmp_path / "x.png", 7)
    (tmp_path / "copy.png").write_bytes(same.read_bytes())
    clip = _png(tmp_path / "Screenshot-1-_png.rf.aa.png", 5, size=(48, 48))
    near = tmp_path / "Screenshot-2-_png.rf.bb.png"
    near.write_bytes(clip.read_bytes())  # the next frame of the clip: alike
    Image.fromarray(np.zeros((48, 48, 3), np.uint8)).save(tmp_path / "Screenshot-3-.png")
    paths = {p.stem: p for p in tmp_path.glob("*.png")}
    g = group_frames(paths)
    assert g["x"] == g["copy"]
    assert g["Screenshot-1-_png.rf.aa"] == g["Screenshot-2-_png.rf.bb"]
    assert g["Screenshot-3-"] != g["Screenshot-2-_png.rf.bb"]  # unalike: a new clip


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 12), min_size=1, max_size=60), st.integers(1, 8), st.integers(0, 9))
def test_grouped_folds_never_split_a_group(group_of, k, seed):
    groups = {f"f{i}": f"g{g}" for i, g in enumerate(group_of)}
    folds = grouped_folds(groups, k, seed)
    assert len(folds) == k
    assert sorted(i for f in folds for i in f) == sorted(groups)
    fold_of = {i: n for n, f in enumerate(folds) for i in f}
    for i, j in zip(groups, list(groups)[1:], strict=False):
        if groups[i] == groups[j]:
            assert fold_of[i] == fold_of[j]
    largest = max(list(groups.values()).count(g) for g in set(groups.values()))
    sizes = [len(f) for f in folds]
    assert max(sizes) - min(sizes) <= largest


def _manifest(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "m.toml"
    p.write_text(body)
    return p


def test_a_bad_manifest_is_one_clear_line(tmp_path, capsys):
    (tmp_path / "frames").mkdir()
    cases = [
        ('[[source]]\nname = "a"\nkind = "frames"\npath = "absent"\n', "no such folder"),
        ('[[source]]\nname = "a"\nkind = "photos"\npath = "frames"\n', "unknown kind"),
        ('[[source]]\nname = "a"\npath = "frames"\n', "needs kind"),
        ("[[source]\n", "not TOML"),
        ("title = 1\n", "no \\[\\[source\\]\\]"),
        ('[[source]]\nname = "a"\nkind = "frames"\npath = "frames"\n' * 2, "used twice"),
    ]
    for body, why in cases:
        with pytest.raises(DatasetError, match=why):
            read_manifest(_manifest(tmp_path, body))
        assert main(["data", "check", str(tmp_path / "m.toml")]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("glaredet: error:"), err


def test_data_check_of_a_manifest(tmp_path, capsys):
    _png(tmp_path / "frames" / "a.png", 1)
    (tmp_path / "empty").mkdir()
    body = (
        '[[source]]\nname = "clear"\nkind = "frames"\npath = "frames"\n'
        '[[source]]\nname = "boxes"\nkind = "boxes"\npath = "y"\nrole = "eval"\n'
        "classes = { sun = true }\n"
    )
    _yolo(tmp_path / "y")
    m = _manifest(tmp_path, body)
    assert main(["data", "check", str(m), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [d["name"] for d in doc] == ["clear", "boxes"] and doc[1]["frames"] == 3
    m.write_text(body + '[[source]]\nname = "none"\nkind = "frames"\npath = "empty"\n')
    assert main(["data", "check", str(m)]) == 1
    assert "no usable frame: none" in capsys.readouterr().err


@pytest.mark.slow
def test_the_shared_sources_report():
    """The shipped manifest of ../shared/data: headlights-sun's files, boxes, empty labels
    and originals as its ABOUT.md counts them; glare-free grouped by drive."""
    if not (SHARED / "headlights-sun" / "data.yaml").is_file():
        pytest.skip(f"shared data not found under {SHARED}")
    from glaredet.sources import check_manifest

    manifest = Path(__file__).resolve().parents[1] / "data" / "shared.toml"
    reports = {r.name: r for r in check_manifest(manifest)}
    hs = reports["headlights-sun"]
    assert hs.counts["files"] == 615 and hs.counts["empty labels"] == 15
    assert (hs.counts["headlights boxes"], hs.counts["sun boxes"]) == (810, 231)
    assert len({original_name(Path(f.id).name) for f in hs.frames}) == 414
    assert max(list(hs.groups.values()).count(g) for g in set(hs.groups.values())) < 100
    free = reports["glare-free"]
    assert len(free.frames) == 147 and len(set(free.groups.values())) == 6
    assert len(reports["release"].frames) == 199
