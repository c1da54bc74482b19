from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from PIL import Image

from glaredet.cli import main
from glaredet.decision import DecisionConfig
from glaredet.io import read_image, write_image
from glaredet.model import ModelConfig, build_model
from glaredet.modelio import save_model
from glaredet.synthetic import example_scene


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    torch.manual_seed(0)
    net = build_model(ModelConfig(("rgb",), width=4, depth=2, input_size=32))
    return str(save_model(tmp_path_factory.mktemp("m") / "model", net, DecisionConfig()))


@pytest.fixture()
def inputs(tmp_path):
    d = tmp_path / "in"
    img, _ = example_scene(50, 30)
    write_image(d / "a.png", img)
    write_image(d / "sub" / "b.jpg", img[:20, :40])
    (d / "sub" / "corrupt.jpg").write_bytes(b"\xff\xd8\xff\xe0" + b"junk" * 50)
    (d / "notes.txt").write_text("not an image and not an image extension")
    (d / "empty.png").write_bytes(b"")
    (d / "fake.png").write_text("text pretending to be a png")
    return d


def test_single_image(tmp_path, model_dir, inputs, capsys):
    out = tmp_path / "out"
    rc = main(
        [
            "detect",
            str(inputs / "a.png"),
            "--out",
            str(out),
            "--model",
            model_dir,
            "--overlay",
            "--jsonl",
            "-",
        ]
    )
    assert rc == 0
    recs = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(recs) == 1
    r = recs[0]
    assert {
        "path",
        "width",
        "height",
        "has_glare",
        "glare_fraction",
        "threshold",
        "regions",
    } <= set(r)
    assert (r["width"], r["height"]) == (50, 30)
    mask = np.asarray(Image.open(out / "a_mask.png"))
    assert mask.shape == (30, 50) and set(np.unique(mask)) <= {0, 255}
    assert read_image(out / "a_overlay.jpg").shape == (30, 50, 3)


def test_folder_with_bad_files(tmp_path, model_dir, inputs, capsys):
    out = tmp_path / "out"
    jl = tmp_path / "stats.jsonl"
    rc = main(["detect", str(inputs), "--out", str(out), "--model", model_dir, "--jsonl", str(jl)])
    assert rc == 1
    recs = {r["path"].split("/")[-1]: r for r in map(json.loads, jl.read_text().splitlines())}
    assert set(recs) == {"a.png", "b.jpg", "corrupt.jpg", "empty.png", "fake.png"}
    for bad in ("corrupt.jpg", "empty.png", "fake.png"):
        assert "error" in recs[bad] and "width" not in recs[bad]
    for good in ("a.png", "b.jpg"):
        assert "error" not in recs[good]
    assert sorted(p.name for p in out.iterdir()) == ["a_mask.png", "b_mask.png"]
    err = capsys.readouterr().err.splitlines()
    assert sum(line.startswith("glaredet: error: ") for line in err) == 3


def test_glob_and_missing(tmp_path, model_dir, inputs, capsys):
    out = tmp_path / "out"
    rc = main(
        [
            "detect",
            str(inputs / "**" / "*.jpg"),
            str(inputs / "nope.png"),
            "--out",
            str(out),
            "--model",
            model_dir,
            "--jsonl",
            "-",
        ]
    )
    assert rc == 1
    recs = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [r.get("error") is None for r in recs] == [True, False, False]
    assert "no such file" in recs[-1]["error"]


def test_existing_outputs_need_force(tmp_path, model_dir, inputs, capsys):
    out = tmp_path / "out"
    args = ["detect", str(inputs / "a.png"), "--out", str(out), "--model", model_dir]
    assert main(args) == 0
    before = (out / "a_mask.png").read_bytes()
    capsys.readouterr()
    assert main(args) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "a_mask.png").read_bytes() == before
    assert main([*args, "--force"]) == 0


@pytest.mark.parametrize("damage", ["missing", "bad-json", "truncated", "not-a-dir"])
def test_wrong_model(tmp_path, model_dir, inputs, capsys, damage):
    import shutil

    m = tmp_path / "model"
    shutil.copytree(model_dir, m)
    if damage == "missing":
        shutil.rmtree(m)
    elif damage == "bad-json":
        (m / "config.json").write_text("{")
    elif damage == "truncated":
        data = (m / "model.safetensors").read_bytes()
        (m / "model.safetensors").write_bytes(data[:100])
    else:
        shutil.rmtree(m)
        m.write_text("x")
    out = tmp_path / "out"
    rc = main(["detect", str(inputs / "a.png"), "--out", str(out), "--model", str(m)])
    assert rc == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("glaredet: error: ") and "model" in err[0]
    assert not out.exists() or list(out.iterdir()) == []


@pytest.mark.parametrize(
    "make",
    [lambda p: p.write_bytes(b""), lambda p: p.write_text("text"), lambda p: p.mkdir()],
    ids=["empty", "text", "directory"],
)
def test_single_bad_input(tmp_path, model_dir, capsys, make):
    bad = tmp_path / "bad.jpg"
    make(bad)
    out = tmp_path / "out"
    rc = main(
        [
            "detect",
            str(bad),
            "--out",
            str(out),
            "--model",
            model_dir,
            "--jsonl",
            str(tmp_path / "s.jsonl"),
        ]
    )
    assert rc == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("glaredet: error: ") and "bad.jpg" in err[0]
    assert not out.exists() or list(out.iterdir()) == []
    assert "error" in json.loads((tmp_path / "s.jsonl").read_text())


def test_usage_error_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["detect"])
    assert exc.value.code == 2


def test_detect_decision_overrides(tmp_path, monkeypatch):
    import glaredet.batch as batch
    from glaredet.cli import main

    seen = []

    def fake_run_jobs(jobs, detector, fh, progress, workers, max_pixels):
        seen.append(detector.decision)
        return len(jobs), 0

    monkeypatch.setattr(batch, "run_jobs", fake_run_jobs)
    img = tmp_path / "a.png"
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(img)
    args = ["detect", str(img), "--out", str(tmp_path / "o")]
    flags = ["--p-min", "0.4", "--min-area", "0.03", "--max-surround", "256"]
    assert main([*args, *flags, "--white-level", "235", "--grow-to", "0.3"]) == 0
    assert (seen[0].p_min, seen[0].min_area, seen[0].max_surround) == (0.4, 0.03, 256)
    assert (seen[0].white_level, seen[0].grow_to) == (235, 0.3)


@pytest.mark.parametrize(
    ("flag", "value", "says"),
    [
        ("--grow-to", "1.5", ["grow_to must be in [0, 1]", "--grow-to"]),
        ("--white-level", "100", ["white_level must be in [128, 255]"]),
    ],
)
def test_decision_override_out_of_range_is_a_usage_error(tmp_path, capsys, flag, value, says):
    img = tmp_path / "a.png"
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(img)
    out = tmp_path / "o"
    assert main(["detect", str(img), "--out", str(out), flag, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in says)
    assert not out.exists()


def test_frame_rule_flags_reach_the_decision(tmp_path, monkeypatch, capsys):
    """--score-checks and --no-frame-score set the frame rule of any command's model
    (here detect's); --score-checks on a model without a learned frame score is a one-line
    usage error that writes nothing, and the two flags together are refused."""
    import shutil

    import glaredet.batch as batch
    from glaredet.cli import main
    from glaredet.decision import DecisionConfig
    from glaredet.detector import pretrained_dir
    from glaredet.framescore import FrameScore
    from glaredet.modelio import read_model_files, set_decision

    seen = []
    monkeypatch.setattr(
        batch, "run_jobs", lambda jobs, detector, *a, **kw: seen.append(detector.decision) or (1, 0)
    )
    scored = tmp_path / "scored"
    shutil.copytree(pretrained_dir("fast"), scored)
    (scored / "model.onnx").unlink()  # the decision lives in config.json
    fs = FrameScore((20.0,) + (0.0,) * 6, -10.0, 0.5)
    set_decision(scored, DecisionConfig(frame_score=fs))
    assert read_model_files(scored).decision.frame_score == fs
    img = tmp_path / "a.png"
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(img)
    args = ["detect", str(img), "--out", str(tmp_path / "o"), "--model", str(scored)]
    assert main([*args, "--score-checks"]) == 0 and seen[-1].score_checks
    assert main([*args, "--no-frame-score"]) == 0 and seen[-1].frame_score is None
    assert main(args) == 0 and seen[-1].frame_score == fs and not seen[-1].score_checks
    capsys.readouterr()
    out = tmp_path / "o2"
    assert main(["detect", str(img), "--out", str(out), "--score-checks"]) == 2  # default: none
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--score-checks" in err[0] and "no" in err[0] and not out.exists()
    with pytest.raises(SystemExit) as stop:
        main([*args, "--score-checks", "--no-frame-score"])
    assert stop.value.code == 2
