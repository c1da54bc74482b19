"""Hostile input: the reproducers of the hostile-input report, one regression test each
(a batch that never dies, outputs that meet, models that fail closed, configs checked at
load)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from glaredet import GlareDetector
from glaredet.batch import plan_jobs, run_jobs
from glaredet.cli import main
from glaredet.decision import DecisionConfig
from glaredet.errors import ModelFileError, ModelOutputError
from glaredet.io import write_image
from glaredet.model import ModelConfig, build_model
from glaredet.modelio import read_model_files, save_model
from glaredet.synthetic import example_scene
from tests.helpers import header_only_png


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    torch.manual_seed(0)
    net = build_model(ModelConfig(("rgb",), width=2, depth=2, input_size=32))
    return save_model(tmp_path_factory.mktemp("m") / "m", net, DecisionConfig(p_min=0.0))


def _images(folder: Path, names: list[str]) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i, n in enumerate(names):
        write_image(folder / n, example_scene(40, 30, seed=i)[0])
        out.append(folder / n)
    return out


class _Breaks:
    """A detector that fails on the second image the way a real one did (an unexpected
    exception of any type), and detects the others."""

    def __init__(self, inner: GlareDetector, exc: BaseException) -> None:
        self.inner, self.exc, self.calls = inner, exc, 0

    def detect(self, image: np.ndarray):
        self.calls += 1
        if self.calls == 2:
            raise self.exc
        return self.inner.detect(image)


@pytest.mark.parametrize(
    "exc",
    [MemoryError("Unable to allocate 2.19 GiB"), TypeError("bad"), IndexError("i"),
     RuntimeError("cv2.error: (-215)")],
)  # fmt: skip
def test_an_unexpected_failure_of_one_input_never_stops_the_batch(model_dir, tmp_path, exc):
    paths = _images(tmp_path / "in", ["a.png", "b.png", "c.png"])
    jobs = plan_jobs([str(p) for p in paths], tmp_path / "out", with_overlay=False)
    buf = io.StringIO()
    det = _Breaks(GlareDetector.load(model_dir, backend="torch"), exc)
    ok, failed = run_jobs(jobs, det, buf, workers=0)  # type: ignore[arg-type]
    recs = [json.loads(line) for line in buf.getvalue().splitlines()]
    assert (ok, failed) == (2, 1) and len(recs) == 3
    assert recs[1]["error"].startswith(f"unexpected {type(exc).__name__}: ")
    assert (tmp_path / "out" / "c_mask.png").is_file()


def test_stems_stay_unique_whatever_the_inputs_are_named(tmp_path):
    """good.png, good.jpg and a file already named like good.png's hashed stem."""
    a, b = _images(tmp_path / "in", ["good.png", "good.jpg"])
    first = plan_jobs([str(a), str(b)], tmp_path / "out", False)
    taken = first[0].mask_out.name.removesuffix("_mask.png")
    (c,) = _images(tmp_path / "other", [f"{taken}.png"])
    jobs = plan_jobs([str(a), str(b), str(c)], tmp_path / "out", False)
    names = [j.mask_out.name for j in jobs]
    assert len(set(names)) == 3, names


def test_outputs_that_meet_are_refused_before_any_input_is_read(model_dir, tmp_path, capsys):
    (a,) = _images(tmp_path / "in", ["x.png"])
    out = tmp_path / "out"
    base = ["detect", str(a), "--out", str(out), "--model", str(model_dir), "--backend", "torch"]
    assert main([*base, "--jsonl", str(out / "x_mask.png")]) != 0
    assert "also another output" in capsys.readouterr().err and not out.exists()
    assert main([*base, "--jsonl", str(a)]) != 0
    assert "also an input" in capsys.readouterr().err and a.stat().st_size > 0
    file_out = tmp_path / "taken"
    file_out.write_text("keep me")
    assert main(["detect", str(a), "--out", str(file_out), "--model", str(model_dir)]) != 0
    assert "is not a folder" in capsys.readouterr().err
    assert file_out.read_text() == "keep me"


def test_a_video_refuses_outputs_on_one_path_and_silly_limits(tmp_path, capsys):
    clip = tmp_path / "in.mp4"
    clip.write_bytes(b"not read")
    same = str(tmp_path / "s.mp4")
    assert main(["video", str(clip), "--out", same, "--jsonl", same]) == 2
    assert "are one path" in capsys.readouterr().err
    assert main(["video", str(clip), "--out", str(clip), "--force"]) == 2
    assert "are one path" in capsys.readouterr().err and clip.read_bytes() == b"not read"
    assert main(["video", str(clip), "--jsonl", str(tmp_path / "j"), "--max-frames", "0"]) == 2
    assert "--max-frames must be >= 1" in capsys.readouterr().err
    assert main(["video", str(clip), "--jsonl", str(tmp_path / "j"), "--margin", "100000"]) == 2
    assert "--margin must be in" in capsys.readouterr().err


def _nan_model(model_dir: Path, tmp_path: Path) -> Path:
    bad = tmp_path / "nan_model"
    bad.mkdir()
    (bad / "config.json").write_text((model_dir / "config.json").read_text())
    state = load_file(str(model_dir / "model.safetensors"))
    save_file({k: torch.full_like(v, float("nan")) if v.is_floating_point() else v
               for k, v in state.items()}, str(bad / "model.safetensors"))  # fmt: skip
    return bad


def test_a_model_with_nan_weights_fails_closed(model_dir, tmp_path, capsys):
    """Refused at load, on either backend (no 2-minute ONNX re-export first), and a map
    that comes out non-finite anyway is that input's error, never "no glare"."""
    bad = _nan_model(model_dir, tmp_path)
    for backend in ("torch", "auto"):
        with pytest.raises(ModelFileError, match="hold NaN or inf"):
            GlareDetector.load(bad, backend=backend)
    (a,) = _images(tmp_path / "in", ["x.png"])
    out, jsonl = tmp_path / "out", tmp_path / "r.jsonl"
    args = ["detect", str(a), "--out", str(out), "--jsonl", str(jsonl), "--model", str(bad)]
    assert main(args) == 1 and "hold NaN or inf" in capsys.readouterr().err
    assert not out.exists() and not jsonl.exists()
    det = GlareDetector.load(model_dir, backend="torch")
    det.backend.probability = lambda x: np.full(x.shape[2:], np.nan, np.float32)
    with pytest.raises(ModelOutputError, match="non-finite"):
        det.detect(example_scene(40, 30, seed=0)[0])
    jobs = plan_jobs([str(a)], tmp_path / "out2", with_overlay=False)
    buf = io.StringIO()
    assert run_jobs(jobs, det, buf, workers=0) == (0, 1)
    rec = json.loads(buf.getvalue())  # strict JSON: no NaN anywhere
    assert "non-finite" in rec["error"] and "has_glare" not in rec


@pytest.mark.parametrize(
    ("section", "key", "value", "says"),
    [
        ("decision", "saturation_level", "abc", "saturation_level must be an integer"),
        ("model", "window", "17", "window must be an integer"),
        ("model", "window", 0, "window must be in"),
        ("model", "input_size", 64.5, "input_size must be an integer"),
        ("model", "input_size", 100000, "input_size must be in"),
        ("model", "separable", "no", "separable must be true or false"),
        ("decision", "p_min", None, "p_min must be a number"),
    ],
)
def test_a_wrong_config_field_fails_at_load_with_one_line(model_dir, tmp_path, section, key,
                                                          value, says):  # fmt: skip
    doc = json.loads((model_dir / "config.json").read_text())
    doc[section][key] = value
    d = tmp_path / "m"
    d.mkdir()
    (d / "config.json").write_text(json.dumps(doc))
    (d / "model.safetensors").write_bytes((model_dir / "model.safetensors").read_bytes())
    with pytest.raises(ModelFileError, match=says):
        read_model_files(d)


def test_a_deeply_nested_config_is_refused(model_dir, tmp_path):
    d = tmp_path / "m"
    d.mkdir()
    (d / "config.json").write_text("[" * 100_000 + "]" * 100_000)
    (d / "model.safetensors").write_bytes((model_dir / "model.safetensors").read_bytes())
    with pytest.raises(ModelFileError, match="nested too deeply"):
        read_model_files(d)


# ------------------------------------------------------------------ memory and decoders
def test_inf_in_a_0_255_float_image_is_white_and_nan_black():
    from glaredet.io import to_rgb8

    a = np.array([[[np.inf] * 3, [np.nan] * 3, [128.0] * 3]], np.float32)
    assert to_rgb8(a)[0, :, 0].tolist() == [255, 0, 128]
    assert to_rgb8(np.array([[np.inf, 0.5]], np.float32))[0, :, 0].tolist() == [255, 128]


def test_a_huge_image_is_refused_from_its_header(tmp_path):
    from glaredet.errors import ImageReadError
    from glaredet.io import read_image

    bomb = header_only_png(tmp_path / "big.png", 14000, 14000)  # 196 MP claimed, 57 bytes
    with pytest.raises(ImageReadError, match="196,000,000 pixels, over the limit of 100,000,000"):
        read_image(bomb)
    write_image(tmp_path / "small.png", np.zeros((50, 100, 3), np.uint8))
    with pytest.raises(ImageReadError, match="100x50 = 5,000 pixels, over the limit of 4,999"):
        read_image(tmp_path / "small.png", max_pixels=4999)
    assert read_image(tmp_path / "small.png", max_pixels=5000).shape == (50, 100, 3)


def test_the_batch_refuses_a_huge_input_and_finishes_the_others(model_dir, tmp_path, capsys):
    (good,) = _images(tmp_path / "in", ["good.png"])
    bomb = header_only_png(tmp_path / "in" / "bomb.png", 14000, 14000)
    out, jsonl = tmp_path / "out", tmp_path / "r.jsonl"
    args = ["detect", str(bomb), str(good), "--out", str(out), "--jsonl", str(jsonl)]
    assert main([*args, "--model", str(model_dir), "--backend", "torch"]) == 1
    recs = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert "over the limit" in recs[0]["error"] and recs[1]["has_glare"] in (True, False)


def test_opencvs_decoders_leave_no_temporary_file_and_obey_the_limit(tmp_path):
    """A Radiance HDR named .png goes to OpenCV; refused there (its pixel limit, here set
    low in a fresh process), it leaves nothing behind in the temporary folder."""
    import os
    import subprocess
    import sys

    import cv2

    ok, buf = cv2.imencode(".hdr", np.full((60, 80, 3), 0.5, np.float32))
    assert ok
    fake = tmp_path / "radiance.png"
    fake.write_bytes(buf.tobytes())
    from glaredet.io import read_image

    assert read_image(fake).shape == (60, 80, 3)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "OPENCV_IO_MAX_IMAGE_PIXELS": "1000"}
    code = (
        "from glaredet.io import read_image\n"
        f"try: read_image({str(fake)!r})\n"
        "except Exception as e: print(type(e).__name__, e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert "ImageReadError" in out.stdout, out.stdout + out.stderr
    assert list(tmp.rglob("*")) == []  # no __opencv_temp file, no folder of ours left


# ------------------------------------------------------------------ signals and locks
def _wait_for(pred, seconds: float = 60.0) -> bool:
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return False


def _stop_midway(cmd: list[str], started, signum: int):
    """Run ``cmd``, send ``signum`` once ``started()`` holds; ``(exit code, stderr)``."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "glaredet.cli", *cmd],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert _wait_for(lambda: started() or proc.poll() is not None)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    return proc.returncode, err


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT"])
def test_a_signal_stops_detect_after_the_input_in_progress(model_dir, tmp_path, signame):
    import signal

    src = tmp_path / "in"
    src.mkdir()
    image = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    for i in range(400):
        write_image(src / f"f{i:03d}.png", image)
    out, jsonl = tmp_path / "out", tmp_path / "r.jsonl"
    cmd = ["detect", str(src), "--out", str(out), "--jsonl", str(jsonl)]
    cmd += ["--model", str(model_dir), "--backend", "torch"]
    code, err = _stop_midway(cmd, lambda: out.is_dir() and any(out.glob("*_mask.png")),
                             getattr(signal, signame))  # fmt: skip
    signum = int(getattr(signal, signame))
    assert code == 128 + signum, err
    recs = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert 1 <= len(recs) < 400
    assert all((out / f"{Path(r['path']).stem}_mask.png").is_file() for r in recs)
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith((".tmp", "-lock"))]
    assert f"stopped by signal {signum}" in err


def test_sigterm_leaves_a_playable_video_and_its_status_lines(model_dir, tmp_path):
    import signal

    import cv2

    clip = tmp_path / "in.mp4"
    w = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"mp4v"), 30, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(900):
        w.write(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8))
    w.release()
    out, jsonl = tmp_path / "o.mp4", tmp_path / "s.jsonl"
    cmd = ["video", str(clip), "--out", str(out), "--jsonl", str(jsonl)]
    cmd += ["--model", str(model_dir), "--backend", "torch"]

    def writing() -> bool:
        return any(p.stat().st_size > 20_000 for p in tmp_path.glob(".o.mp4*"))

    code, err = _stop_midway(cmd, writing, signal.SIGTERM)
    assert code == 143, err
    lines = jsonl.read_text().splitlines()
    cap = cv2.VideoCapture(str(out))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    assert 1 <= len(lines) < 900 and frames == len(lines)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_two_runs_into_one_folder_cannot_overlap(model_dir, tmp_path, capsys):
    from glaredet.io import output_lock

    (a,) = _images(tmp_path / "in", ["x.png"])
    out = tmp_path / "out"
    with output_lock(out):
        code = main(["detect", str(a), "--out", str(out), "--model", str(model_dir)])
    assert code == 1 and "another glaredet run is writing there" in capsys.readouterr().err
    assert main(["detect", str(a), "--out", str(out), "--model", str(model_dir)]) == 0
    assert not list(tmp_path.glob(".*lock"))


def test_an_onnx_file_is_bound_to_the_whole_network_config(model_dir, tmp_path):
    """Weights alone do not pin a network: an ONNX file exported before config.json's
    model section changed (same tensors, another window) is stale and is rebuilt."""
    pytest.importorskip("onnxruntime")
    import shutil

    from glaredet.onnxexport import export_onnx

    d = tmp_path / "m"
    shutil.copytree(model_dir, d)
    export_onnx(d, d / "model.onnx")
    doc = json.loads((d / "config.json").read_text())
    doc["model"]["window"] = 19
    (d / "config.json").write_text(json.dumps(doc))
    det = GlareDetector.load(d, backend="onnxruntime")
    assert json.loads(det.backend.metadata["glaredet_config"])["model"]["window"] == 19


def test_memory_running_out_while_decoding_is_that_files_error(tmp_path, monkeypatch):
    import glaredet.io as gio
    from glaredet.errors import ImageReadError

    (a,) = _images(tmp_path, ["x.png"])

    def no_memory(*args, **kw):
        raise MemoryError("Unable to allocate 2.19 GiB")

    monkeypatch.setattr(gio, "_decode", no_memory)
    with pytest.raises(ImageReadError, match="too large to decode in the memory left"):
        gio.read_image(a)


def test_an_onnx_file_whose_metadata_was_copied_onto_another_graph_is_refused(model_dir,
                                                                            tmp_path):  # fmt: skip
    """The graph of a 3-channel network under the metadata of a 6-channel one."""
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from glaredet.onnxexport import export_onnx

    torch.manual_seed(1)
    two = build_model(ModelConfig(("rgb", "hsv"), width=2, depth=2, input_size=32))
    other = save_model(tmp_path / "two", two, DecisionConfig())
    export_onnx(other, tmp_path / "two.onnx")
    export_onnx(model_dir, tmp_path / "one.onnx")
    graph = onnx.load(str(tmp_path / "one.onnx"))
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "two.onnx")).metadata_props}
    del graph.metadata_props[:]
    for k, v in meta.items():
        graph.metadata_props.add(key=k, value=v)
    onnx.save(graph, str(tmp_path / "forged.onnx"))
    with pytest.raises(ModelFileError, match="metadata copied from another model"):
        GlareDetector.load(tmp_path / "forged.onnx")


def test_a_decoders_own_complaints_stay_off_stderr(tmp_path):
    """A TIFF without its strips: Pillow refuses it, OpenCV's TIFF decoder would print an
    [ERROR] line of its own; stderr holds only glaredet's one line and the summary."""
    import struct
    import subprocess
    import sys

    entries = [(256, 3, 1, 4), (257, 3, 1, 4), (258, 3, 1, 8), (259, 3, 1, 1), (262, 3, 1, 1)]
    ifd = struct.pack("<H", len(entries))
    for tag, typ, count, value in entries:
        ifd += struct.pack("<HHII", tag, typ, count, value)
    tif = tmp_path / "nostrips.tif"
    tif.write_bytes(b"II*\x00" + struct.pack("<I", 8) + ifd + struct.pack("<I", 0))
    cmd = [sys.executable, "-m", "glaredet.cli", "detect", str(tif), "--out", str(tmp_path / "o")]
    out = subprocess.run(cmd, capture_output=True, text=True)
    lines = out.stderr.splitlines()
    assert out.returncode == 1 and len(lines) == 2, out.stderr
    assert lines[0].startswith("glaredet: error: ") and "ERROR" not in out.stderr


def test_a_bomb_between_two_good_images_under_a_4_gb_address_limit(model_dir, tmp_path):
    """The report's reproducer: under ``ulimit -v 4 GB``, a 14000x14000 PNG between two
    good images; it is refused from its header and both good images are done."""
    import subprocess
    import sys

    a, b = _images(tmp_path / "in", ["a.png", "c.png"])
    bomb = header_only_png(tmp_path / "in" / "b.png", 14000, 14000)
    jsonl = tmp_path / "r.jsonl"
    code = (
        "import resource, sys\n"
        "resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))\n"
        "from glaredet.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    args = ["detect", str(a), str(bomb), str(b), "--out", str(tmp_path / "o")]
    args += ["--jsonl", str(jsonl), "--model", str(model_dir), "--backend", "torch"]
    env_run = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert env_run.returncode == 1, env_run.stderr
    recs = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert ["error" in r for r in recs] == [False, True, False]
    assert "over the limit" in recs[1]["error"]


def test_a_run_that_stops_exits_with_the_signal_then_ctrl_c_then_its_own_status():
    import signal

    from glaredet.stopping import run_status

    assert run_status(signal.SIGTERM, True, otherwise=1) == 143  # the signal asked first
    assert run_status(signal.SIGINT, False) == 130
    assert run_status(None, True, otherwise=1) == 130
    assert run_status(None, False) == 0 and run_status(None, False, otherwise=1) == 1
