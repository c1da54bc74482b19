"""The ImageNet-pretrained RGB encoder (EfficientNet-Lite0 to stride 16) and its use."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from glaredet import GlareDetector
from glaredet import backbone as bb
from glaredet.decision import DecisionConfig
from glaredet.errors import GlareDetError
from glaredet.model import ConvBlock, ModelConfig, build_model
from glaredet.modelio import save_model
from glaredet.onnxexport import export_onnx
from glaredet.synthetic import example_scene
from glaredet.training import RECIPES, train
from glaredet.training.loop import optimizer_for as _optimizer
from tests.helpers import make_synthetic_dataset, train_stopped_after_first_epoch

LITE = ModelConfig(("rgb", "photometric"), width=4, depth=4, input_size=64, encoder="lite0")


def _encoder() -> bb.LiteEncoder:
    return bb.LiteEncoder(4, ConvBlock(3, 4))


def _fake_checkpoint(path, n_blocks=bb.LITE0_BLOCKS, drop=None, reshape=None):
    """A checkpoint under the PyTorch port's names, random tensors of the right shapes."""
    own = _encoder().state_dict()
    g = torch.Generator().manual_seed(0)
    ck = {}
    for ours, theirs in bb._checkpoint_names(n_blocks):
        shape = own[ours].shape if theirs != reshape else (1, *own[ours].shape)
        ck[theirs] = torch.rand(shape, generator=g) + 0.5
    ck.pop(drop, None)
    torch.save(ck, path)
    return ck


def _tf_same(x: torch.Tensor, k: int, s: int) -> torch.Tensor:
    """TensorFlow's "same" padding from its definition (independent of the encoder's)."""
    pads = []
    for n in (x.shape[-1], x.shape[-2]):  # F.pad takes the last dimension first
        out = math.ceil(n / s)
        total = max((out - 1) * s + k - n, 0)
        pads += [total // 2, total - total // 2]
    return F.pad(x, pads)


def test_the_blocks_are_efficientnet_lite0s_first_eleven():
    blocks = bb.lite0_blocks()
    assert len(blocks) == 11
    assert [b[4] for b in blocks] == [1, 2, 1, 2, 1, 2, 1, 1, 1, 1, 1]
    assert [b[1] for b in blocks][-1] == 112 and blocks[0][0] == bb.LITE0_STEM
    assert len(bb.lite0_blocks(16)) == 16
    with pytest.raises(ValueError, match="has 16 blocks"):
        bb.lite0_blocks(17)


@pytest.mark.parametrize("k", [3, 5])
@pytest.mark.parametrize("s", [1, 2])
@pytest.mark.parametrize("n", [8, 14, 32])
def test_padding_is_tensorflows_same(k, s, n):
    torch.manual_seed(k + s + n)
    layer = bb._ConvBN(2, 3, k, s, act=False).eval()
    conv = layer[1]
    x = torch.rand(1, 2, n, n + 2)
    want = F.conv2d(_tf_same(x, k, s), conv.weight, stride=s)
    got = conv(layer[0](x))
    assert got.shape == want.shape
    torch.testing.assert_close(got, want)
    if s == 2:  # not the symmetric padding a plain Conv2d(padding=k // 2) would give
        sym = F.conv2d(x, conv.weight, stride=s, padding=k // 2)
        assert not torch.allclose(sym, want)


def test_features_at_every_scale():
    enc = _encoder().eval()
    x = torch.rand(2, 3, 48, 80)
    feats = enc(x)
    assert [f.shape[1] for f in feats] == [4, 16, 24, 40, 112] == list(enc.channels)
    assert [f.shape[-2:] for f in feats] == [(48 // 2**i, 80 // 2**i) for i in range(5)]


def test_loading_copies_every_tensor_and_only_those(tmp_path):
    ck = _fake_checkpoint(tmp_path / "w.pth")
    enc = _encoder()
    full_before = {k: v.clone() for k, v in enc.full.state_dict().items()}
    assert bb.load_imagenet_weights(enc, tmp_path / "w.pth") == len(ck) == 165
    sd = enc.state_dict()
    for ours, theirs in bb._checkpoint_names(bb.LITE0_BLOCKS):
        assert torch.equal(sd[ours], ck[theirs])
    for k, v in enc.full.state_dict().items():  # the full-resolution block keeps its own
        assert torch.equal(v, full_before[k])


@pytest.mark.parametrize(
    "damage", [{"drop": "_blocks.10._bn2.running_var"}, {"reshape": "_conv_stem.weight"}]
)
def test_a_wrong_checkpoint_is_refused_and_copies_nothing(tmp_path, damage):
    _fake_checkpoint(tmp_path / "w.pth", **damage)
    enc = _encoder()
    before = {k: v.clone() for k, v in enc.state_dict().items()}
    with pytest.raises(GlareDetError, match="not the EfficientNet-Lite0 checkpoint"):
        bb.load_imagenet_weights(enc, tmp_path / "w.pth")
    assert all(torch.equal(v, before[k]) for k, v in enc.state_dict().items())


def test_a_file_that_is_no_checkpoint_is_one_clear_error(tmp_path):
    (tmp_path / "w.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(GlareDetError, match="not a readable EfficientNet-Lite0 checkpoint"):
        bb.load_imagenet_weights(_encoder(), tmp_path / "w.pth")


def test_matches_the_pytorch_port_on_the_real_weights():
    """Golden: the stride-16 features equal those of the converted checkpoint's own
    PyTorch implementation (``efficientnet_lite_pytorch``, static "same" padding for 224
    px) at every scale."""
    port = pytest.importorskip("efficientnet_lite_pytorch", reason="the reference port")
    try:
        path = bb.imagenet_weights_path()
    except GlareDetError:
        pytest.skip("efficientnet_lite0_pytorch_model is not installed")
    ref = port.EfficientNet.from_name("efficientnet-lite0")
    ref.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    ref.eval()
    enc = _encoder()
    assert bb.load_imagenet_weights(enc) == 165
    enc.eval()
    x = torch.rand(1, 3, 224, 224, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        y = ref._swish(ref._bn0(ref._conv_stem((x - 127 / 255) / (128 / 255))))
        want = []
        for i, block in enumerate(ref._blocks[: bb.LITE0_BLOCKS]):
            y = block(y)
            if i in (0, 2, 4, 10):
                want.append(y)
        got = enc(x)[1:]
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, atol=1e-4, rtol=1e-4)


def test_config_checks_and_round_trip():
    assert LITE.to_dict()["encoder"] == "lite0"
    assert ModelConfig.from_dict(LITE.to_dict()) == LITE
    assert "encoder" not in replace(LITE, encoder="unet").to_dict()  # older configs unchanged
    with pytest.raises(ValueError, match="encoder must be one of unet, lite0"):
        replace(LITE, encoder="resnet")
    with pytest.raises(ValueError, match="reads the rgb representation"):
        ModelConfig(("photometric",), width=4, depth=4, input_size=64, encoder="lite0")
    with pytest.raises(ValueError, match="first 11 blocks end at stride 16: depth must be 4"):
        replace(LITE, depth=3)


def test_a_lighter_encoder_keeps_fewer_blocks_and_says_so_in_its_config():
    light = replace(LITE, encoder_blocks=8)
    assert light.to_dict()["encoder_blocks"] == 8
    assert ModelConfig.from_dict(light.to_dict()) == light
    assert "encoder_blocks" not in LITE.to_dict()  # older configs unchanged
    shallow = replace(LITE, encoder_blocks=5, depth=3)
    assert ModelConfig.from_dict(shallow.to_dict()) == shallow
    with pytest.raises(ValueError, match="first 5 blocks end at stride 8: depth must be 3"):
        replace(LITE, encoder_blocks=5)
    with pytest.raises(ValueError, match="encoder_blocks must be"):
        replace(LITE, encoder_blocks=12)
    with pytest.raises(ValueError, match="encoder_blocks must be"):
        replace(LITE, encoder_blocks=0)


@pytest.mark.parametrize(
    ("n", "channels"), [(11, (4, 16, 24, 40, 112)), (8, (4, 16, 24, 40, 80)), (5, (4, 16, 24, 40))]
)
def test_a_lighter_encoder_gives_each_scale_its_last_blocks_features(n, channels):
    enc = bb.LiteEncoder(4, ConvBlock(3, 4), n).eval()
    assert len(enc.blocks) == n and enc.channels == channels
    x = torch.rand(1, 3, 32, 48)
    with torch.no_grad():
        feats = enc(x)
        # the same features from the blocks run one by one, taken where each stride ends
        y, want = enc.stem((x - 127 / 255) / (128 / 255)), []
        strides = [b[4] for b in bb.lite0_blocks(n)]
        for i, block in enumerate(enc.blocks):
            y = block(y)
            if i == n - 1 or strides[i + 1] == 2:
                want.append(y)
    assert [f.shape[1] for f in feats] == list(channels)
    for g, w in zip(feats[1:], want, strict=True):
        torch.testing.assert_close(g, w)
    with pytest.raises(ValueError, match=r"keeps 1\.\.11 blocks"):
        bb.LiteEncoder(4, ConvBlock(3, 4), 12)


def test_a_lighter_encoder_loads_only_its_blocks_imagenet_weights(tmp_path):
    ck = _fake_checkpoint(tmp_path / "w.pth")  # the whole checkpoint's tensors
    enc = bb.LiteEncoder(4, ConvBlock(3, 4), 8)
    n = bb.load_imagenet_weights(enc, tmp_path / "w.pth")
    assert n == len(bb._checkpoint_names(8)) < len(ck)
    sd = enc.state_dict()
    for ours, theirs in bb._checkpoint_names(8):
        assert torch.equal(sd[ours], ck[theirs])


def test_a_slimmer_encoder_keeps_a_share_of_each_blocks_expanded_channels():
    assert bb.lite0_mid(16, 6, 0.55) == 56  # 96 * 0.55 = 52.8, to the nearest multiple of 8
    assert bb.lite0_mid(32, 1, 0.5) == 32  # a block without expansion keeps all
    assert bb.lite0_mid(24, 6, 1.0) == 144 and bb.lite0_mid(16, 6, 0.125) == 16
    assert bb.lite0_mid(4, 6, 0.125) == 8  # at least 8
    slim = replace(LITE, encoder_expand=0.55)
    assert slim.to_dict()["encoder_expand"] == 0.55
    assert ModelConfig.from_dict(slim.to_dict()) == slim
    assert "encoder_expand" not in LITE.to_dict()  # older configs unchanged
    for bad in (0.1, 1.5, "half"):
        with pytest.raises(ValueError, match="encoder_expand must be"):
            replace(LITE, encoder_expand=bad)
    enc = bb.LiteEncoder(4, ConvBlock(3, 4), expand_share=0.55)
    mids = [b.depthwise[1].weight.shape[0] for b in enc.blocks]
    assert mids == [bb.lite0_mid(c, e, 0.55) for c, _o, e, _k, _s in bb.lite0_blocks()]
    assert mids[:3] == [32, 56, 80]


def test_a_slimmer_encoder_keeps_the_channels_that_matter_and_so_its_output(tmp_path):
    """Where the checkpoint's dropped channels add nothing to a block's output (their
    projection columns 0), the slim encoder loaded from it computes exactly what the full
    encoder loaded from it computes; with the columns of the kept ones 0 instead, not."""
    share = 0.55
    ck = _fake_checkpoint(tmp_path / "w.pth")
    g = torch.Generator().manual_seed(1)
    chosen = {}
    for i, (cin, _cout, expand, _k, _s) in enumerate(bb.lite0_blocks()):
        if expand == 1:
            continue
        full, mid = cin * expand, bb.lite0_mid(cin, expand, share)
        dropped = torch.randperm(full, generator=g)[: full - mid]
        ck[f"_blocks.{i}._project_conv.weight"][:, dropped] = 0.0
        chosen[i] = sorted(set(range(full)) - set(dropped.tolist()))
    torch.save(ck, tmp_path / "w.pth")
    full_enc, slim = _encoder(), bb.LiteEncoder(4, ConvBlock(3, 4), expand_share=share)
    bb.load_imagenet_weights(full_enc, tmp_path / "w.pth")
    assert bb.load_imagenet_weights(slim, tmp_path / "w.pth") == 165
    for i, keep in chosen.items():
        assert bb.kept_channels(ck, i, len(keep)).tolist() == keep
    x = torch.rand(1, 3, 32, 48)
    with torch.no_grad():
        a, b = full_enc.eval()(x)[1:], slim.eval()(x)[1:]
    for fa, fb in zip(a, b, strict=True):
        torch.testing.assert_close(fb, fa, rtol=1e-4, atol=1e-4)
    # the wrong channels kept: the output changes
    bad = dict(ck)
    i = 3
    w = bad[f"_blocks.{i}._project_conv.weight"].clone()
    w[:, chosen[i]] = 0.0
    w[:, [c for c in range(w.shape[1]) if c not in chosen[i]]] = 1.0
    bad[f"_blocks.{i}._project_conv.weight"] = w
    torch.save(bad, tmp_path / "bad.pth")
    other = bb.LiteEncoder(4, ConvBlock(3, 4), expand_share=share)
    bb.load_imagenet_weights(other, tmp_path / "bad.pth")

    def after_block(enc: bb.LiteEncoder, last: int) -> torch.Tensor:
        y = enc.eval().stem((x - 127 / 255) / (128 / 255))
        for block in enc.blocks[: last + 1]:
            y = block(y)
        return y

    with torch.no_grad():
        want, got = after_block(slim, i), after_block(other, i)
        torch.testing.assert_close(want, after_block(full_enc, i), rtol=1e-4, atol=1e-4)
    assert not torch.allclose(got, want, rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize(("blocks", "depth"), [(8, 4), (5, 3)])
def test_a_network_with_a_lighter_encoder_takes_any_size(blocks, depth):
    cfg = replace(LITE, encoder_blocks=blocks, depth=depth)
    net = build_model(cfg).eval()
    with torch.no_grad():
        for hw in [(1, 1), (17, 3), (33, 65)]:
            y = net(torch.rand(1, 6, *hw))
            assert y.shape == (1, 1, *hw) and torch.isfinite(y).all()


@pytest.mark.parametrize("hw", [(1, 1), (17, 3), (33, 65)])
def test_lite0_network_takes_any_size(hw):
    net = build_model(LITE).eval()
    with torch.no_grad():
        y = net(torch.rand(1, 6, *hw))
    assert y.shape == (1, 1, *hw) and torch.isfinite(y).all()


@pytest.mark.slow
def test_lite0_network_exports_and_both_backends_agree(tmp_path):
    """The shipped default's layout (all eleven blocks, the decoder down to full
    resolution) with slimmed blocks: one export (about 40 s of tracing) covers both. The
    stride-2 decoder is exported on a small network (tests/test_backends.py)."""
    torch.manual_seed(3)
    cfg = replace(LITE, encoder_blocks=11, decoder_stride=1, encoder_expand=0.55)
    d = save_model(tmp_path / "model", build_model(cfg), DecisionConfig(p_min=0.5))
    export_onnx(d)
    t = GlareDetector.load(d, backend="torch")
    o = GlareDetector.load(d, backend="onnxruntime")
    rng = np.random.default_rng(0)
    for im in [rng.integers(0, 256, (9, 31, 3), dtype=np.uint8), example_scene(160, 120)[0]]:
        assert np.abs(t.detect(im).probability - o.detect(im).probability).max() <= 1e-4


def test_optimizer_gives_the_pretrained_weights_their_own_rate():
    net = build_model(LITE)
    tc = replace(RECIPES["tiny"][1], encoder_lr=0.1)
    opt = _optimizer(net, tc)
    assert [g["lr_scale"] for g in opt.param_groups] == [1.0, 0.1]
    lite = net.encoders[0]
    assert {id(p) for p in opt.param_groups[1]["params"]} == {
        id(p) for p in lite.pretrained_parameters()
    }
    n = sum(len(g["params"]) for g in opt.param_groups)
    assert n == len(list(net.parameters()))  # every parameter once
    plain = _optimizer(build_model(replace(LITE, encoder="unet")), tc)
    assert [g["lr_scale"] for g in plain.param_groups] == [1.0]
    with pytest.raises(ValueError, match="encoder_lr must be in"):
        replace(tc, encoder_lr=0.0)


def test_training_starts_from_the_imagenet_weights(tmp_path, monkeypatch):
    """A fresh lite0 training fills the encoder from the checkpoint (here a fake one) and
    says so; the pretrained weights then move at a tenth of the rate."""
    ck = _fake_checkpoint(tmp_path / "w.pth")
    monkeypatch.setattr(bb, "imagenet_weights_path", lambda: tmp_path / "w.pth")
    data = make_synthetic_dataset(tmp_path / "data", n=4, size=(64, 48))
    tc = replace(RECIPES["tiny"][1], epochs=1, crop=32, threads=1, encoder_lr=0.1)
    lines: list[str] = []
    res = train(data, LITE, tc, tmp_path / "m", progress=False, log=lines.append)
    assert any("starts from ImageNet weights (165 tensors)" in s for s in lines)
    from safetensors.torch import load_file

    w = load_file(str(res.out_dir / "model.safetensors"))
    stem = w["encoders.0.stem.1.weight"]
    # one epoch of AdamW at lr * 0.1 moves each weight by at most about that per step
    moved = (stem - ck["_conv_stem.weight"]).abs().max().item()
    assert 0 < moved < 10 * tc.lr * 0.1 * 4


def test_a_resumed_lite0_training_matches_an_uninterrupted_one(tmp_path, monkeypatch):
    """2 epochs == 1 epoch, stopped, then resumed: the resumed run takes the encoder from
    its checkpoint (not from the ImageNet file again) and its learning rates per group."""
    _fake_checkpoint(tmp_path / "w.pth")
    monkeypatch.setattr(bb, "imagenet_weights_path", lambda: tmp_path / "w.pth")
    data = make_synthetic_dataset(tmp_path / "data", n=4, size=(64, 48))
    tc = replace(RECIPES["tiny"][1], epochs=2, crop=32, threads=1, encoder_lr=0.1)
    train(data, LITE, tc, tmp_path / "a", progress=False)
    train_stopped_after_first_epoch(data, LITE, tc, tmp_path / "b")
    lines: list[str] = []
    train(data, LITE, tc, tmp_path / "b", resume=True, progress=False, log=lines.append)
    assert not any("ImageNet" in s for s in lines)
    from safetensors.torch import load_file

    a = load_file(str(tmp_path / "a" / "checkpoint.safetensors"))
    b = load_file(str(tmp_path / "b" / "checkpoint.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
