"""glaredet.fitchecks and ``glaredet fit-checks``: the frame checks fitted to a camera's
own labelled frames."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from glaredet.cli import main
from glaredet.decision import DecisionConfig
from glaredet.detector import GlareDetector, pretrained_dir
from glaredet.errors import GlareDetError
from glaredet.fitchecks import (
    CHECK_LEVELS,
    MIN_AREAS,
    SURROUNDS,
    balanced_accuracy,
    candidate_checks,
    choose,
    fit_checks,
    training_reports,
    write_fitted,
)
from glaredet.framescore import FrameScore

# a sun that is yellow, not white (R = G = 255, B = 200: min(R, G, B) 200) and a clear
# frame's bright grey sky (230 in every channel): the default checks (white on min at 245)
# miss the sun; white on max(R, G, B) from 235 to 255 keeps it and drops the sky
YELLOW, GREY = (255, 255, 200), (230, 230, 230)


def _frame(path: Path, colour: tuple[int, int, int]) -> Path:
    a = np.full((64, 64, 3), 30, np.uint8)
    a[16:40, 16:40] = colour
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(a).save(path)
    return path


class Bright:
    """A stand-in network: glare probability 0.95 wherever max(R, G, B) >= 180, else 0.02."""

    def __init__(self, decision: DecisionConfig) -> None:
        self.config = SimpleNamespace(input_size=64)
        self.decision = decision

    def _probability(self, small: np.ndarray) -> np.ndarray:
        return np.where(small.max(axis=2) >= 180, 0.95, 0.02).astype(np.float32)


def _camera(root: Path, suns: int = 4, skies: int = 4) -> Path:
    """A manifest of one camera: a box source of yellow suns, a frames source of grey skies."""
    b = root / "boxes"
    b.mkdir(parents=True)
    (b / "data.yaml").write_text("names: [sun]\n")
    (b / "labels").mkdir()
    for i in range(suns):
        _frame(b / "images" / f"sun{i}.png", YELLOW)
        (b / "labels" / f"sun{i}.txt").write_text("0 0.4375 0.4375 0.375 0.375\n")
    for i in range(skies):
        _frame(root / "clear" / f"sky{i}.png", GREY)
    m = root / "cam.toml"
    m.write_text(
        '[[source]]\nname = "suns"\nkind = "boxes"\npath = "boxes"\nclasses = { sun = true }\n'
        '[[source]]\nname = "skies"\nkind = "frames"\npath = "clear"\n'
    )
    return m


def test_candidates_start_with_the_models_own_and_change_only_the_checks():
    base = DecisionConfig(p_min=0.6, grow_to=0.3, white_level=235, max_surround=240)
    c = candidate_checks(base)
    assert c[0] == base
    assert len(c) == 1 + len(MIN_AREAS) * len(SURROUNDS) * (1 + 2 * len(CHECK_LEVELS)) == 151
    assert len(set(c[1:])) == len(c) - 1
    assert {(d.p_min, d.grow_to, d.white_level, d.method) for d in c} == {
        (0.6, 0.3, 235, "otsu+floor")
    }
    assert sum(d.min_saturated == 0 for d in c) == len(MIN_AREAS) * len(SURROUNDS)  # no white check
    # a model without a white check is offered one at the decision's usual share
    assert {d.min_saturated for d in candidate_checks(replace(base, min_saturated=0))} == {0, 0.005}


def test_balanced_accuracy_and_choose_by_hand():
    glare = np.array([1, 1, 1, 1, 0, 0], bool)
    # recall 3/4 and 1 of 2 clear frames flagged: (0.75 + 0.5) / 2
    assert balanced_accuracy(np.array([1, 1, 1, 0, 1, 0], bool), glare) == pytest.approx(0.625)
    flags = np.array(
        [[1, 1, 1], [0, 1, 1], [0, 1, 1], [0, 1, 1], [0, 1, 0], [0, 0, 0]], bool
    )  # columns: 0.625, 0.75, 1.0
    assert choose(flags, glare) == 2
    assert choose(flags[:, [1, 1]], glare) == 0  # a tie keeps the first (the model's own)
    with pytest.raises(GlareDetError, match="frames with glare and frames without"):
        choose(flags, np.ones(6, bool))


def test_fit_finds_the_checks_that_keep_yellow_suns_and_drop_grey_skies(tmp_path):
    reports = training_reports(_camera(tmp_path))
    res = fit_checks(Bright(DecisionConfig(p_min=0.5)), reports)
    own = {r["source"]: r for r in res.rows}
    assert own["suns"]["recall"] == {"own": 0.0, "fitted": 1.0}
    assert own["skies"]["false_alarms"] == {"own": 0.0, "fitted": 0.0}
    assert own["all"]["frames"] == 8 and own["all"]["with_glare"] == 4
    d = res.decision
    assert d.min_saturated > 0 and d.saturation_channel == "max"
    assert GREY[0] < d.saturation_level <= 255
    assert "white on max(R, G, B)" in res.describe() and "| all | 8 | 4 |" in res.markdown()


def test_a_frame_that_cannot_be_read_is_skipped_and_listed(tmp_path):
    manifest = _camera(tmp_path)
    reports = training_reports(manifest)
    Path(reports[1].frames[0].path).write_bytes(b"not an image")
    res = fit_checks(Bright(DecisionConfig()), reports)
    assert [Path(p).name for p, _ in res.skipped] == [reports[1].frames[0].path.name]
    assert res.rows[-1]["frames"] == 7


def test_fitting_refuses_one_kind_of_frame_and_a_rule_without_checks(tmp_path):
    reports = training_reports(_camera(tmp_path), ["suns"])
    with pytest.raises(GlareDetError, match="all with glare"):
        fit_checks(Bright(DecisionConfig()), reports)
    with pytest.raises(GlareDetError, match="no checks to fit"):
        fit_checks(Bright(DecisionConfig(method="otsu")), reports)
    score = FrameScore(weights=(1.0,) * 7, bias=-3.0, threshold=0.5)
    with pytest.raises(GlareDetError, match="--score-checks"):
        fit_checks(Bright(DecisionConfig(frame_score=score)), reports)
    both = training_reports(_camera(tmp_path / "c"))  # the score and the checks together
    res = fit_checks(Bright(DecisionConfig(frame_score=score, score_checks=True)), both)
    assert res.decision.frame_score == score and res.decision.score_checks
    with pytest.raises(GlareDetError, match="no training source named"):
        training_reports(_camera(tmp_path / "b"), ["nope"])


def test_the_fitted_model_folder_loads_with_its_checks(tmp_path):
    manifest = _camera(tmp_path)
    det = GlareDetector.load(pretrained_dir("fast"), backend="torch")
    res = fit_checks(det, training_reports(manifest))
    out = tmp_path / "out" / "mine"
    (out).mkdir(parents=True)
    (out / "old.txt").write_text("replaced as a whole")
    path, _ = write_fitted(pretrained_dir("fast"), res, out)
    assert path == out and not (out / "old.txt").exists()
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["mine"]  # no temp dir left
    again = GlareDetector.load(out, backend="torch")
    assert again.decision == res.decision
    doc = json.loads((out / "fit_checks.json").read_text())
    assert doc["decision"] == res.decision.to_dict() and doc["rows"] == res.rows
    with pytest.raises(GlareDetError, match="shipped model's folder"):
        write_fitted(out, res, pretrained_dir("fast"))
    shipped = GlareDetector.load(pretrained_dir("fast"), backend="torch")
    image = np.asarray(Image.open(training_reports(manifest)[0].frames[0].path).convert("RGB"))
    np.testing.assert_array_equal(again.probability(image), shipped.probability(image))


def test_cli_fits_writes_and_refuses_to_overwrite(tmp_path, capsys):
    manifest = _camera(tmp_path)
    out = tmp_path / "mine"
    args = ["fit-checks", str(manifest), "--model", "fast", "--backend", "torch", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "| suns | 4 | 4 |" in text and "model written to" in text
    assert (out / "config.json").is_file() and (out / "fit_checks.json").is_file()
    assert main(args) != 0 and "exists; pass --force" in capsys.readouterr().err
    assert main([*args, "--force"]) == 0
    capsys.readouterr()
    one_kind = ["fit-checks", str(manifest), "--sources", "skies", "--out", str(tmp_path / "x")]
    assert main([*one_kind, "--model", "fast"]) != 0
    err = capsys.readouterr().err
    assert "frames with glare and frames without" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
    missing = ["fit-checks", str(manifest), "--model", str(tmp_path / "nope"), "--out", str(out)]
    assert main([*missing, "--force"]) == 2 and "not found" in capsys.readouterr().err


def test_a_clear_video_adds_every_tenth_frame(tmp_path):
    import cv2

    from glaredet.fitchecks import VIDEO_STRIDE, fit_frames

    manifest = _camera(tmp_path, skies=1)
    writer = cv2.VideoWriter(
        str(tmp_path / "drive.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64)
    )
    for _ in range(25):
        writer.write(cv2.imread(str(tmp_path / "clear" / "sky0.png")))
    writer.release()
    with manifest.open("a") as fh:
        fh.write('[[source]]\nname = "drive"\nkind = "video"\npath = "drive.avi"\nglare = false\n')
    reports = training_reports(manifest)
    table = fit_frames(Bright(DecisionConfig()), reports, [DecisionConfig()])
    drive = [i for s, i in table.ids if s == "drive"]
    assert drive == [f"frame{k}" for k in range(0, 25, VIDEO_STRIDE)]
    assert not table.glare[-len(drive) :].any()
