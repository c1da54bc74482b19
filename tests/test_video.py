"""Streams and videos: hysteresis, detector.stream, glaredet video (issue: sensor check)."""

from __future__ import annotations

import itertools
import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from glaredet import GlareDetector
from glaredet.cli import main
from glaredet.smoothing import Hysteresis, HysteresisConfig
from glaredet.synthetic import sun_video
from glaredet.video import FrameReader

N, SUN = 48, range(10, 34)


@pytest.fixture(scope="module")
def det():
    return GlareDetector.from_pretrained()


def write_video(path, frames, fps=15.0, fourcc="MJPG"):
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    assert vw.isOpened()
    for f in frames:
        vw.write(np.ascontiguousarray(f[..., ::-1]))
    vw.release()
    return path


def count_frames(path):
    cap = cv2.VideoCapture(str(path))
    n, size = 0, None
    while True:
        ok, f = cap.read()
        if not ok:
            break
        n, size = n + 1, (f.shape[1], f.shape[0])
    cap.release()
    return n, size


# ------------------------------------------------------------------ hysteresis
@settings(max_examples=200, deadline=None)
@given(
    fr=st.lists(st.sampled_from([0.0, 0.004, 0.006, 0.02, 0.5]), min_size=1, max_size=80),
    on_n=st.integers(1, 5),
    off_n=st.integers(1, 5),
)
def test_hysteresis_changes_only_after_enough_votes(fr, on_n, off_n):
    cfg = HysteresisConfig(0.01, 0.005, on_n, off_n)
    h = Hysteresis(cfg)
    states = [h.update(f) for f in fr]
    prev = False
    for t, s in enumerate(states):
        if s != prev:
            n = on_n if s else off_n
            window = fr[max(0, t - n + 1) : t + 1]
            assert len(window) == n, "changed before n frames were seen"
            assert all((f >= 0.01) if s else (f < 0.005) for f in window)
        prev = s
    # the converse: n consecutive votes for a change always bring it about
    h2 = Hysteresis(cfg)
    run_on = run_off = 0
    for f in fr:
        before = h2.state
        after = h2.update(f)
        run_on = run_on + 1 if f >= 0.01 else 0
        run_off = run_off + 1 if f < 0.005 else 0
        if not before and run_on >= on_n:
            assert after
        if before and run_off >= off_n:
            assert not after


def test_hysteresis_defaults_follow_min_area():
    c = Hysteresis(min_area=0.02).config
    assert (c.on_fraction, c.off_fraction, c.min_on_frames, c.min_off_frames) == (
        0.02,
        0.01,
        3,
        5,
    )
    with pytest.raises(ValueError, match="off_fraction"):
        HysteresisConfig(on_fraction=0.01, off_fraction=0.02)
    with pytest.raises(ValueError, match="min_on_frames"):
        HysteresisConfig(min_on_frames=0)


# ------------------------------------------------------------------ stream
def test_stream_turns_on_and_off_at_the_right_frames(det):
    frames = sun_video(N, SUN)
    res = list(det.stream(frames, fps=30))
    assert [r.frame for r in res] == list(range(N))
    assert [r.raw_has_glare for r in res] == [i in SUN for i in range(N)]
    on = [r.has_glare for r in res]
    first, last = SUN[0] + 3 - 1, SUN[-1] + 5  # 3 frames to turn on, 5 to turn off
    assert on == [first <= i < last for i in range(N)]
    assert res[20].time_s == pytest.approx(20 / 30)
    fm = res[20].feature_mask(margin=6)
    assert fm.dtype == np.uint8 and set(np.unique(fm)) == {0, 255}
    assert not np.any(fm[res[20].mask] == 255)


def test_stream_does_not_flicker_on_a_noisy_sequence(det):
    sun = (set(SUN) - {15, 22, 23}) | {40, 44}  # dropouts while on, blips while off
    res = list(det.stream(sun_video(N, sun, seed=3)))
    raw = [r.raw_has_glare for r in res]
    assert raw == [i in sun for i in range(N)]
    s = [r.has_glare for r in res]
    changes = sum(a != b for a, b in itertools.pairwise(s))
    assert changes == 2 and s[SUN[0] + 2] and not s[-1]


def test_stream_accepts_any_iterable_and_sizes(det):
    gen = (f for f in sun_video(4, {1}, width=64, height=48))
    res = list(det.stream(gen, smoothing=HysteresisConfig(min_on_frames=1)))
    assert [r.mask.shape for r in res] == [(48, 64)] * 4
    assert res[1].to_dict()["frame"] == 1 and "latency_ms" in res[1].to_dict()


# ------------------------------------------------------------------ glaredet video
@pytest.mark.slow
def test_cli_video_writes_video_status_and_feature_masks(tmp_path):
    src = write_video(tmp_path / "in.avi", sun_video(N, SUN, width=160, height=120))
    out, status, fm = tmp_path / "out.mp4", tmp_path / "s.jsonl", tmp_path / "fm"
    args = ["video", str(src), "--out", str(out), "--jsonl", str(status), "--feature-mask", str(fm)]
    assert main(args) == 0
    assert count_frames(out) == (N, (160, 120))
    lines = [json.loads(x) for x in status.read_text().splitlines()]
    assert [x["frame"] for x in lines] == list(range(N))
    keys = {"frame", "time_s", "has_glare", "raw_has_glare", "glare_fraction", "regions"}
    assert keys | {"latency_ms"} == set(lines[0])
    assert not lines[0]["has_glare"] and lines[25]["has_glare"] and not lines[-1]["has_glare"]
    assert len(list(fm.glob("frame_*.png"))) == N
    assert main(args) == 2  # outputs exist: refused without --force
    assert main([*args, "--force"]) == 0


def test_cli_video_missing_and_non_video(tmp_path, capsys):
    out = tmp_path / "o.mp4"
    assert main(["video", str(tmp_path / "none.mp4"), "--out", str(out)]) == 1
    assert "no such video file" in capsys.readouterr().err
    txt = tmp_path / "notes.mp4"
    txt.write_text("not a video")
    assert main(["video", str(txt), "--out", str(out), "--jsonl", str(tmp_path / "s")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "video" in err[0]
    assert list(tmp_path.iterdir()) == [txt]  # no output, no temporary file left
    assert main(["video", str(txt)]) == 2  # nothing to write


def test_cli_video_truncated_file(tmp_path, capsys):
    src = write_video(tmp_path / "in.avi", sun_video(N, SUN, width=160, height=120))
    data = src.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) * 6 // 10])
    out, status = tmp_path / "out.mp4", tmp_path / "s.jsonl"
    assert main(["video", str(cut), "--out", str(out), "--jsonl", str(status)]) == 0
    n_lines = len(status.read_text().splitlines())
    assert 0 < n_lines < N
    assert count_frames(out)[0] == n_lines  # a playable video of what was read
    assert "frame(s) processed" in capsys.readouterr().err


def test_interrupt_leaves_valid_outputs(tmp_path, monkeypatch):
    src = write_video(tmp_path / "in.avi", sun_video(N, SUN, width=160, height=120))
    real_iter = FrameReader.__iter__

    def interrupted(self):
        for i, f in enumerate(real_iter(self)):
            if i == 7:
                raise KeyboardInterrupt
            yield f

    monkeypatch.setattr(FrameReader, "__iter__", interrupted)
    out, status = tmp_path / "out.mp4", tmp_path / "s.jsonl"
    assert main(["video", str(src), "--out", str(out), "--jsonl", str(status)]) == 130
    assert count_frames(out) == (7, (160, 120))
    assert len(status.read_text().splitlines()) == 7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.avi", "out.mp4", "s.jsonl"]


def test_corrupt_frames_in_the_middle_are_skipped(monkeypatch, tmp_path):
    """A capture whose reads fail now and then: those frames are skipped and counted."""
    frames = sun_video(12, set(), width=32, height=24)

    class FlakyCapture:
        def __init__(self):
            self.i = 0

        def get(self, prop):
            return {cv2.CAP_PROP_FRAME_COUNT: 12, cv2.CAP_PROP_FPS: 10}.get(prop, 0)

        def read(self):
            i, self.i = self.i, self.i + 1
            if i >= 12 or i in (3, 4, 8):
                return False, None
            return True, frames[i][..., ::-1].copy()

    r = FrameReader(FlakyCapture(), max_failures=5)
    got = list(r)
    assert len(got) == 9 and r.skipped == 3 and not r.ended_early
    np.testing.assert_array_equal(got[3], frames[5])


def test_cli_video_unsupported_output_extension(tmp_path, capsys):
    src = write_video(tmp_path / "in.avi", sun_video(3, set(), width=32, height=24))
    assert main(["video", str(src), "--out", str(tmp_path / "o.gif")]) == 1
    assert "unsupported video extension" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.avi"]


def test_video_that_never_clips_at_255_suggests_white_level(tmp_path, capsys):
    from glaredet.synthetic import limited_range

    full = sun_video(8, {2, 3, 4, 5, 6, 7}, width=160, height=120)
    src = write_video(tmp_path / "in.avi", [limited_range(f) for f in full])
    assert main(["video", str(src), "--jsonl", str(tmp_path / "a.jsonl")]) == 0
    err = capsys.readouterr().err
    assert "glare in 0" in err and "pass --white-level" in err
    args = ["video", str(src), "--jsonl", str(tmp_path / "b.jsonl"), "--white-level", "235"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "--white-level" not in err and "glare in 0" not in err
    # a full-range video gets no such hint
    src = write_video(tmp_path / "full.avi", full)
    assert main(["video", str(src), "--jsonl", str(tmp_path / "c.jsonl")]) == 0
    assert "--white-level" not in capsys.readouterr().err


def test_stream_status_reads_the_glare_found_before_growth():
    """A found core under min_area whose halo, grown, would reach it: neither the frame nor
    the smoothed status turns on (growing flags no frame), yet the mask is the grown one."""
    from dataclasses import replace

    from glaredet.decision import DecisionConfig, decide
    from glaredet.stream import stream

    p = np.zeros((40, 40), np.float32)
    p[10:30, 10:30] = 0.4  # halo: 400 px, 25% of the frame
    p[18:22, 18:22] = 0.9  # core: 16 px, 1% of the frame
    decision = DecisionConfig(p_min=0.6, min_area=0.05, min_saturated=0.0, grow_to=0.3)

    class Fixed:  # a detector that answers every frame with the map above
        def __init__(self, d: DecisionConfig) -> None:
            self.decision = d

        def detect(self, frame, decision=None):
            return decide(p, decision or self.decision)

    frames = [np.zeros((40, 40, 3), np.uint8)] * 6
    res = list(stream(Fixed(decision), frames, fps=30))
    assert not any(r.has_glare or r.raw_has_glare for r in res)
    assert res[-1].mask.sum() == 400  # the stream still masks the grown region
    # without growth the same: the status never read the halo
    res = list(stream(Fixed(replace(decision, grow_to=1.0)), frames, fps=30))
    assert not any(r.has_glare for r in res) and res[-1].mask.sum() == 16


@pytest.mark.parametrize(
    ("peak", "white_level", "hinted"),
    [(235, 255, True), (250, 255, True), (254, 255, False), (255, 255, False), (120, 255, False),
     (230, 235, True), (235, 235, False)],
)  # fmt: skip
def test_the_summary_suggests_a_white_level_when_no_pixel_reaches_the_checks(
    peak, white_level, hinted
):
    """A video whose brightest value stays under what the shipped checks need (a channel
    at 254, scaled by the white level), but is not dark, gets the --white-level hint."""
    from glaredet.decision import rescale_white
    from glaredet.detector import pretrained_dir
    from glaredet.modelio import read_model_files
    from glaredet.video import VideoSummary

    level = read_model_files(pretrained_dir()).decision.saturation_level
    frame = np.full((1, 1, 3), peak, np.uint8)
    reaches = int(rescale_white(frame, white_level).max()) >= level
    text = VideoSummary(frames=10, peak=peak, white_level=white_level).to_text()
    assert ("pass --white-level" in text) == hinted
    assert not (hinted and reaches)  # never told to change a level that already works
