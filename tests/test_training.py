from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

from glaredet.dataset import find_samples
from glaredet.errors import DatasetError, GlareDetError, UnknownNameError
from glaredet.training import (
    RECIPE_DIR,
    RECIPES,
    TrainConfig,
    held_out_ids,
    lr_at,
    prepare,
    read_recipe,
    recipe,
    train,
    tune_decision,
    write_recipe,
)
from tests.helpers import make_synthetic_dataset, train_stopped_after_first_epoch


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("data"), n=6)


def _tiny(epochs: int):
    model, tc = RECIPES["tiny"]
    return model, replace(tc, epochs=epochs, threads=1)


def _weights(d):
    return load_file(str(d / "checkpoint.safetensors"))


def test_tiny_run_writes_model_and_checkpoint(tiny_data, tmp_path):
    model, tc = _tiny(2)
    res = train(tiny_data, model, tc, tmp_path / "m", progress=False)
    names = sorted(p.name for p in (tmp_path / "m").iterdir())
    assert names == ["checkpoint.safetensors", "config.json", "model.safetensors"]
    assert len(res.history) == 2 and 1 <= res.best_epoch <= 2
    with pytest.raises(GlareDetError, match="exists; pass resume"):
        train(tiny_data, model, tc, tmp_path / "m", progress=False)


def test_resume_gives_the_same_weights(tiny_data, tmp_path):
    """2 epochs in one go == 1 epoch, interrupted, then resumed for the second."""
    model, tc2 = _tiny(2)
    train(tiny_data, model, tc2, tmp_path / "a", progress=False)

    def stop_after_first_epoch(msg: str) -> None:
        if '"epoch": 1' in msg:
            raise KeyboardInterrupt  # as a Ctrl-C right after the checkpoint of epoch 1

    with pytest.raises(KeyboardInterrupt):
        train(tiny_data, model, tc2, tmp_path / "b", progress=False, log=stop_after_first_epoch)
    one = _weights(tmp_path / "b")
    res = train(tiny_data, model, tc2, tmp_path / "b", resume=True, progress=False)
    assert [h["epoch"] for h in res.history] == [1, 2]
    a, b = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not all(np.array_equal(a[k], one[k]) for k in a)  # epoch 2 did change them


def _run_cli(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "glaredet.cli", *args], **kw)


@pytest.mark.slow
def test_kill_9_then_resume_matches_uninterrupted(tiny_data, tmp_path):
    args = [
        "train",
        "--data",
        str(tiny_data),
        "--recipe",
        "tiny",
        "--epochs",
        "16",
        "--threads",
        "1",
    ]
    full = _run_cli([*args, "--out", str(tmp_path / "full")], stderr=subprocess.DEVNULL)
    proc = _run_cli([*args, "--out", str(tmp_path / "cut")], stderr=subprocess.DEVNULL)
    ckpt = tmp_path / "cut" / "checkpoint.safetensors"
    deadline = time.time() + 120
    while not ckpt.exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert full.wait(timeout=300) == 0
    # no temporary file is taken for the checkpoint; resume finishes the run
    r = _run_cli([*args, "--out", str(tmp_path / "cut"), "--resume"], stderr=subprocess.DEVNULL)
    assert r.wait(timeout=300) == 0
    a, b = _weights(tmp_path / "full"), _weights(tmp_path / "cut")
    assert a.keys() == b.keys()
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_resume_with_another_recipe_is_refused(tiny_data, tmp_path):
    model, tc = _tiny(1)
    train(tiny_data, model, tc, tmp_path / "m", progress=False)
    with pytest.raises(GlareDetError, match="another recipe"):
        train(tiny_data, model, replace(tc, lr=0.5), tmp_path / "m", resume=True, progress=False)


def test_recipes_and_config():
    with pytest.raises(UnknownNameError):
        recipe("nope")
    m, _ = recipe("fast", "hsv,contrast")
    assert m.representations == ("hsv", "contrast")
    with pytest.raises(UnknownNameError):
        TrainConfig(loss="focal")
    tc = TrainConfig(epochs=10)
    lrs = [lr_at(s, 100, tc) for s in range(100)]
    assert max(lrs) == pytest.approx(tc.lr) and lrs[-1] < 0.1 * tc.lr


def test_shipped_recipes_are_the_four_files():
    """default, fast, paper and tiny ship as JSON files, each loading to valid configs."""
    assert set(RECIPES) == {"default", "fast", "paper", "tiny"}
    for name in RECIPES:
        got_name, (m, t) = read_recipe(RECIPE_DIR / f"{name}.json")
        assert got_name == name and (m, t) == RECIPES[name]


def test_a_recipe_file_round_trips_and_trains_by_path(tmp_path):
    """A user's recipe: written, read back equal, and taken by path by recipe()."""
    m, t = RECIPES["tiny"]
    path = write_recipe(tmp_path / "mine.json", "mine", m, replace(t, seed=3), about="seed 3")
    assert recipe(path) == (m, replace(t, seed=3))
    assert recipe(str(path), ["hsv"])[0].representations == ("hsv",)
    assert read_recipe(path)[0] == "mine"


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("{not json", "not a readable recipe"),
        ('{"model": {}}', "not a recipe"),
        ('{"format": "glaredet-recipe"}', 'needs a "model"'),
        ('{"format": "glaredet-recipe", "model": {}, "train": {"epoch": 3}}', "unknown training"),
        ('{"format": "glaredet-recipe", "model": {}, "train": {"epochs": 0}}', "bad recipe"),
        ('{"format": "glaredet-recipe", "model": {"width": 0}}', "bad recipe"),
    ],
)
def test_a_bad_recipe_file_says_what_is_wrong(tmp_path, text, why):
    from glaredet.training.recipes import RecipeError

    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(RecipeError, match=why):
        recipe(path)
    with pytest.raises(RecipeError, match="no such recipe file"):
        recipe(tmp_path / "absent.json")


def test_tune_decision_picks_best_floor():
    truth = np.zeros((20, 20), bool)
    truth[5:10, 5:10] = True
    prob = np.where(truth, 0.65, 0.0).astype(np.float32)
    prob[15:, 15:] = 0.45  # a false alarm the floor should remove
    d, table = tune_decision([prob], [truth])
    assert d.p_min >= 0.5 and table[str(d.p_min)] == pytest.approx(1.0)


def test_hard_negative_windows_are_the_washed_out_ones():
    from glaredet.training import Prepared
    from glaredet.training.augment import negative_crop as _negative_crop

    img = np.zeros((100, 100, 3), np.uint8)
    img[:30, 60:] = 255  # a white patch (clipped sky), not labelled glare
    mask = np.zeros((100, 100), bool)
    mask[80:, :20] = True
    s = Prepared("x", img, mask)
    rng = np.random.default_rng(0)

    def white(hard: bool) -> float:
        crops = [_negative_crop(s, 48, rng, hard) for _ in range(100)]
        assert all(c is not None and not c[1].any() for c in crops)  # never holds glare
        return float(np.mean([(c[0].min(axis=2) >= 235).mean() for c in crops if c]))

    assert white(True) > 2 * white(False)
    with pytest.raises(ValueError):
        TrainConfig(hard_negatives=1.5)


def test_recipe_identity_ignores_threads_and_neutral_new_fields(tiny_data, tmp_path):
    from glaredet.training import recipe_identity

    new_fields = (
        "hard_negatives",
        "overexpose",
        "lookalikes",
        "ema",
        "channels_last",
        "thin_weight",
        "drop_red_masks",
        "distill_weight",
        "teachers",
        "paste_glare",
        "edge_weight",
        "scale_min",
        "scale_max",
        "color_jitter",
        "train_share",
        "veiling",
    )
    old = {k: v for k, v in TrainConfig(threads=2).to_dict().items() if k not in new_fields}
    assert recipe_identity(old) == TrainConfig().identity()  # stored before the field existed
    assert TrainConfig(hard_negatives=0.5).identity() != TrainConfig().identity()
    assert TrainConfig(overexpose=0.3).identity() != TrainConfig().identity()
    assert TrainConfig(ema=0.99).identity() != TrainConfig().identity()
    assert TrainConfig(channels_last=True).identity() != TrainConfig().identity()
    assert TrainConfig(thin_weight=4.0).identity() != TrainConfig().identity()
    assert TrainConfig(edge_weight=4.0).identity() != TrainConfig().identity()
    assert TrainConfig(drop_red_masks=True).identity() != TrainConfig().identity()
    assert TrainConfig(scale_max=2.0).identity() != TrainConfig().identity()
    assert TrainConfig(color_jitter=2.0).identity() != TrainConfig().identity()
    assert TrainConfig(train_share=0.5).identity() != TrainConfig().identity()
    assert TrainConfig(veiling=0.3).identity() != TrainConfig().identity()
    distilled = TrainConfig(distill_weight=1.0, teachers="a+b")
    assert distilled.identity() != TrainConfig().identity()
    assert distilled.teacher_recipes == ["a", "b"] and TrainConfig().teacher_recipes == []
    model, tc = _tiny(1)
    tc = replace(tc, hard_negatives=0.5, negative_crops=0.5)
    train(tiny_data, model, tc, tmp_path / "m", progress=False)
    with pytest.raises(GlareDetError, match="another recipe"):
        train(
            tiny_data,
            model,
            replace(tc, hard_negatives=0.0),
            tmp_path / "m",
            resume=True,
            progress=False,
        )
    train(tiny_data, model, replace(tc, threads=2), tmp_path / "m", resume=True, progress=False)


def test_overexposed_clips_whites_and_keeps_darks_in_order():
    from glaredet.synthetic import overexposed

    img = np.array([[[0, 100, 200], [230, 240, 250]]], np.uint8)
    out = overexposed(img, 1.2)
    assert out.dtype == np.uint8 and out.shape == img.shape
    assert out.tolist() == [[[0, 120, 240], [255, 255, 255]]]
    assert np.array_equal(overexposed(img, 1.0), img)


def test_veiling_glare_washes_out_toward_the_sun_and_lowers_contrast():
    from glaredet.synthetic import VEIL_WASH, example_scene, veiling_glare

    img = example_scene(160, 120, seed=4)[0]
    for seed in range(8):
        out, mask = veiling_glare(img, np.random.default_rng(seed))
        again, mask2 = veiling_glare(img, np.random.default_rng(seed))
        assert out.dtype == np.uint8 and out.shape == img.shape and mask.shape == (120, 160)
        assert np.array_equal(out, again) and np.array_equal(mask, mask2)  # seeded
        assert mask.any() and not mask.all()  # a halo, not the whole frame
        luma = out.astype(float).mean(axis=2)
        assert luma[mask].mean() > luma[~mask].mean() + 20  # the side toward the sun is bright
        assert out.astype(float).std() < img.astype(float).std()  # contrast drops
        assert (out.astype(int) >= img.astype(int) - 1).mean() > 0.95  # light is only added
    weak, none = veiling_glare(img, np.random.default_rng(0), strength=VEIL_WASH - 0.1)
    assert not none.any() and weak.mean() > img.mean()  # haze everywhere, nothing washed out
    tiny, tiny_mask = veiling_glare(np.zeros((1, 1, 3), np.uint8), np.random.default_rng(0))
    assert tiny.shape == (1, 1, 3) and tiny_mask.shape == (1, 1)


def test_overexpose_draws_only_when_enabled(tiny_data, tmp_path):
    """overexpose=0 leaves the random draws, so older recipes' weights, unchanged; > 0
    changes the batches."""
    from glaredet.training.augment import augmenter as _augmenter
    from glaredet.training.augment import make_batch as _batch

    model, tc = _tiny(1)
    items = prepare(find_samples(tiny_data), model.input_size, progress=False)

    def batch(train):
        aug = _augmenter(train)
        return _batch(items, model, train, aug, np.random.default_rng(0))

    a, b = batch(tc), batch(replace(tc, overexpose=0.0))
    assert np.array_equal(a[0], b[0])
    c = batch(replace(tc, overexpose=1.0))
    assert np.array_equal(a[1], c[1])  # masks unchanged: clipping is not glare
    assert c[0][:, :3].mean() > a[0][:, :3].mean()  # brighter RGB


def test_zoom_range_sets_how_large_the_glare_is_in_the_crops():
    """The augmenter's zoom range reaches the crops: glare drawn at 2x covers more than
    three times the share of a crop that it covers at 0.5x (about five times here: the
    zoom is drawn for seven crops in ten); the default range stays 0.7-1.4."""
    from glaredet.training.augment import augmenter as _augmenter

    img = np.full((128, 128, 3), 60, np.uint8)
    mask = np.zeros((128, 128), np.uint8)
    mask[56:72, 56:72] = 1  # 1.6% of the frame, in the middle
    img[mask > 0] = 255

    def share(scale):
        aug = _augmenter(TrainConfig(crop=96, scale_min=scale[0], scale_max=scale[1]))
        return float(np.mean([aug(image=img, mask=mask)["mask"].mean() for _ in range(40)]))

    small, large = share((0.5, 0.5)), share((2.0, 2.0))
    assert large > 3 * small > 0
    assert TrainConfig().scale_min == 0.7 and TrainConfig().scale_max == 1.4
    with pytest.raises(ValueError, match="scale_min <= scale_max"):
        TrainConfig(scale_min=1.5, scale_max=1.2)
    with pytest.raises(ValueError, match="scale_min"):
        TrainConfig(scale_min=0.0)


def test_color_jitter_sets_how_far_the_crops_brightness_moves():
    """color_jitter scales the photometric changes: at 1 they are the ranges the augmenter
    always had; a clipped white frame's mean level spreads more over the crops at 2 than at
    1, and at 0 only noise and compression touch it (it stays near 255)."""
    from glaredet.training import MAX_COLOR_JITTER
    from glaredet.training.augment import augmenter as _augmenter

    img = np.full((96, 96, 3), 255, np.uint8)
    mask = np.zeros((96, 96), np.uint8)

    def levels(jitter):
        aug = _augmenter(TrainConfig(crop=64, color_jitter=jitter))
        return np.array([aug(image=img, mask=mask)["image"].mean() for _ in range(60)])

    # at 1 the ranges (and so the draws) of the recipes trained before the field existed
    by_name = {type(t).__name__: t for t in _augmenter(TrainConfig()).transforms}
    jitter, gamma = by_name["ColorJitter"], by_name["RandomGamma"]
    assert jitter.brightness == pytest.approx((0.85, 1.15))
    assert jitter.contrast == pytest.approx((0.85, 1.15))
    assert jitter.saturation == pytest.approx((0.8, 1.2))
    assert jitter.hue == pytest.approx((-0.02, 0.02))
    assert gamma.gamma_limit == pytest.approx((85, 115))
    assert (jitter.p, gamma.p) == (0.6, 0.3)
    none, base, twice = levels(0.0), levels(1.0), levels(2.0)
    assert none.min() > 240
    assert twice.min() < base.min() - 15 and twice.std() > 1.5 * base.std()
    assert TrainConfig().color_jitter == 1.0
    with pytest.raises(ValueError, match="color_jitter"):
        TrainConfig(color_jitter=-0.5)
    with pytest.raises(ValueError, match="color_jitter"):
        TrainConfig(color_jitter=MAX_COLOR_JITTER + 1)


def test_lookalike_is_white_clipped_and_never_touches_the_glare():
    from glaredet.training import with_lookalike

    rng = np.random.default_rng(3)
    img = np.full((96, 128, 3), (90, 120, 200), np.uint8)
    mask = np.zeros((96, 128), bool)
    mask[30:60, 40:80] = True
    for _ in range(30):
        out = with_lookalike(img, mask, rng)
        assert out.shape == img.shape and out.dtype == np.uint8
        assert np.array_equal(out[mask], img[mask])  # glare (and 4 px around it) untouched
        assert (out.min(axis=2) >= 245).any()  # a clipped white shape was painted


def test_weight_average_follows_the_decay_rule():
    """avg = d * avg + (1 - d) * current for float tensors; integer buffers are copied."""
    import torch

    from glaredet.training import WeightAverage

    net = torch.nn.Sequential(torch.nn.Conv2d(1, 2, 1), torch.nn.BatchNorm2d(2))
    start = {k: v.clone() for k, v in net.state_dict().items()}
    avg = WeightAverage(net, 0.75)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(1.0)
        net[1].num_batches_tracked.fill_(5)
    avg.update(net)
    got = avg.network.state_dict()
    now = net.state_dict()
    for k, v in start.items():
        if v.is_floating_point():
            assert torch.allclose(got[k], 0.75 * v + 0.25 * now[k])
        else:
            assert int(got[k]) == 5
    assert not any(p.requires_grad for p in avg.network.parameters())
    with pytest.raises(ValueError, match="decay"):
        WeightAverage(net, 1.0)


def test_weight_average_is_saved_and_resumed(tiny_data, tmp_path):
    """With ``ema`` the saved model holds the averaged weights (not the raw ones), and an
    interrupted run resumes to the same raw and averaged weights as an uninterrupted one."""
    model, tc = _tiny(2)
    tc = replace(tc, ema=0.5, val_fraction=0.0)  # no validation: every epoch is saved
    train(tiny_data, model, tc, tmp_path / "a", progress=False)
    train_stopped_after_first_epoch(tiny_data, model, tc, tmp_path / "b")
    train(tiny_data, model, tc, tmp_path / "b", resume=True, progress=False)
    a, b = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert any(k.startswith("ema.") for k in a)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    saved = load_file(str(tmp_path / "a" / "model.safetensors"))
    ema = {k[4:]: v for k, v in a.items() if k.startswith("ema.")}
    raw = {k[6:]: v for k, v in a.items() if k.startswith("model.")}
    assert saved.keys() <= ema.keys()
    assert all(np.array_equal(saved[k], ema[k]) for k in saved)
    assert not all(np.array_equal(saved[k], raw[k]) for k in saved)


def test_ema_is_validated():
    with pytest.raises(ValueError, match="ema"):
        TrainConfig(ema=1.0)


def test_thin_weight_is_validated_and_round_trips():
    with pytest.raises(ValueError, match="thin_weight"):
        TrainConfig(thin_weight=-1.0)
    t = TrainConfig(thin_weight=4.0)
    assert TrainConfig.from_dict(t.to_dict()) == t


def test_edge_weight_is_validated_and_round_trips():
    with pytest.raises(ValueError, match="edge_weight"):
        TrainConfig(edge_weight=-0.5)
    t = TrainConfig(edge_weight=4.0)
    assert TrainConfig.from_dict(t.to_dict()) == t


def test_channels_last_trains_the_same_network_to_rounding(tiny_data, tmp_path):
    """Channels-last is a memory layout: after an epoch the two runs' weights differ on
    average far less than the epoch moved them (Adam's first steps are about lr * sign of
    the gradient, so the few weights whose gradient is near zero may step either way);
    not bit for bit, hence a recipe field."""
    import torch

    from glaredet.model import build_model

    model, tc = _tiny(1)
    torch.manual_seed(tc.seed)
    init = {f"model.{k}": v.numpy() for k, v in build_model(model).state_dict().items()}
    train(tiny_data, model, tc, tmp_path / "a", progress=False)
    train(tiny_data, model, replace(tc, channels_last=True), tmp_path / "b", progress=False)
    a, b = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert a.keys() == b.keys()
    keys = [k for k in init if k.endswith("weight")]
    moved = float(np.mean(np.concatenate([np.abs(a[k] - init[k]).ravel() for k in keys])))
    apart = float(np.mean(np.concatenate([np.abs(a[k] - b[k]).ravel() for k in keys])))
    assert moved > 1e-4
    assert apart < 0.1 * moved, (apart, moved)


def test_tiny_run_with_the_lovasz_loss(tiny_data, tmp_path):
    model, tc = _tiny(1)
    res = train(tiny_data, model, replace(tc, loss="wce+lovasz"), tmp_path / "m", progress=False)
    assert len(res.history) == 1 and np.isfinite(res.history[0]["loss"])


def test_a_second_model_holds_out_the_first_ones_validation_images(tiny_data, tmp_path):
    """``val_ids`` (``glaredet train --val-like``): another seed, the same held-out images,
    so an ensemble of the two keeps a common held-out set; a wrong id or a resume with
    other ids is refused."""
    model, tc = _tiny(1)
    train(tiny_data, model, tc, tmp_path / "a", progress=False)
    first = held_out_ids(tmp_path / "a")
    assert 1 <= len(first) < 6
    # seed 1 splits off other images; val_ids overrides the seeded split
    other = replace(tc, seed=1)
    own = train(tiny_data, model, other, tmp_path / "own", progress=False)
    assert held_out_ids(own.out_dir) != first
    train(tiny_data, model, other, tmp_path / "b", progress=False, val_ids=first)
    cfg = json.loads((tmp_path / "b" / "config.json").read_text())
    assert cfg["training"]["val_ids"] == first
    assert cfg["training"]["train_ids"] == 6 - len(first)
    assert cfg["training"]["recipe"]["seed"] == 1
    rest = [f"try_{i:03d}" for i in range(6) if f"try_{i:03d}" not in first]
    with pytest.raises(GlareDetError, match="held out other validation images"):
        train(
            tiny_data, model, other, tmp_path / "b", resume=True, progress=False, val_ids=rest[:1]
        )
    with pytest.raises(DatasetError, match="not among the training images: \\['try_999'\\]"):
        train(tiny_data, model, other, tmp_path / "c", progress=False, val_ids=["try_999"])
    with pytest.raises(DatasetError, match="nothing left to train on"):
        ids = [f"try_{i:03d}" for i in range(6)]
        train(tiny_data, model, other, tmp_path / "d", progress=False, val_ids=ids)


def test_train_cli_val_like(tiny_data, tmp_path, capsys):
    from glaredet.cli import main

    args = ["train", "--data", str(tiny_data), "--recipe", "tiny", "--epochs", "1"]
    assert main([*args, "--out", str(tmp_path / "a"), "--seed", "1"]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--val-like", str(tmp_path / "a")]) == 0
    assert held_out_ids(tmp_path / "b") == held_out_ids(tmp_path / "a")
    capsys.readouterr()
    (tmp_path / "empty").mkdir()
    assert main([*args, "--out", str(tmp_path / "c"), "--val-like", str(tmp_path / "empty")]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "empty" in err[0], err
    assert not (tmp_path / "c").exists()


def test_train_cli_without_recipe_trains_the_shipped_defaults(tiny_data, tmp_path, monkeypatch):
    """`glaredet train` without --recipe trains (and records) the shipped default's recipe."""
    import glaredet.training as training
    from glaredet.cli import main

    seen = {}

    def fake_train(data_dir, model, train_config, out_dir, **kw):
        seen.update(model=model, train=train_config, name=kw["extra"]["recipe_name"])
        return training.TrainResult(Path(out_dir), 1, 0.5, training.TRAIN_DECISION, [])

    monkeypatch.setattr(training, "train", fake_train)
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "m")]) == 0
    model, tcfg = recipe(training.SHIPPED_DEFAULT_RECIPE)
    assert seen == {"model": model, "train": tcfg, "name": "default"}


def test_drop_red_masks_leaves_red_masks_out_of_training_and_validation(tmp_path):
    from PIL import Image

    from glaredet.io import write_image
    from glaredet.modelio import read_model_files

    root = make_synthetic_dataset(tmp_path / "data", n=6)
    red = ("try_001", "try_004")
    for i in red:  # the same glare, drawn in pure red as a third of the release's masks
        path = root / "RGB" / i / "masks" / f"{i}_GT.jpg"
        m = np.asarray(Image.open(path).convert("L"))
        rgb = np.zeros((*m.shape, 3), np.uint8)
        rgb[..., 0] = m
        write_image(path, rgb)
    shares = {p.id: p.white_share for p in prepare(find_samples(root), 48, progress=False)}
    assert [i for i, v in sorted(shares.items()) if v < 0.05] == list(red)
    model, tc = _tiny(1)
    said: list[str] = []
    dropping = replace(tc, drop_red_masks=True)
    res = train(root, model, dropping, tmp_path / "m", progress=False, log=said.append)
    info = read_model_files(res.out_dir).training
    assert info["train_ids"] + len(info["val_ids"]) == 4
    assert not set(info["val_ids"]) & set(red)
    assert any("left out 2 images with red masks: try_001, try_004" in s for s in said)
    # given held-out ids lose their red ones too; without the option every image trains
    res = train(
        root, model, dropping, tmp_path / "v", progress=False, val_ids=["try_000", "try_001"]
    )
    assert read_model_files(res.out_dir).training["val_ids"] == ["try_000"]
    res = train(root, model, tc, tmp_path / "all", progress=False)
    info = read_model_files(res.out_dir).training
    assert info["train_ids"] + len(info["val_ids"]) == 6


def test_share_of_ids_is_seeded_nested_and_keeps_two():
    from glaredet.training import share_of_ids

    ids = [f"try_{i:03d}" for i in range(175, 0, -1)]
    half = share_of_ids(ids, 0.5, seed=1)
    quarter = share_of_ids(ids, 0.25, seed=1)
    assert len(half) == 88 and len(quarter) == 44  # round(87.5) is 88: banker's rounding
    assert set(quarter) <= set(half) <= set(ids) and half == sorted(half)
    assert share_of_ids(list(reversed(ids)), 0.5, seed=1) == half  # the order given is moot
    assert share_of_ids(ids, 0.5, seed=2) != half
    assert share_of_ids(ids, 1.0, seed=1) == sorted(ids)
    assert len(share_of_ids(ids[:3], 0.01, seed=1)) == 2
    for bad in (0.0, -0.5, 1.5):
        with pytest.raises(ValueError, match="train_share"):
            TrainConfig(train_share=bad)


def test_train_share_trains_and_validates_on_the_subset_only(tmp_path):
    from glaredet.modelio import read_model_files
    from glaredet.training import share_of_ids

    root = make_synthetic_dataset(tmp_path / "data", n=8)
    model, tc = _tiny(1)
    said: list[str] = []
    halved = replace(tc, train_share=0.5)
    res = train(root, model, halved, tmp_path / "m", progress=False, log=said.append)
    info = read_model_files(res.out_dir).training
    kept = share_of_ids([f"try_{i:03d}" for i in range(8)], 0.5, tc.seed)
    assert info["train_ids"] + len(info["val_ids"]) == 4
    assert set(info["val_ids"]) <= set(kept)
    assert any("train_share 0.5: 4 images take part, 4 left out" in s for s in said)
    # given held-out ids keep only those in the subset
    val = [kept[0], next(i for i in sorted(f"try_{i:03d}" for i in range(8)) if i not in kept)]
    res = train(root, model, halved, tmp_path / "v", progress=False, val_ids=val)
    assert read_model_files(res.out_dir).training["val_ids"] == [kept[0]]


def test_train_cli_options_set_the_recipe_fields(tiny_data, tmp_path, monkeypatch):
    import glaredet.training as training
    from glaredet.cli import main

    seen = {}

    def fake_train(data_dir, model, train_config, out_dir, **kw):
        seen["train"] = train_config
        return training.TrainResult(Path(out_dir), 1, 0.5, training.TRAIN_DECISION, [])

    monkeypatch.setattr(training, "train", fake_train)
    args = ["train", "--data", str(tiny_data), "--recipe", "tiny"]
    assert main([*args, "--out", str(tmp_path / "m"), "--drop-red-masks"]) == 0
    assert seen["train"] == replace(RECIPES["tiny"][1], drop_red_masks=True)
    assert main([*args, "--out", str(tmp_path / "n")]) == 0
    assert seen["train"] == RECIPES["tiny"][1]
    assert main([*args, "--out", str(tmp_path / "h"), "--train-share", "0.5"]) == 0
    assert seen["train"] == replace(RECIPES["tiny"][1], train_share=0.5)
    assert main([*args, "--out", str(tmp_path / "z"), "--train-share", "0"]) != 0
    assert not (tmp_path / "z").exists()


# ------------------------------------------------------------------ distillation
def test_distill_fields_are_validated():
    with pytest.raises(ValueError, match="needs teachers"):
        TrainConfig(distill_weight=1.0)
    with pytest.raises(ValueError, match="needs teachers"):
        TrainConfig(teachers="default-r256")
    with pytest.raises(ValueError, match="distill_weight must be >= 0"):
        TrainConfig(distill_weight=-1.0, teachers="a")
    tc = TrainConfig(distill_weight=1.0, teachers="a+b")
    assert tc.teacher_recipes == ["a", "b"]


def test_soft_targets_move_with_the_mask_and_fall_back_to_it(tiny_data):
    """The teachers' map is warped and cropped with the mask (a map equal to the mask
    stays equal to it), and glare-free or brightened crops take the mask as target."""
    from glaredet.training import Prepared
    from glaredet.training.augment import augmenter as _augmenter
    from glaredet.training.augment import make_batch as _batch

    model, tc = _tiny(1)
    rs = np.random.default_rng(0)
    data = []
    for i in range(4):  # 96 px with glare in one corner: room for glare-free windows
        mask = np.zeros((96, 96), bool)
        mask[: 20 + 5 * i, :24] = True
        image = rs.integers(0, 200, (96, 96, 3), dtype=np.uint8)
        image[mask] = 255
        data.append(Prepared(f"p{i}", image, mask))
    as_mask = {d.id: d.mask.astype(np.float32) for d in data}
    aug = _augmenter(tc)
    for cfg in (replace(tc, negative_crops=0.0), replace(tc, negative_crops=1.0)):
        y, q = _batch(data, model, cfg, aug, np.random.default_rng(0), as_mask)[1:3]
        assert q is not None and q.shape == y.shape and np.array_equal(q, y)
    # a map unlike the mask: taken on the image's own crops, never on glare-free ones
    half = {d.id: np.full(d.mask.shape, 0.5, np.float32) for d in data}
    rng = np.random.default_rng
    y, q = _batch(data, model, replace(tc, negative_crops=0.0), aug, rng(0), half)[1:3]
    assert q is not None and np.all(q == 0.5)
    y, q = _batch(data, model, replace(tc, negative_crops=1.0), aug, rng(0), half)[1:3]
    assert q is not None
    negative = [i for i in range(len(q)) if np.array_equal(q[i], y[i])]
    assert negative and all(not y[i].any() for i in negative)  # glare-free windows
    assert all(np.all(q[i] == 0.5) for i in range(len(q)) if i not in negative)
    brightened = replace(tc, negative_crops=0.0, overexpose=1.0)
    y, q = _batch(data, model, brightened, aug, rng(0), half)[1:3]
    assert q is not None and np.array_equal(q, y)
    # soft targets do not change the crops: recipes without teachers train as before
    aug.set_random_seed(7)
    x0, y0, q0 = _batch(data, model, tc, aug, rng(5))[:3]
    aug.set_random_seed(7)
    x1, y1 = _batch(data, model, tc, aug, rng(5), half)[:2]
    assert q0 is None and np.array_equal(x0, x1) and np.array_equal(y0, y1)


def test_teacher_maps_average_the_teachers_and_check_their_input(tiny_data, tmp_path):
    from glaredet.distill import teacher_maps
    from glaredet.modelio import load_network, read_model_files

    model, tc = _tiny(1)
    train(tiny_data, model, tc, tmp_path / "t1", progress=False)
    train(tiny_data, model, replace(tc, seed=3), tmp_path / "t2", progress=False)
    data = prepare([s for s in find_samples(tiny_data) if s.complete], model.input_size, False)
    maps = teacher_maps(data, model, [tmp_path / "t1", tmp_path / "t2"], progress=False)
    assert sorted(maps) == sorted(d.id for d in data)
    # the mean of the two networks' own probabilities, computed here on its own
    from glaredet.training import predict_probabilities

    each = []
    for t in ("t1", "t2"):
        files = read_model_files(tmp_path / t)
        each.append(predict_probabilities(load_network(files), [d.image for d in data], model))
    for i, d in enumerate(data):
        assert maps[d.id].shape == d.mask.shape and maps[d.id].dtype == np.float32
        np.testing.assert_allclose(maps[d.id], (each[0][i] + each[1][i]) / 2, atol=1e-6)
    other = replace(model, input_size=40)
    with pytest.raises(GlareDetError, match="input_size is 48, the student's 40, and this"):
        teacher_maps(data, other, [tmp_path / "t1"], progress=False)
    with pytest.raises(GlareDetError, match="at least one teacher"):
        teacher_maps(data, model, [], progress=False)


def test_a_teacher_of_another_size_reads_its_own_images_and_maps_to_the_students(
    tiny_data, tmp_path
):
    """A 48-px teacher of a 32-px student predicts on the samples prepared at 48 px, and
    its map is area-averaged to the student's image size; a loader that misses a training
    image is refused."""
    import cv2

    from glaredet.distill import teacher_maps
    from glaredet.modelio import load_network, read_model_files
    from glaredet.training import predict_probabilities

    model, tc = _tiny(1)
    train(tiny_data, model, tc, tmp_path / "t", progress=False)
    samples = [s for s in find_samples(tiny_data) if s.complete]
    student = replace(model, input_size=32, representations=("rgb", "photometric"))
    small = prepare(samples, 32, False)
    asked = []

    def load_at(size):
        asked.append(size)
        return prepare(samples, size, False)

    maps = teacher_maps(small, student, [tmp_path / "t"], progress=False, load_at=load_at)
    assert asked == [48]
    twice = teacher_maps(small, student, [tmp_path / "t"] * 2, False, load_at)
    assert asked == [48, 48]  # prepared once for both teachers of that size
    assert all(np.allclose(twice[k], maps[k], atol=1e-6) for k in maps)
    big = prepare(samples, 48, False)
    files = read_model_files(tmp_path / "t")
    own = predict_probabilities(load_network(files), [d.image for d in big], files.model)
    for d, p in zip(small, own, strict=True):
        h, w = d.image.shape[:2]
        assert p.shape != (h, w) and maps[d.id].shape == (h, w)
        want = cv2.resize(p, (w, h), interpolation=cv2.INTER_AREA)
        np.testing.assert_allclose(maps[d.id], np.clip(want, 0, 1), atol=1e-6)
    with pytest.raises(GlareDetError, match="were not prepared at its input size"):
        teacher_maps(small, student, [tmp_path / "t"], False, lambda size: big[1:])


def test_at_student_scale_averages_blocks_and_grows_bilinearly():
    from glaredet.distill import at_student_scale

    p = np.arange(16, dtype=np.float32).reshape(4, 4) / 15
    got = at_student_scale(p, (2, 2, 3))
    want = p.reshape(2, 2, 2, 2).mean(axis=(1, 3))  # the mean of each 2x2 block
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert np.array_equal(at_student_scale(p, (4, 4)), p)
    grown = at_student_scale(np.array([[0.0, 1.0]], np.float32), (1, 4))
    assert grown.shape == (1, 4) and grown.dtype == np.float32
    np.testing.assert_allclose(grown[0], [0.0, 0.25, 0.75, 1.0], atol=1e-6)
    assert at_student_scale(np.full((2, 2), 1.5, np.float32), (1, 1))[0, 0] == 1.0


def test_train_distils_a_smaller_student_from_a_larger_teacher(tiny_data, tmp_path):
    """glaredet.training.train prepares the training images again at the teacher's size:
    a 32-px student of a 48-px teacher trains, records its teacher, and learns otherwise
    than without it."""
    model, tc = _tiny(1)
    train(tiny_data, model, tc, tmp_path / "t", progress=False)
    small = replace(model, input_size=32)
    student = replace(tc, distill_weight=1.0, teachers="tiny", crop=24)
    res = train(
        tiny_data, small, student, tmp_path / "s", progress=False, teacher_dirs=[tmp_path / "t"]
    )
    info = json.loads((res.out_dir / "config.json").read_text())
    assert info["training"]["teacher_dirs"] == [str(tmp_path / "t")]
    assert info["model"]["input_size"] == 32
    plain = train(tiny_data, small, replace(tc, crop=24), tmp_path / "p", progress=False)
    a, b = _weights(res.out_dir), _weights(plain.out_dir)
    assert not all(np.array_equal(a[k], b[k]) for k in a)


def test_distilled_training_needs_its_teachers_and_records_them(tiny_data, tmp_path):
    model, tc = _tiny(1)
    train(tiny_data, model, tc, tmp_path / "t", progress=False)
    student = replace(tc, distill_weight=1.0, teachers="tiny")
    with pytest.raises(GlareDetError, match=r"learns from teachers \(tiny\)"):
        train(tiny_data, model, student, tmp_path / "s0", progress=False)
    with pytest.raises(GlareDetError, match=r"1 teachers .* but 2 were given"):
        train(
            tiny_data,
            model,
            student,
            tmp_path / "s1",
            progress=False,
            teacher_dirs=[tmp_path / "t", tmp_path / "t"],
        )
    with pytest.raises(GlareDetError, match="does not distil"):
        train(tiny_data, model, tc, tmp_path / "s2", progress=False, teacher_dirs=[tmp_path / "t"])
    res = train(
        tiny_data, model, student, tmp_path / "s", progress=False, teacher_dirs=[tmp_path / "t"]
    )
    cfg = json.loads((res.out_dir / "config.json").read_text())
    assert cfg["training"]["teacher_dirs"] == [str(tmp_path / "t")]
    assert cfg["training"]["recipe"]["teachers"] == "tiny"
    # the soft term changes what is learned
    plain = train(tiny_data, model, tc, tmp_path / "p", progress=False)
    a, b = _weights(res.out_dir), _weights(plain.out_dir)
    assert not all(np.array_equal(a[k], b[k]) for k in a)


def test_a_finished_distilled_training_resumes_without_its_teachers_maps(
    tiny_data, tmp_path, monkeypatch
):
    """Resuming a finished training (as leave-source-out does for every reused model) does
    not compute the teachers' maps again, but still checks the teachers given."""
    model, tc = _tiny(1)
    train(tiny_data, model, tc, tmp_path / "t", progress=False)
    student = replace(tc, distill_weight=1.0, teachers="tiny")
    train(tiny_data, model, student, tmp_path / "s", progress=False, teacher_dirs=[tmp_path / "t"])
    before = _weights(tmp_path / "s")

    def no_maps(*a, **k):
        raise AssertionError("teacher maps computed for a finished training")

    monkeypatch.setattr("glaredet.training.loop.teacher_maps", no_maps)
    again = [tmp_path / "t"]
    train(
        tiny_data, model, student, tmp_path / "s", resume=True, progress=False, teacher_dirs=again
    )
    after = _weights(tmp_path / "s")
    assert all(np.array_equal(before[k], after[k]) for k in before)
    with pytest.raises(GlareDetError, match=r"learns from teachers \(tiny\)"):
        train(tiny_data, model, student, tmp_path / "s", resume=True, progress=False)


def test_train_cli_teacher(tiny_data, tmp_path, monkeypatch):
    from glaredet import cli

    m, t = RECIPES["tiny"]
    distilling = write_recipe(
        tmp_path / "distil.json", "distil", m, replace(t, distill_weight=1.0, teachers="a+b")
    )
    seen = {}

    def fake_train(data_dir, model, train_config, out_dir, **kw):
        seen.update(kw)
        raise GlareDetError("stop here")

    monkeypatch.setattr("glaredet.training.train", fake_train)
    rc = cli.main(
        [
            "train",
            "--data",
            str(tiny_data),
            "--out",
            str(tmp_path / "m"),
            "--recipe",
            str(distilling),
            "--teacher",
            "a",
            "--teacher",
            "b",
        ]
    )
    assert rc != 0 and seen["teacher_dirs"] == [Path("a"), Path("b")]
    shipped = ["--recipe", str(distilling), "--teacher", "default", "--teacher", "fast"]
    rc = cli.main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "m"), *shipped])
    from glaredet.detector import pretrained_dir

    assert rc != 0 and seen["teacher_dirs"] == [pretrained_dir("default"), pretrained_dir("fast")]


def test_paste_glare_draws_only_when_enabled_and_adds_glare(tiny_data):
    """paste_glare=0 leaves the random draws (older recipes' weights) unchanged; 1 pastes
    glare onto the crops of an image, whose masks gain glare pixels and never lose any."""
    from glaredet.training.augment import augmenter as _augmenter
    from glaredet.training.augment import make_batch as _batch

    model, tc = _tiny(1)
    tc = replace(tc, negative_crops=0.0)
    items = prepare(find_samples(tiny_data), model.input_size, progress=False)

    def batch(train):
        return _batch(items, model, train, _augmenter(train), np.random.default_rng(0))

    a, b = batch(tc), batch(replace(tc, paste_glare=0.0))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = batch(replace(tc, paste_glare=1.0))
    assert c[1].sum() > a[1].sum()
    assert TrainConfig(paste_glare=0.5).identity() != TrainConfig().identity()
    with pytest.raises(ValueError, match="paste_glare"):
        TrainConfig(paste_glare=1.5)
