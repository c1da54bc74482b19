"""ONNX export and the two inference backends (issue: real time on a CPU)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from glaredet import GlareDetector
from glaredet import backends as bk
from glaredet.decision import DecisionConfig
from glaredet.detector import PRETRAINED
from glaredet.errors import ModelFileError, UnknownNameError
from glaredet.model import ModelConfig, build_model
from glaredet.modelio import read_model_files, save_model
from glaredet.onnxexport import (
    ONNX_NAME,
    ExportCheckError,
    export_onnx,
    onnx_for,
    read_onnx_metadata,
    restamp_onnx,
    verify_onnx,
    weights_sha256,
)
from glaredet.synthetic import example_scene

SIZES = [(1, 1), (2, 9), (31, 17), (240, 320), (481, 643)]


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    torch.manual_seed(1)
    net = build_model(ModelConfig(("rgb", "photometric"), width=4, depth=3, input_size=64))
    d = save_model(tmp_path_factory.mktemp("m") / "model", net, DecisionConfig(p_min=0.5))
    export_onnx(d)
    return d


def _images():
    rng = np.random.default_rng(3)
    ims = [rng.integers(0, 256, (*hw, 3), dtype=np.uint8) for hw in SIZES]
    return [*ims, example_scene(320, 240, seed=4)[0]]


def test_export_writes_metadata_and_matches_torch(model_dir):
    meta = read_onnx_metadata(model_dir / ONNX_NAME)
    assert meta["weights_sha256"] == weights_sha256(model_dir / "model.safetensors")
    assert meta["pad_multiple"] == "8"
    doc = json.loads(meta["glaredet_config"])
    assert doc == json.loads((model_dir / "config.json").read_text())


def test_backends_give_the_same_probabilities_and_masks(model_dir):
    t = GlareDetector.load(model_dir, backend="torch")
    o = GlareDetector.load(model_dir, backend="onnxruntime")
    assert (t.backend_name, o.backend_name) == ("torch", "onnxruntime")
    for im in _images():
        rt, ro = t.detect(im), o.detect(im)
        assert np.abs(rt.probability - ro.probability).max() <= 1e-4
        # a pixel could only differ if it sat within 1e-4 of the threshold
        near = np.abs(rt.probability - rt.threshold) <= 1e-4
        assert not np.any((rt.mask != ro.mask) & ~near)
        assert rt.threshold == pytest.approx(ro.threshold, abs=1e-3)


@pytest.mark.slow
def test_onnx_file_alone_is_a_model(model_dir, tmp_path):
    """Exported outside its model directory, an ONNX file is self-contained and a model on
    its own; the one inside reads its weights from model.safetensors beside it, and copied
    away alone it says so."""
    alone = export_onnx(model_dir, tmp_path / "alone.onnx").path
    assert alone.stat().st_size > (model_dir / ONNX_NAME).stat().st_size
    copied = tmp_path / "copied.onnx"
    copied.write_bytes((model_dir / ONNX_NAME).read_bytes())
    with pytest.raises(ModelFileError, match=r"model\.safetensors beside it"):
        GlareDetector.load(copied)
    det = GlareDetector.load(alone)
    assert det.backend_name == "onnxruntime"
    assert det.config == GlareDetector.load(model_dir, backend="torch").config
    assert det.decision.p_min == 0.5
    with pytest.raises(ModelFileError, match="onnxruntime, not torch"):
        GlareDetector.load(alone, backend="torch")


def test_verify_refuses_a_wrong_export(model_dir):
    from glaredet.modelio import load_network, read_model_files

    files = read_model_files(model_dir)
    other = build_model(files.model)  # fresh random weights: not what the file holds
    with pytest.raises(ExportCheckError, match="differs from torch"):
        verify_onnx(other, model_dir / ONNX_NAME)
    worst, n = verify_onnx(load_network(files), model_dir / ONNX_NAME, [example_scene()[0]])
    assert worst <= 1e-4 and n == 5


@pytest.mark.slow
def test_stale_onnx_is_rebuilt(tmp_path):
    torch.manual_seed(2)
    cfg = ModelConfig(("rgb",), width=2, depth=2, input_size=32)
    d = save_model(tmp_path / "m", build_model(cfg), DecisionConfig())
    first = onnx_for(d)
    assert first == d / ONNX_NAME
    old = read_onnx_metadata(first)["weights_sha256"]
    save_model(d, build_model(cfg), DecisionConfig())  # retrained in place
    again = onnx_for(d)
    new = read_onnx_metadata(again)["weights_sha256"]
    assert new != old and new == weights_sha256(d / "model.safetensors")


def test_missing_onnx_without_torch_is_a_clear_error(tmp_path, monkeypatch):
    torch.manual_seed(2)
    cfg = ModelConfig(("rgb",), width=2, depth=2, input_size=32)
    d = save_model(tmp_path / "m", build_model(cfg), DecisionConfig())
    monkeypatch.setattr(bk, "available_backends", lambda: ("onnxruntime",))
    with pytest.raises(ModelFileError, match="glaredet export"):
        GlareDetector.load(d)
    (d / ONNX_NAME).write_bytes(b"not onnx at all")
    with pytest.raises(ModelFileError, match="torch is not installed"):
        GlareDetector.load(d, backend="onnxruntime")


def test_corrupt_onnx_file(tmp_path, model_dir):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes((model_dir / ONNX_NAME).read_bytes()[:5000])
    with pytest.raises(ModelFileError, match="not a valid ONNX model"):
        GlareDetector.load(bad)
    with pytest.raises(ModelFileError, match="no such ONNX file"):
        GlareDetector.load(tmp_path / "none.onnx")


def test_backend_selection(monkeypatch):
    assert bk.resolve_backend("auto") == "onnxruntime"
    assert bk.resolve_backend("torch") == "torch"
    with pytest.raises(UnknownNameError, match="backend"):
        bk.resolve_backend("tensorrt")
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # as if not installed
    assert bk.resolve_backend("auto") == "torch"
    with pytest.raises(bk.BackendUnavailableError, match=r"glaredet\[onnx\]"):
        bk.resolve_backend("onnxruntime")
    with pytest.raises(bk.BackendUnavailableError):
        GlareDetector.from_pretrained(backend="onnxruntime")
    assert GlareDetector.from_pretrained().backend_name == "torch"


def test_pad_to_multiple_follows_the_network_rule():
    x = np.arange(2 * 5 * 3, dtype=np.float32).reshape(2, 5, 3)
    p = bk.pad_to_multiple(x, 4)
    assert p.shape == (2, 8, 4)
    ref = torch.nn.functional.pad(torch.from_numpy(x)[None], (0, 1, 0, 3), mode="reflect")
    np.testing.assert_array_equal(p, ref[0].numpy())
    tiny = bk.pad_to_multiple(x[:, :1, :1], 4)  # too small to reflect: replicate
    assert tiny.shape == (2, 4, 4) and np.all(tiny[0] == x[0, 0, 0])


@pytest.mark.parametrize("name", PRETRAINED)
def test_shipped_models_run_without_torch(name):
    """The shipped ONNX files detect with torch made unimportable (inference-only install)."""
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from glaredet import GlareDetector\n"
        "from glaredet.synthetic import example_scene\n"
        f"det = GlareDetector.from_pretrained({name!r})\n"
        "r = det.detect(example_scene()[0])\n"
        "print(det.backend_name, r.has_glare, r.mask.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["onnxruntime", "True", "(480,", "640)"]


@pytest.mark.parametrize("name", PRETRAINED)
def test_shipped_onnx_is_current(name):
    from glaredet.detector import pretrained_dir

    d = pretrained_dir(name)
    meta = read_onnx_metadata(d / ONNX_NAME)
    assert meta["weights_sha256"] == weights_sha256(d / "model.safetensors")
    # the config it embeds (what the file decides with when opened alone) is the folder's
    assert json.loads(meta["glaredet_config"]) == json.loads((d / "config.json").read_text())


def test_a_new_decision_is_restamped_into_the_onnx_file_without_an_export(model_dir, tmp_path):
    import shutil

    from glaredet.modelio import set_decision

    d = tmp_path / "m"
    shutil.copytree(model_dir, d)
    graph_before = (d / ONNX_NAME).read_bytes()
    set_decision(d, DecisionConfig(p_min=0.35, saturation_channel="max", saturation_level=255))
    assert restamp_onnx(d)
    meta = read_onnx_metadata(d / ONNX_NAME)
    assert json.loads(meta["glaredet_config"]) == json.loads((d / "config.json").read_text())
    assert meta["weights_sha256"] == weights_sha256(d / "model.safetensors")
    alone = GlareDetector.load(d / ONNX_NAME)  # the file opened by itself decides anew
    assert alone.decision.p_min == 0.35 and alone.decision.saturation_channel == "max"
    im = example_scene(160, 120, seed=2)[0]
    want = GlareDetector.load(d, backend="torch").probability(im)
    assert np.abs(alone.probability(im) - want).max() <= 1e-4
    assert len((d / ONNX_NAME).read_bytes()) < len(graph_before) + 4096  # weights not inlined
    assert not list(d.glob(".*tmp"))
    # other weights: not current, so nothing is rewritten and an export is needed
    torch.manual_seed(5)
    save_model(d, build_model(read_model_files(d).model), DecisionConfig())
    stale = (d / ONNX_NAME).read_bytes()
    assert not restamp_onnx(d) and (d / ONNX_NAME).read_bytes() == stale
    (d / ONNX_NAME).unlink()
    assert not restamp_onnx(d)


@pytest.mark.slow
def test_cli_export(model_dir, tmp_path):
    from glaredet.cli import main

    out = tmp_path / "x.onnx"
    assert main(["export", str(model_dir), "--onnx", str(out)]) == 0
    assert read_onnx_metadata(out)["pad_multiple"] == "8"
    assert main(["export", str(model_dir), "--onnx", str(out)]) == 2  # exists, no --force
    assert main(["export", str(tmp_path / "nope"), "--onnx", str(tmp_path / "y.onnx")]) == 1
    assert not (tmp_path / "y.onnx").exists()


def test_cli_detect_with_a_corrupt_onnx(tmp_path, capsys):
    from glaredet.cli import main
    from glaredet.io import write_image

    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"\x08\x07garbage")
    img = tmp_path / "a.png"
    write_image(img, example_scene(64, 48)[0])
    rc = main(["detect", str(img), "--out", str(tmp_path / "o"), "--model", str(bad)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "not a valid ONNX model" in err[0]
    assert not (tmp_path / "o" / "a_mask.png").exists()


def test_cli_backends_agree(model_dir, tmp_path):
    from glaredet.cli import main
    from glaredet.io import read_image, write_image

    img = tmp_path / "scene.png"
    write_image(img, example_scene(160, 120, seed=5)[0])
    masks = {}
    for b in ("torch", "onnxruntime"):
        out = tmp_path / b
        args = ["detect", str(img), "--out", str(out), "--model", str(model_dir), "--backend", b]
        assert main([*args, "--threads", "1"]) == 0
        masks[b] = read_image(out / "scene_mask.png")
    assert np.array_equal(masks["torch"], masks["onnxruntime"])


@pytest.mark.parametrize("separable", [True, False])
def test_torch_backend_layouts_agree(separable):
    """Channels-last (the default) is a memory layout: the same probabilities as
    channels-first to float rounding, at odd sizes (padding) and a frame-like one."""
    cfg = ModelConfig(
        representations=("rgb", "photometric"),
        width=8,
        depth=3,
        input_size=64,
        separable=separable,
    )
    torch.manual_seed(0)
    first = bk.TorchBackend(build_model(cfg), channels_last=False)
    torch.manual_seed(0)
    last = bk.TorchBackend(build_model(cfg))
    assert last.channels_last and not first.channels_last
    rng = np.random.default_rng(0)
    for h, w in ((1, 1), (7, 5), (37, 53), (48, 64)):
        x = rng.random((6, h, w), dtype=np.float32)
        a, b = first.probability(x), last.probability(x)
        assert a.shape == b.shape == (h, w) and a.dtype == b.dtype == np.float32
        np.testing.assert_allclose(a, b, atol=1e-5)


@pytest.mark.slow
def test_a_decoder_ending_at_stride_2_exports_and_matches_torch(tmp_path):
    """Its logits are upsampled to the input's size inside the graph, at any H, W."""
    torch.manual_seed(4)
    cfg = ModelConfig(("rgb",), width=2, depth=2, input_size=32, decoder_stride=2)
    d = save_model(tmp_path / "model", build_model(cfg), DecisionConfig(p_min=0.5))
    export_onnx(d)
    t = GlareDetector.load(d, backend="torch")
    o = GlareDetector.load(d, backend="onnxruntime")
    for im in _images():
        assert np.abs(t.detect(im).probability - o.detect(im).probability).max() <= 1e-4


@pytest.mark.slow
def test_context_network_exports_and_matches_torch(tmp_path):
    torch.manual_seed(2)
    cfg = ModelConfig(("rgb", "photometric"), width=4, depth=3, input_size=64, context=True)
    net = build_model(cfg)
    torch.nn.init.normal_(net.context.expand.weight, std=0.5)  # a path that does something
    d = save_model(tmp_path / "model", net, DecisionConfig(p_min=0.5))
    export_onnx(d)
    t = GlareDetector.load(d, backend="torch")
    o = GlareDetector.load(d, backend="onnxruntime")
    for im in _images():
        assert np.abs(t.detect(im).probability - o.detect(im).probability).max() <= 1e-4
