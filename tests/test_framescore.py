"""The learned frame score: its features by hand, the fit, the decision it drives, the
smoothed status on it, and the models trained with and without one."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from glaredet.decision import DecisionConfig, decide
from glaredet.framescore import FEATURES, FrameScore, fit_frame_score, frame_features
from glaredet.smoothing import Hysteresis, HysteresisConfig


def test_features_by_hand():
    prob = np.zeros((10, 20), np.float32)  # 200 pixels
    prob[0, :4] = [1.0, 0.95, 0.6, 0.5]  # 4 at >= 0.5, 2 at >= 0.9; top 0.5% = 1 pixel
    image = np.zeros((10, 20, 3), np.uint8)
    image[0, :2] = 255  # the two brightest found pixels are white
    image[0, 2:4] = (255, 255, 51)  # min 51
    f = dict(zip(FEATURES, frame_features(prob, image), strict=True))
    assert f["peak"] == pytest.approx(1.0) and f["top"] == pytest.approx(1.0)
    assert f["area50"] == pytest.approx(math.sqrt(4 / 200))
    assert f["area90"] == pytest.approx(math.sqrt(2 / 200))
    assert f["found_white"] == pytest.approx((255 + 255 + 51 + 51) / 4 / 255)
    luma = np.zeros(200)
    luma[:2] = 255
    luma[2:4] = 0.299 * 255 + 0.587 * 255 + 0.114 * 51
    assert f["contrast"] == pytest.approx(luma.std() / 128)
    assert f["white_frame"] == pytest.approx(math.sqrt(2 / 200))
    assert frame_features(prob)[4:].tolist() == [0.0, 0.0, 0.0]  # no image: no image cues
    assert frame_features(np.zeros((0, 0), np.float32)).tolist() == [0.0] * 7


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-50, 50), min_size=7, max_size=7),
    st.floats(-50, 50),
    st.integers(0, 2**31 - 1),
)
def test_the_score_is_a_probability_for_any_frame(weights, bias, seed):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(1, 30)), int(rng.integers(1, 30))
    prob = rng.random((h, w), dtype=np.float32)
    image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    features = frame_features(prob, image)
    assert features.shape == (7,) and np.all((features >= 0) & (features <= 1))
    s = FrameScore(tuple(weights), bias, 0.5).score(features)
    assert 0.0 <= s <= 1.0


def test_the_fit_separates_frames_and_picks_a_threshold_between_them():
    rng = np.random.default_rng(0)
    glare = rng.uniform(0, 1, (40, 7))
    glare[:, 0] = rng.uniform(0.8, 1.0, 40)  # a high peak
    clear = rng.uniform(0, 1, (60, 7))
    clear[:, 0] = rng.uniform(0.0, 0.5, 60)
    x = np.vstack([glare, clear])
    y = [True] * 40 + [False] * 60
    fs = fit_frame_score(x, y)
    scores = np.array([fs.score(f) for f in x])
    flagged = scores >= fs.threshold
    assert flagged[:40].all() and not flagged[40:].any()
    assert fs.weights[0] > 0 and 0 < fs.threshold < 1
    with pytest.raises(ValueError, match="frames with glare and frames without"):
        fit_frame_score(glare, [True] * 40)


def test_a_stored_score_round_trips_and_old_configs_have_none():
    fs = FrameScore((1.0, 0, 0, 0, 0, 0, 0), -0.5, 0.4)
    d = DecisionConfig(frame_score=fs)
    back = DecisionConfig.from_dict(json.loads(json.dumps(d.to_dict())))
    assert back == d and back.frame_score == fs
    assert "frame_score" not in DecisionConfig().to_dict()  # older readers never see it
    assert DecisionConfig.from_dict(DecisionConfig().to_dict()).frame_score is None
    for bad in ({"weights": [1.0], "bias": 0, "threshold": 0.5}, {"bias": 0}, [1, 2]):
        with pytest.raises(ValueError, match="frame score"):
            DecisionConfig.from_dict({**DecisionConfig().to_dict(), "frame_score": bad})
    with pytest.raises(ValueError, match="finite"):
        FrameScore((math.nan,) * 7, 0.0, 0.5)


def _by_peak(threshold: float = 0.5) -> DecisionConfig:
    """A score of sigmoid(20 (peak - 0.5)): a frame has glare when its peak passes 0.5."""
    return DecisionConfig(p_min=0.5, frame_score=FrameScore((20.0,) + (0.0,) * 6, -10.0, threshold))


def test_the_score_decides_the_frame_and_empties_the_mask_of_a_clear_one():
    prob = np.full((8, 8), 0.05, np.float32)
    prob[:2, :2] = 0.9  # 6% of the frame
    small = np.zeros((8, 8, 3), np.uint8)  # nothing washed out: the checks would drop it
    r = decide(prob, _by_peak(), image=small, out_size=(16, 16))
    assert r.has_glare and r.score == pytest.approx(1 / (1 + math.exp(-8.0)))
    assert r.mask.shape == (16, 16) and r.mask[:4, :4].all() and not r.mask[8:].any()
    assert r.to_dict()["score"] == pytest.approx(r.score, abs=1e-6)
    without = decide(prob, replace(_by_peak(), frame_score=None), image=small)
    assert not without.has_glare and without.score is None  # the white-clipping check
    faint = np.full((8, 8), 0.3, np.float32)
    r = decide(faint, _by_peak(), image=small)
    assert not r.has_glare and not r.mask.any() and r.glare_fraction == 0.0
    assert not decide(prob, _by_peak(threshold=0.9999), image=small).has_glare


def test_score_checks_require_the_score_and_a_checked_region():
    """score_checks: the score must pass *and* a region must survive the white-clipping
    checks with the minimum area; a region that is not washed out is dropped."""
    prob = np.full((8, 8), 0.05, np.float32)
    prob[:2, :2] = 0.9
    grey = np.zeros((8, 8, 3), np.uint8)  # nothing washed out
    white = grey.copy()
    white[:2, :2] = 255  # the found region is clipped white
    both = replace(_by_peak(), score_checks=True)
    assert decide(prob, _by_peak(), image=grey).has_glare  # the score alone
    dropped = decide(prob, both, image=grey, out_size=(16, 16))
    assert not dropped.has_glare and not dropped.mask.any()
    assert dropped.score == pytest.approx(decide(prob, _by_peak(), image=grey).score)
    kept = decide(prob, both, image=white, out_size=(16, 16))
    assert kept.has_glare and kept.mask[:4, :4].all() and not kept.mask[8:].any()
    assert not decide(prob, replace(both, min_area=0.1), image=white).has_glare  # 6% < 10%
    faint = np.full((8, 8), 0.3, np.float32)  # the score says clear: the checks add nothing
    assert not decide(faint, both, image=white).has_glare
    assert "score_checks" not in _by_peak().to_dict()  # older readers never see it
    back = DecisionConfig.from_dict(json.loads(json.dumps(both.to_dict())))
    assert back == both and back.score_checks
    with pytest.raises(ValueError, match="score_checks"):
        DecisionConfig(score_checks="yes")  # type: ignore[arg-type]


def test_a_status_smoothed_on_the_score():
    h = Hysteresis(HysteresisConfig(min_on_frames=2, min_off_frames=2), threshold=0.6)
    assert (h.config.on_score, h.config.off_score) == (0.6, 0.3)
    got = [h.update(s) for s in (0.7, 0.2, 0.7, 0.7, 0.5, 0.4, 0.2, 0.1)]
    assert got == [False, False, False, True, True, True, True, False]
    with pytest.raises(ValueError, match="off_score"):
        HysteresisConfig(on_score=0.3, off_score=0.5)


def test_a_status_smoothed_on_the_score_and_the_checked_fraction():
    """With ``fraction`` too (score_checks), a frame votes "on" when both reach their
    "on" levels and "off" when either falls below its "off" level."""
    cfg = HysteresisConfig(min_on_frames=2, min_off_frames=2)
    h = Hysteresis(cfg, min_area=0.02, threshold=0.6)
    seq = [(0.9, 0.0), (0.9, 0.0), (0.9, 0.05), (0.9, 0.05), (0.2, 0.05), (0.9, 0.005)]
    assert [h.update(s, f) for s, f in seq] == [False, False, False, True, True, False]
    alone = Hysteresis(cfg, min_area=0.02, threshold=0.6)  # the score alone: on at once
    assert [alone.update(s) for s, _ in seq][:2] == [False, True]


class _MapDetector:
    """A stand-in for :class:`GlareDetector` whose network map is the frame's red channel
    (``/ 255``), decided by :func:`decide` at the frame's own scale."""

    def __init__(self, decision: DecisionConfig) -> None:
        self.decision = decision

    def detect(self, frame, decision=None):
        return decide(frame[..., 0] / np.float32(255), decision or self.decision, image=frame)


def test_a_stream_with_score_checks_smooths_the_checks_too():
    """A bright region that is not washed out passes the score but not the checks: with
    score_checks neither the frame nor the smoothed status has glare; without, both."""
    from glaredet.stream import stream

    white = np.zeros((8, 8, 3), np.uint8)
    white[:2, :2] = (250, 255, 255)  # p 0.98, and washed out (every channel >= 245)
    pale = white.copy()
    pale[:2, :2, 1:] = 120  # the same map, a red not clipped white: the checks drop it
    frames = [white] * 3 + [pale] * 3
    smoothing = HysteresisConfig(min_on_frames=2, min_off_frames=2)
    both = replace(_by_peak(), score_checks=True, min_area=0.05)
    got = list(stream(_MapDetector(both), frames, smoothing, fps=10))  # type: ignore[arg-type]
    assert [f.raw_has_glare for f in got] == [True] * 3 + [False] * 3
    assert [f.has_glare for f in got] == [False, True, True, True, False, False]
    alone = list(stream(_MapDetector(replace(both, score_checks=False)), frames, smoothing))  # type: ignore[arg-type]
    assert all(f.raw_has_glare for f in alone)
    assert [f.has_glare for f in alone] == [False] + [True] * 5


def _frames_manifest(root):
    """Six box frames with a bright sun, six dark glare-free frames of six cameras."""
    b = root / "boxes"
    (b / "images").mkdir(parents=True)
    (b / "labels").mkdir()
    (b / "data.yaml").write_text("names: [sun]\n")
    (root / "free").mkdir()
    rng = np.random.default_rng(1)
    for i in range(6):
        a = rng.integers(0, 90, (48, 64, 3), dtype=np.uint8)
        y, x = 6 + 4 * i, 8 + 6 * i
        a[y : y + 12, x : x + 12] = 255
        Image.fromarray(a).save(b / "images" / f"sun{i}.png")
        (b / "labels" / f"sun{i}.txt").write_text(
            f"0 {(x + 6) / 64} {(y + 6) / 48} {12 / 64} {12 / 48}\n"
        )
        (root / "free" / f"camera{i}").mkdir()  # a folder is a group: six cameras
        Image.fromarray(rng.integers(0, 90, (48, 64, 3), dtype=np.uint8)).save(
            root / "free" / f"camera{i}" / f"c{i}.png"
        )
    m = root / "m.toml"
    m.write_text(
        '[[source]]\nname = "boxes"\nkind = "boxes"\npath = "boxes"\n'
        '[[source]]\nname = "free"\nkind = "frames"\npath = "free"\n'
    )
    return m


def test_a_mixed_training_fits_a_frame_score_that_the_detector_and_stream_use(tmp_path):
    """With the recipe's frame_score on; off (the default) the checks decide as before."""
    from glaredet.detector import GlareDetector
    from glaredet.training import RECIPES, train

    model, tc = RECIPES["tiny"]
    tc = replace(tc, epochs=1, threads=1)
    manifest = _frames_manifest(tmp_path)
    off = train(manifest, model, tc, tmp_path / "off", progress=False)
    assert off.decision.frame_score is None and not tc.frame_score
    res = train(manifest, model, replace(tc, frame_score=True), tmp_path / "m", progress=False)
    assert res.decision.frame_score is not None
    stored = json.loads((tmp_path / "m" / "config.json").read_text())["decision"]
    assert FrameScore.from_dict(stored["frame_score"]) == res.decision.frame_score
    det = GlareDetector.load(tmp_path / "m", backend="torch")
    frame = np.asarray(Image.open(tmp_path / "boxes" / "images" / "sun0.png"))
    r = det.detect(frame)
    assert r.score is not None and 0 <= r.score <= 1
    assert r.has_glare == (r.score >= res.decision.frame_score.threshold)
    got = list(det.stream([frame] * 4))
    assert all(f.raw_has_glare == f.result.has_glare for f in got)
    from glaredet.cli import main

    out = tmp_path / "eval"
    args = ["eval", str(manifest), "--model", str(tmp_path / "m"), "--out", str(out)]
    assert main([*args, "--backend", "torch", "--score-checks"]) == 0
    doc = json.loads((out / "m-score-checks.json").read_text())
    assert sum(r["frames"] for r in doc["sources"]) == 12


def test_a_model_without_a_score_behaves_as_before():
    from glaredet.detector import GlareDetector

    det = GlareDetector.from_pretrained("fast", backend="torch")
    assert det.decision.frame_score is None
    r = det.detect(np.full((40, 60, 3), 255, np.uint8))
    assert r.score is None and "score" not in r.to_dict()


def test_frame_rules():
    from glaredet.decision import with_frame_rule

    d = replace(_by_peak(), min_area=0.02)
    assert with_frame_rule(d, "model") == d
    checks = with_frame_rule(replace(d, score_checks=True), "checks")
    assert checks.frame_score is None and not checks.score_checks and checks.min_area == 0.02
    assert with_frame_rule(d, "score+checks") == replace(d, score_checks=True)
    with pytest.raises(ValueError, match="no"):
        with_frame_rule(DecisionConfig(), "score+checks")
    with pytest.raises(ValueError, match="unknown frame rule"):
        with_frame_rule(d, "vote")
