from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from glaredet.cli import main
from glaredet.io import write_image
from glaredet.synthetic import example_scene


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("glaredet: error: ")
    return err[0]


@pytest.fixture()
def scene_png(tmp_path):
    img, _ = example_scene(64, 48)
    write_image(tmp_path / "scene.png", img)
    return tmp_path / "scene.png"


def test_represent_writes_all_images(tmp_path, scene_png):
    out = tmp_path / "out"
    assert main(["represent", str(scene_png), "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        f"scene_{n}.png" for n in ("rgb", "hsv", "contrast", "photometric", "panel")
    )
    # refuses to overwrite without --force, works with it
    assert main(["represent", str(scene_png), "--out", str(out)]) == 2
    assert main(["represent", str(scene_png), "--out", str(out), "--force"]) == 0


@pytest.mark.parametrize(
    "make",
    [
        lambda p: p.write_bytes(b""),
        lambda p: p.write_text("not an image"),
        lambda p: p.write_bytes(b"\xff\xd8\xff\xe0" + b"junk" * 30),
        lambda p: p.mkdir(),
        lambda p: None,
    ],
    ids=["empty", "text", "corrupt", "directory", "missing"],
)
def test_represent_bad_input_one_line_no_output(tmp_path, capsys, make):
    bad = tmp_path / "bad.jpg"
    make(bad)
    out = tmp_path / "out"
    assert main(["represent", str(bad), "--out", str(out)]) == 1
    assert "bad.jpg" in _one_line_error(capsys)
    assert not out.exists() or list(out.iterdir()) == []


def test_data_check_json_and_errors(tmp_path, capsys):
    d = tmp_path / "RGB" / "try_000"
    (d / "images").mkdir(parents=True)
    (d / "masks").mkdir()
    write_image(d / "masks" / "try_000_GT.png", np.zeros((4, 4, 3), np.uint8))
    assert main(["data", "check", str(tmp_path), "--json"]) == 1
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert doc["pairs"] == 0 and doc["problems"][0]["id"] == "try_000"
    assert "no usable" in err
    assert main(["data", "check", str(tmp_path / "nope")]) == 1
    assert "no such folder" in _one_line_error(capsys)


@pytest.mark.slow
def test_data_check_real(dataset_dir, capsys):
    assert main(["data", "check", str(dataset_dir)]) == 0
    text = capsys.readouterr().out
    assert "usable pairs: 199" in text and "try_102" in text and "try_017" in text


@pytest.mark.parametrize("module", ["glaredet", "glaredet.cli"])
def test_console_script_usage_error_exit_2(module):
    r = subprocess.run([sys.executable, "-m", module, "represent"], capture_output=True, text=True)
    assert r.returncode == 2 and "usage" in r.stderr
