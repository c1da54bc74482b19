"""Ensembles: the config, the network (mean of the members' probabilities), the model
directory, ONNX and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from glaredet import GlareDetector
from glaredet.cli import main
from glaredet.decision import DecisionConfig
from glaredet.ensemble import build_ensemble
from glaredet.model import EnsembleNet, ModelConfig, build_model
from glaredet.modelio import read_model_files, save_model
from glaredet.representations import compute


def _member(tmp_path, name, reps, p_min, val_ids, depth=3, seed=0):
    torch.manual_seed(seed)
    cfg = ModelConfig(representations=reps, width=4, depth=depth, input_size=32)
    net = build_model(cfg).eval()
    training = {"recipe_name": "tiny", "val_ids": val_ids, "epoch": 1}
    return save_model(tmp_path / name, net, DecisionConfig(p_min=p_min), training)


@pytest.fixture
def members(tmp_path):
    return [
        _member(tmp_path, "a", ("rgb",), 0.3, ["try_001", "try_002"], seed=1),
        _member(tmp_path, "b", ("photometric", "hsv"), 0.6, ["try_002", "try_003"], seed=2),
        _member(tmp_path, "c", ("contrast",), 0.5, ["try_002"], seed=3),
    ]


def test_config_of_an_ensemble():
    a = ModelConfig(("rgb", "photometric"), depth=3, input_size=64)
    b = ModelConfig(("hsv",), depth=3, input_size=64, width=8)
    e = ModelConfig.ensemble([a, b])
    assert e.representations == ("rgb", "hsv", "photometric") and e.depth == 3
    assert ModelConfig.from_dict(json.loads(json.dumps(e.to_dict()))) == e
    assert "members" not in a.to_dict()  # one network's config is as it always was
    with pytest.raises(ValueError, match="share input_size"):
        ModelConfig.ensemble([a, ModelConfig(("hsv",), depth=3, input_size=32)])
    with pytest.raises(ValueError, match="window and depth"):
        ModelConfig.ensemble([a, ModelConfig(("hsv",), depth=4, input_size=64)])
    with pytest.raises(ValueError, match="itself be an ensemble"):
        ModelConfig.ensemble([e, a])
    with pytest.raises(ValueError, match="at least one"):
        ModelConfig.ensemble([])
    with pytest.raises(ValueError, match="representations must be"):
        ModelConfig(("rgb",), depth=3, input_size=64, members=(a, b))
    with pytest.raises(ValueError, match="members must be a list"):
        ModelConfig.from_dict({**e.to_dict(), "members": "a"})


def test_network_is_the_mean_of_its_members(members):
    nets = [build_model(read_model_files(m).model) for m in members]
    e = EnsembleNet(ModelConfig.ensemble([n.config for n in nets])).eval()
    for dst, src in zip(e.members, nets, strict=True):
        dst.load_state_dict(src.state_dict())
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (21, 37, 3), np.uint8)
    with torch.no_grad():
        x = torch.from_numpy(compute(image, e.config.representations, channels_first=True))
        got = torch.sigmoid(e(x[None]))[0, 0].numpy()
        want = np.mean(
            [
                torch.sigmoid(
                    n.eval()(
                        torch.from_numpy(
                            compute(image, n.config.representations, channels_first=True)
                        )[None]
                    )
                )[0, 0].numpy()
                for n in nets
            ],
            axis=0,
        )
    assert got.shape == (21, 37)
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert not any("channels" in k for k in e.state_dict())  # routing is not a weight


@pytest.mark.slow
def test_build_ensemble_directory_loads_and_runs_on_both_backends(members, tmp_path):
    out = build_ensemble(members, tmp_path / "ens")
    files = read_model_files(out)
    assert len(files.model.members) == 3 and files.decision.p_min == pytest.approx(0.47)
    assert files.training["val_ids"] == ["try_002"]  # held out by every member
    assert [m["recipe_name"] for m in files.training["ensemble_of"]] == ["tiny"] * 3
    image = np.random.default_rng(1).integers(0, 256, (40, 50, 3), np.uint8)
    t = GlareDetector.load(out, backend="torch")
    alone = [GlareDetector.load(m, backend="torch").probability(image) for m in members]
    np.testing.assert_allclose(t.probability(image), np.mean(alone, axis=0), atol=1e-5)
    o = GlareDetector.load(out, backend="onnxruntime")  # exported on first use
    np.testing.assert_allclose(o.probability(image), t.probability(image), atol=1e-4)
    assert o.detect(image).mask.shape == (40, 50)


def test_cli_ensemble(members, tmp_path, capsys):
    out = tmp_path / "e"
    assert main(["ensemble", *map(str, members), "--out", str(out)]) == 0
    assert "ensemble of 3 models" in capsys.readouterr().out
    assert main(["ensemble", str(members[0]), "--out", str(out)]) == 2  # exists
    assert "--force" in capsys.readouterr().err
    other = tmp_path / "other"
    torch.manual_seed(0)
    cfg = ModelConfig(("rgb",), width=4, depth=3, input_size=48)
    save_model(other, build_model(cfg), DecisionConfig())
    bad = tmp_path / "bad"
    assert main(["ensemble", str(members[0]), str(other), "--out", str(bad)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "share input_size" in err and not bad.exists()
    assert main(["ensemble", str(tmp_path / "nope"), "--out", str(bad)]) == 1
    assert "no such model directory" in capsys.readouterr().err and not bad.exists()
