"""glaredet eval on hand-made sources whose numbers can be counted by hand (the V >= 240
baseline as the detector: its mask is exactly the bright pixels)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from glaredet.cli import main
from glaredet.evaluate import BrightnessBaseline, evaluate_source, markdown
from glaredet.sources import read_manifest, read_source
from tests.helpers import mixed_sources as _sources


def test_hand_counted_numbers(tmp_path):
    specs = {s.name: s for s in read_manifest(_sources(tmp_path))}
    base = BrightnessBaseline()
    boxes = evaluate_source(base, read_source(specs["boxes"]))
    assert (boxes.frames, boxes.glare_frames, boxes.clear_frames) == (2, 1, 1)
    assert (boxes.recall, boxes.false_alarms, boxes.accuracy) == (1.0, 0.0, 1.0)
    # one frame holds both boxes: flagged, with the sun found and the headlight not
    one = {"boxes": 1, "frames": 1}
    assert boxes.boxes["sun"] == {**one, "touched": 1.0, "half_covered": 1.0, "frames_found": 1.0}
    assert boxes.boxes["headlights"] == {
        **one,
        "touched": 0.0,
        "half_covered": 0.0,
        "frames_found": 0.0,
    }
    free = evaluate_source(base, read_source(specs["free"]))
    assert (free.false_alarms, free.accuracy, free.recall) == (1.0, 0.0, None)
    assert free.worst[0][:2] == ("false alarm", "white_wall")
    masks = evaluate_source(base, read_source(specs["masks"]))
    # predicted 256 px, true 128 px inside them: precision 1/2, recall 1, F1 2/3
    assert masks.pixel_f1 == pytest.approx(2 / 3) and masks.recall == 1.0
    table = markdown("baseline-v240", [boxes, free, masks])
    assert "| boxes | boxes | 2 | 100.0% | 0.0% | 100.0% | — | headlights 0.0%, sun 100.0%" in table
    assert "| headlights 0.0%, sun 100.0% | headlights 0.0%, sun 100.0% | — |" in table


def _video(path: Path, frames: int, value: int) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for _ in range(frames):
        w.write(np.full((48, 64, 3), value, np.uint8))
    w.release()
    return path


@pytest.mark.parametrize(("value", "flagged", "flips"), [(30, 0.0, 0.0), (255, 1.0, 60.0)])
def test_a_glare_free_video_counts_false_alarms_and_flips(tmp_path, value, flagged, flips):
    _video(tmp_path / "v.avi", 10, value)
    (tmp_path / "m.toml").write_text(
        '[[source]]\nname = "v"\nkind = "video"\npath = "v.avi"\nglare = false\n'
    )
    (spec,) = read_manifest(tmp_path / "m.toml")
    s = evaluate_source(BrightnessBaseline(), read_source(spec))
    # 10 frames at 10 frames/s: a status that turns on once flips once in a sixth of a minute
    assert (s.frames, s.false_alarms, s.flips_per_minute) == (10, flagged, flips)


def test_a_video_labelled_by_ranges(tmp_path):
    """Frames 0-4 dark, 5-9 bright; the CSV calls 5-9 glare and 0-2 clear, 3-4 unlabelled."""
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for value in [30] * 5 + [255] * 5:
        w.write(np.full((48, 64, 3), value, np.uint8))
    w.release()
    (tmp_path / "r.csv").write_text("start,end,glare\n5,10,true\n0,3,false\n2,4,false\n")
    (tmp_path / "m.toml").write_text(
        '[[source]]\nname = "v"\nkind = "video"\npath = "v.avi"\nlabels = "r.csv"\n'
    )
    (spec,) = read_manifest(tmp_path / "m.toml")
    report = read_source(spec)
    assert report.video_ranges == [(5, 10, True), (0, 3, False)]
    assert [p.kind for p in report.problems] == ["bad video label"]  # 2-4 overlaps 0-3
    s = evaluate_source(BrightnessBaseline(), report)
    assert (s.frames, s.glare_frames, s.clear_frames) == (10, 5, 3)
    assert (s.recall, s.false_alarms, s.accuracy) == (1.0, 0.0, 1.0)


def test_eval_command_writes_its_table_once_and_says_what_is_wrong(tmp_path, capsys):
    manifest = _sources(tmp_path)
    out = tmp_path / "eval"
    assert main(["eval", str(manifest), "--out", str(out), "--baseline"]) == 0
    doc = json.loads((out / "baseline-v240.json").read_text())
    assert [s["name"] for s in doc["sources"]] == ["boxes", "free", "masks"]  # eval roles
    assert (out / "baseline-v240.md").read_text().startswith("Model `baseline-v240`")
    assert Image.open(out / "baseline-v240_worst.png").size[0] > 0
    before = (out / "baseline-v240.json").read_bytes()
    capsys.readouterr()
    assert main(["eval", str(manifest), "--out", str(out), "--baseline"]) == 2  # no --force
    assert "--force" in capsys.readouterr().err
    assert main(["eval", str(manifest), "--out", str(out), "--baseline", "--sources", "x"]) == 2
    assert "no evaluated source named ['x']" in capsys.readouterr().err
    assert (out / "baseline-v240.json").read_bytes() == before
    label = tmp_path / "boxes" / "labels" / "dark.txt"
    for line, why in [
        ("1 0.5 0.5 0.2\n", "4 fields"),
        ("1 0.5 0.5 -0.2 0.2\n", "above 0"),
        ("7 0.5 0.5 0.2 0.2\n", "class id 7"),
    ]:
        label.write_text(line)
        assert main(["eval", str(manifest), "--out", str(tmp_path / "e3"), "--baseline"]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and why in err[0] and "dark" in err[0], err
        assert not (tmp_path / "e3").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text('[[source]]\nname = "a"\nkind = "boxes"\npath = "absent"\n')
    assert main(["eval", str(bad), "--out", str(tmp_path / "e2"), "--baseline"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such folder" in err[0]
    assert not (tmp_path / "e2").exists()


def test_the_contact_sheet_shows_a_miss_with_its_truth_in_green(tmp_path):
    from glaredet.evaluate import contact_sheet

    specs = {s.name: s for s in read_manifest(_sources(tmp_path))}
    report = read_source(specs["boxes"])
    blind = BrightnessBaseline(level=256)  # finds nothing: the boxed sun is a miss
    score = evaluate_source(blind, report)
    assert [w[:2] for w in score.worst] == [("miss", "sun")]
    sheet = contact_sheet(blind, [score], [report], tile=64)
    green = np.all(sheet == (0, 255, 0), axis=2)
    assert green.any()  # the sun's box drawn on the missed frame
    plain = contact_sheet(blind, [score], tile=64)  # without the reports: no truth drawn
    assert not np.all(plain == (0, 255, 0), axis=2).any()
