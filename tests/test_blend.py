"""Weight-space ensembling (``TrainConfig.blend``): the blend's arithmetic on hand-made
tensors, and a fine-tuning that saves its blend with the model it started from."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

from glaredet.errors import GlareDetError
from glaredet.training import RECIPES, TrainConfig, train
from glaredet.training.blend import blend_weights
from tests.helpers import make_synthetic_dataset


def test_the_blend_is_the_weighted_mean_of_floats_and_keeps_the_tuned_counters():
    start = {"w": torch.tensor([0.0, 2.0]), "n": torch.tensor(3)}
    tuned = {"w": torch.tensor([4.0, -2.0]), "n": torch.tensor(7)}
    quarter = blend_weights(start, tuned, 0.25)
    assert torch.equal(quarter["w"], torch.tensor([1.0, 1.0]))  # 0.75 * s + 0.25 * t
    assert quarter["n"].item() == 7 and quarter["n"].dtype == torch.int64
    assert torch.equal(blend_weights(start, tuned, 0.0)["w"], start["w"])
    assert torch.equal(blend_weights(start, tuned, 1.0)["w"], tuned["w"])
    with pytest.raises(GlareDetError, match="not of one network"):
        blend_weights({"w": start["w"]}, tuned, 0.5)
    with pytest.raises(GlareDetError, match="differ in w"):
        blend_weights({**start, "w": torch.zeros(3)}, tuned, 0.5)
    with pytest.raises(ValueError, match="blend must be in"):
        TrainConfig(blend=0.0)


def test_a_fine_tuning_saves_its_blend_once_and_resumes_a_tuned_run_under_a_blend(tmp_path):
    data = make_synthetic_dataset(tmp_path / "data", n=6)
    model, tc = RECIPES["tiny"]
    tc = replace(tc, epochs=1, threads=1)
    start = tmp_path / "start"
    train(data, model, tc, start, progress=False)
    tuned, blended = tmp_path / "tuned", tmp_path / "blended"
    train(data, model, replace(tc, seed=5), tuned, progress=False, init=start)
    half = replace(tc, seed=5, blend=0.5)
    res = train(data, model, half, blended, progress=False, init=start)
    a, t, b = (load_file(str(d / "model.safetensors")) for d in (start, tuned, blended))
    floats = [k for k in b if b[k].dtype.kind == "f"]
    assert floats and all(np.allclose(b[k], 0.5 * a[k] + 0.5 * t[k], atol=1e-6) for k in floats)
    assert any(not np.allclose(a[k], t[k]) for k in floats)  # the fine-tuning moved them
    info = json.loads((blended / "config.json").read_text())["training"]
    assert info["blend"]["share"] == 0.5 and info["blend"]["init"] == str(start)
    assert info["recipe"]["blend"] == 0.5 and res.best_val_f1 == pytest.approx(info["val_f1"])
    before = (blended / "model.safetensors").read_bytes()
    train(data, model, half, blended, resume=True, progress=False, init=start)
    assert (blended / "model.safetensors").read_bytes() == before  # blended once, not twice
    # the tuned run's finished checkpoint resumes under the blend: the same model
    shutil.copytree(tuned, tmp_path / "later")
    train(data, model, half, tmp_path / "later", resume=True, progress=False, init=start)
    later = load_file(str(tmp_path / "later" / "model.safetensors"))
    assert all(np.array_equal(later[k], b[k]) for k in b)
    with pytest.raises(GlareDetError, match="give that model"):
        train(data, model, half, tmp_path / "none", progress=False)
    assert not (tmp_path / "none").exists()  # refused before the first epoch


def test_train_blend_fine_tunes_a_shipped_model_and_keeps_a_share_of_it(tmp_path, capsys):
    from glaredet.cli import main
    from glaredet.detector import pretrained_dir
    from tests.helpers import mixed_sources

    manifest = mixed_sources(tmp_path / "src")
    out = tmp_path / "mine"
    args = ["train", "--data", str(manifest), "--epochs", "1", "--threads", "1"]
    assert main([*args, "--init", "fast", "--blend", "0.25", "--out", str(out)]) == 0
    info = json.loads((out / "config.json").read_text())["training"]
    assert info["blend"]["share"] == 0.25 and info["init"].endswith("fast")
    start = load_file(str(pretrained_dir("fast") / "model.safetensors"))
    mine = load_file(str(out / "model.safetensors"))
    k = next(k for k in start if start[k].dtype.kind == "f" and not np.allclose(start[k], mine[k]))
    assert np.abs(mine[k] - start[k]).max() < 0.05  # a quarter of one short epoch's move
    capsys.readouterr()
    assert main([*args, "--blend", "0.5", "--out", str(tmp_path / "a")]) != 0
    assert "it needs --init" in capsys.readouterr().err
    assert main([*args, "--init", "fast", "--blend", "0", "--out", str(tmp_path / "b")]) != 0
    assert "blend must be in (0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
