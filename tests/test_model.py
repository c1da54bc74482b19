from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import torch

from glaredet.decision import DecisionConfig
from glaredet.errors import ModelFileError, UnknownNameError
from glaredet.model import ModelConfig, build_model
from glaredet.modelio import load_network, read_model_files, save_model
from glaredet.representations import NAMES

# every non-empty subset of the four representations, in canonical order
ALL_COMBOS = [c for r in range(1, 5) for c in itertools.combinations(NAMES, r)]


def test_fifteen_combos():
    assert len(ALL_COMBOS) == 15 and len(set(ALL_COMBOS)) == 15


@pytest.mark.parametrize("combo", ALL_COMBOS, ids=["+".join(c) for c in ALL_COMBOS])
def test_every_subset_forward(combo):
    cfg = ModelConfig(representations=combo, width=4, depth=3, input_size=32)
    net = build_model(cfg).eval()
    x = torch.rand(2, sum(cfg.in_channels), 21, 35)
    with torch.no_grad():
        y = net(x)
    assert y.shape == (2, 1, 21, 35)
    assert len(net.encoders) == len(combo)


@pytest.mark.parametrize("hw", [(1, 1), (1, 7), (17, 3), (16, 16), (33, 65)])
def test_any_size(hw):
    cfg = ModelConfig(representations=("rgb",), width=2, depth=4, input_size=16)
    net = build_model(cfg).eval()
    with torch.no_grad():
        assert net(torch.rand(1, 3, *hw)).shape == (1, 1, *hw)


def test_paper_sized_unet_parameter_count():
    # width 64, depth 4, one RGB branch: the paper-sized U-Net (about 31 M parameters)
    n = sum(p.numel() for p in build_model(ModelConfig(("rgb",), width=64)).parameters())
    assert 30e6 < n < 32e6


def test_config_validation():
    with pytest.raises(UnknownNameError):
        ModelConfig(representations=("rgb", "depth"))
    with pytest.raises(ValueError):
        ModelConfig(depth=0)
    with pytest.raises(ValueError, match="unknown model config keys"):
        ModelConfig.from_dict({"width": 4, "colour": 1})
    cfg = ModelConfig(representations=("photometric", "rgb"))
    assert cfg.representations == ("rgb", "photometric")
    assert ModelConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def _saved(tmp_path, **kw):
    cfg = ModelConfig(representations=("rgb", "contrast"), width=4, depth=2, input_size=32, **kw)
    torch.manual_seed(0)
    net = build_model(cfg)
    save_model(tmp_path / "m", net, DecisionConfig(p_min=0.4), {"note": "test"})
    return net, tmp_path / "m"


def test_save_load_round_trip(tmp_path):
    net, d = _saved(tmp_path)
    assert sorted(p.name for p in d.iterdir()) == ["config.json", "model.safetensors"]
    files = read_model_files(d)
    assert files.decision.p_min == 0.4 and files.training["note"] == "test"
    loaded = load_network(files)
    x = torch.rand(1, 4, 20, 24)
    net.eval()
    with torch.no_grad():
        np.testing.assert_allclose(net(x).numpy(), loaded(x).numpy(), atol=1e-6)
    assert b"pickle" not in (d / "model.safetensors").read_bytes()[:200]


def test_truncated_weights(tmp_path):
    _, d = _saved(tmp_path)
    data = (d / "model.safetensors").read_bytes()
    (d / "model.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match=r"model\.safetensors.*corrupt or truncated"):
        load_network(read_model_files(d))


def test_mismatched_weights(tmp_path):
    _, d = _saved(tmp_path)
    cfg = json.loads((d / "config.json").read_text())
    cfg["model"]["width"] = 8
    (d / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ModelFileError, match="shape"):
        load_network(read_model_files(d))
    cfg["model"]["representations"] = ["rgb"]
    (d / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ModelFileError, match="do not match"):
        load_network(read_model_files(d))


@pytest.mark.parametrize(
    "damage, words",
    [
        (lambda d: (d / "config.json").write_text("{nope"), "not valid JSON"),
        (lambda d: (d / "config.json").write_text('{"a": 1}'), "not a glaredet model"),
        (lambda d: (d / "config.json").unlink(), "missing"),
        (lambda d: (d / "model.safetensors").unlink(), "missing"),
        (
            lambda d: (d / "config.json").write_text(
                '{"format": "glaredet-model", "model": {"width": -1}}'
            ),
            "invalid model config",
        ),
    ],
    ids=["bad-json", "not-ours", "no-config", "no-weights", "bad-values"],
)
def test_bad_model_dirs(tmp_path, damage, words):
    _, d = _saved(tmp_path)
    damage(d)
    with pytest.raises(ModelFileError, match=words):
        read_model_files(d)


def test_missing_model_dir(tmp_path):
    with pytest.raises(ModelFileError, match="no such model directory"):
        read_model_files(tmp_path / "none")
    (tmp_path / "file.bin").write_bytes(b"x")
    with pytest.raises(ModelFileError, match="expected a model directory"):
        read_model_files(tmp_path / "file.bin")


def test_context_config_round_trip_and_old_configs_unchanged():
    plain = ModelConfig(("rgb",), width=4, depth=2, input_size=32)
    assert "context" not in plain.to_dict()  # the configs stored before the field existed
    ctx = ModelConfig(("rgb",), width=4, depth=2, input_size=32, context=True)
    assert ctx.to_dict()["context"] is True
    assert ModelConfig.from_dict(json.loads(json.dumps(ctx.to_dict()))) == ctx


def test_fresh_context_network_starts_as_the_plain_one():
    kw = {"representations": ("rgb", "photometric"), "width": 4, "depth": 3, "input_size": 32}
    torch.manual_seed(0)
    plain = build_model(ModelConfig(**kw)).eval()
    ctx = build_model(ModelConfig(**kw, context=True)).eval()
    missing, unexpected = ctx.load_state_dict(plain.state_dict(), strict=False)
    assert unexpected == [] and all(k.startswith("context.") for k in missing) and missing
    x = torch.rand(1, 6, 40, 56)
    with torch.no_grad():
        np.testing.assert_allclose(ctx(x).numpy(), plain(x).numpy(), atol=1e-6)


def test_context_reaches_beyond_the_receptive_field():
    # a 2-level, width-2 network sees about 20 px around a pixel; with the context path a
    # change at the far end of a 400-px-wide image moves the logits at the near end
    out = {}
    for context in (False, True):
        torch.manual_seed(0)
        net = build_model(ModelConfig(("rgb",), width=2, depth=2, input_size=16, context=context))
        if context:
            # as after training (fresh, the path adds zero)
            torch.nn.init.normal_(net.context.expand.weight, std=1.0)
            torch.nn.init.constant_(net.context.reduce.bias, 1.0)
        net.eval()
        x = torch.rand(1, 3, 16, 400)
        y = x.clone()
        y[..., 300:] = 50.0  # far from the first 40 columns, and large
        with torch.no_grad():
            out[context] = (net(x) - net(y))[..., :40].abs().max().item()
    assert out[False] == 0.0
    assert out[True] > 1e-6  # exactly 0 without a path from the far end


@pytest.mark.parametrize("encoder", ["unet", "lite0"])
def test_a_decoder_of_stride_2_has_no_full_resolution_layer(encoder):
    """``decoder_stride`` 2: one merge fewer, the lite0 encoder without its stride-1 block,
    the output still at the input's size, and bilinear between the stride-2 logits: the
    logits at (2i + 0.5, 2j + 0.5) are the stride-2 head's at (i, j) (align_corners False)."""
    kw = {"representations": ("rgb",), "width": 4, "depth": 4, "input_size": 64}
    full = build_model(ModelConfig(**kw, encoder=encoder))
    half = build_model(ModelConfig(**kw, encoder=encoder, decoder_stride=2)).eval()
    assert len(half.merges) == len(full.merges) - 1 == 3
    if encoder == "lite0":
        assert half.encoders[0].full is None and full.encoders[0].full is not None
    for hw in [(1, 1), (17, 3), (33, 65)]:
        with torch.no_grad():
            assert half(torch.rand(1, 3, *hw)).shape == (1, 1, *hw)
    x = torch.rand(1, 3, 32, 48)
    with torch.no_grad():
        y = half.core(x)
        half.last = 0  # the same layers, without the upsampling
        small = half.core(x)
    assert small.shape == (1, 1, 16, 24)
    # bilinear, align_corners False: output row 2i + 1 sits a quarter of the way from
    # stride-2 row i to row i + 1 (and so for columns)
    s = small[0, 0].numpy()
    w = np.array([0.75, 0.25])
    for i, j in [(0, 0), (5, 7), (14, 22)]:
        want = w @ s[i : i + 2, j : j + 2] @ w
        assert abs(y[0, 0, 2 * i + 1, 2 * j + 1].item() - want) < 1e-5


def test_decoder_stride_config_round_trip_and_old_configs_unchanged():
    plain = ModelConfig(("rgb",), width=4, depth=2, input_size=32)
    assert "decoder_stride" not in plain.to_dict()
    half = ModelConfig(("rgb",), width=4, depth=2, input_size=32, decoder_stride=2)
    assert half.to_dict()["decoder_stride"] == 2
    assert ModelConfig.from_dict(json.loads(json.dumps(half.to_dict()))) == half
    with pytest.raises(ValueError, match="decoder_stride must be"):
        ModelConfig(("rgb",), width=4, depth=2, input_size=32, decoder_stride=4)
