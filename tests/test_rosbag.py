"""Robot logs: ROS 1 / ROS 2 bags and MCAP in, glare topics out (glaredet bag)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the ros extra is not installed (pip install '.[ros]')")
pytest.importorskip("mcap_ros2", reason="the ros extra is not installed (pip install '.[ros]')")

from glaredet import GlareDetector
from glaredet.cli import main
from glaredet.rosbag import BadMessage, LogReader, iter_frames
from glaredet.rosbag.images import image_to_rgb
from glaredet.smoothing import HysteresisConfig
from glaredet.stream import StatusTracker
from tests.robot_logs import (
    JPEG,
    RAW,
    SUN,
    N,
    frames,
    jpeg_bytes,
    stamp,
    truncate,
    write_log,
)

KINDS = {"ros1": "in.bag", "sqlite3": "in_sqlite", "mcap": "in_mcap", "mcap-file": "in.mcap"}
# the sun is in frames 8..19; 3 frames to turn on, 5 to turn off (the default smoothing)
ON = [SUN[0] + 2 <= i < SUN[-1] + 5 for i in range(N)]


@pytest.fixture(scope="module")
def det():
    return GlareDetector.from_pretrained()


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("logs")
    return {kind: write_log(root / name, kind) for kind, name in KINDS.items()}


def read_mcap(path):
    """topic -> [(log ns, message)] read with mcap_ros2, a reader independent of ours."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, msg in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, msg))
    return out


def pixels(msg, shape):
    """An image message's data as an array of ``shape`` (bytes from mcap_ros2, arrays
    from rosbags)."""
    data = msg.data
    raw = np.frombuffer(data, np.uint8) if isinstance(data, bytes | bytearray) else data
    return np.asarray(raw, np.uint8).reshape(shape)


def read_rosbags(path):
    """topic -> [(log ns, message)] read with rosbags' AnyReader."""
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([Path(path)]) as r:
        for con, t, raw in r.messages():
            out.setdefault(con.topic, []).append((t, r.deserialize(raw, con.msgtype)))
    return out


def statuses(out, base):
    return [json.loads(m.data) for _, m in out[f"{base}/glare/status"]]


# ------------------------------------------------------------------ the whole path
@pytest.mark.parametrize("kind", list(KINDS))
def test_every_message_gets_a_status_and_a_mask_with_its_stamp(logs, kind, tmp_path, capsys):
    out = tmp_path / "out.mcap"
    args = ["bag", str(logs[kind]), "--topic", RAW, "--topic", JPEG, "--out", str(out)]
    assert main(args) == 0
    got = read_mcap(out)
    front, rear = statuses(got, "/front/image_raw"), statuses(got, "/rear/image_raw")
    assert [s["stamp_ns"] for s in front] == [stamp(i) for i in range(N)]
    assert [s["has_glare"] for s in front] == ON
    assert [s["raw_has_glare"] for s in front] == [i in SUN for i in range(N)]
    # the JPEG camera: frame 12 is corrupt, reported with its topic and stamp, the rest kept
    assert [s["stamp_ns"] for s in rear] == [stamp(i) for i in range(N) if i != 12]
    err = capsys.readouterr().err
    sec, nsec = divmod(stamp(12), 10**9)
    assert f"skipped {JPEG} at stamp {sec}.{nsec:09d}: not an image" in err
    assert "/front/image_raw: 30 frame(s)" in err and "1 unreadable message(s)" in err
    masks = got["/front/image_raw/glare/mask"]
    assert [t for t, _ in masks] == [stamp(i) for i in range(N)]
    m = masks[14][1]
    assert (m.width, m.height, m.encoding) == (160, 120, "mono8")
    assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == stamp(14)
    px = pixels(m, (120, 160))
    assert set(np.unique(px)) <= {0, 255} and px.any()
    assert RAW not in got  # the input is copied only with --copy-input


def test_the_status_turns_on_and_off_where_a_stream_of_the_same_frames_does(det, logs, tmp_path):
    """`glaredet video` runs det.stream; the bag must agree with it frame for frame, and
    the JPEG camera with a stream of the decoded JPEGs."""
    import cv2

    out = tmp_path / "out.mcap"
    assert main(["bag", str(logs["ros1"]), "--topic", RAW, "--topic", JPEG, "--out", str(out)]) == 0
    got = read_mcap(out)
    video = list(det.stream(frames(), fps=10))
    front = statuses(got, "/front/image_raw")
    assert [s["has_glare"] for s in front] == [r.has_glare for r in video]
    assert [s["glare_fraction"] for s in front] == [round(r.glare_fraction, 6) for r in video]
    decoded = [
        cv2.imdecode(np.frombuffer(jpeg_bytes(f), np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
        for i, f in enumerate(frames())
        if i != 12
    ]
    jpeg_video = list(det.stream(decoded, fps=10))
    rear = statuses(got, "/rear/image_raw")
    assert [s["has_glare"] for s in rear] == [r.has_glare for r in jpeg_video]


def test_copy_input_and_feature_masks_make_one_log_to_open_in_foxglove(logs, tmp_path):
    out = tmp_path / "out.mcap"
    args = ["bag", str(logs["mcap"]), "--topic", RAW, "--out", str(out), "--copy-input"]
    assert main([*args, "--feature-margin", "6"]) == 0
    got = read_mcap(out)
    assert len(got[RAW]) == N
    assert np.array_equal(pixels(got[RAW][5][1], (120, 160, 3)), frames()[5])
    feats = got["/front/image_raw/glare/features"]
    mask = pixels(got["/front/image_raw/glare/mask"][14][1], (120, 160))
    feat = pixels(feats[14][1], (120, 160))
    assert not np.any(feat[mask > 0]) and (feat == 0).sum() > (mask > 0).sum()


@pytest.mark.parametrize("name", ["out.bag", "out_folder"])
def test_a_ros1_bag_and_a_ros2_folder_come_out_too(logs, tmp_path, name):
    out = tmp_path / name
    assert main(["bag", str(logs["sqlite3"]), "--topic", RAW, "--out", str(out)]) == 0
    got = read_rosbags(out)
    assert [json.loads(m.data)["has_glare"] for _, m in got["/front/image_raw/glare/status"]] == ON
    assert [t for t, _ in got["/front/image_raw/glare/mask"]] == [stamp(i) for i in range(N)]
    if name == "out_folder":
        assert (out / "metadata.yaml").exists() and len(list(out.glob("*.mcap"))) == 1


@pytest.mark.parametrize("kind", ["ros1", "mcap-file", "mcap"])
def test_a_truncated_log_ends_cleanly_with_what_was_read(logs, kind, tmp_path, capsys):
    src = tmp_path / logs[kind].name
    if logs[kind].is_dir():  # a recorder killed mid-write: no metadata.yaml, a cut file
        shutil.copytree(logs[kind], src)
        (src / "metadata.yaml").unlink()
        truncate(next(src.glob("*.mcap")))
    else:
        shutil.copy(logs[kind], src)
        truncate(src)
    out = tmp_path / "out.mcap"
    assert main(["bag", str(src), "--topic", RAW, "--out", str(out)]) == 0
    assert "damaged: read up to the damage" in capsys.readouterr().err
    front = statuses(read_mcap(out), "/front/image_raw")
    assert 5 <= len(front) < N
    assert [s["stamp_ns"] for s in front] == [stamp(i) for i in range(len(front))]
    assert [s["has_glare"] for s in front] == ON[: len(front)]


def test_a_damaged_sqlite_bag_is_refused_in_one_line(logs, tmp_path, capsys):
    src = tmp_path / "cut"
    shutil.copytree(logs["sqlite3"], src)
    truncate(next(src.glob("*.db3")), 0.3)
    out = tmp_path / "out.mcap"
    assert main(["bag", str(src), "--topic", RAW, "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be read" in err[0] and not out.exists()


# ------------------------------------------------------------------ the command's edges
def test_without_a_topic_the_image_topics_are_listed(logs, capsys):
    assert main(["bag", str(logs["ros1"])]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        f"{RAW}\tsensor_msgs/msg/Image\t{N} message(s)",
        f"{JPEG}\tsensor_msgs/msg/CompressedImage\t{N} message(s)",
    ]


def test_bad_topics_inputs_and_outputs_leave_nothing(logs, tmp_path, capsys):
    out = tmp_path / "out.mcap"
    assert main(["bag", str(logs["ros1"]), "--topic", "/nope", "--out", str(out)]) == 1
    assert "no image topic '/nope'" in capsys.readouterr().err and not out.exists()
    assert main(["bag", str(tmp_path / "missing.bag"), "--topic", RAW, "--out", str(out)]) == 1
    not_a_bag = tmp_path / "x.bag"
    not_a_bag.write_bytes(b"hello")
    assert main(["bag", str(not_a_bag), "--topic", RAW, "--out", str(out)]) == 1
    assert main(["bag", str(logs["ros1"]), "--topic", RAW]) == 2  # no --out
    out.write_bytes(b"keep")
    assert main(["bag", str(logs["ros1"]), "--topic", RAW, "--out", str(out)]) == 2
    assert out.read_bytes() == b"keep"
    assert list(tmp_path.glob(".out*")) == []


def test_a_stop_request_keeps_a_complete_log_up_to_the_last_message(logs, tmp_path, monkeypatch):
    import glaredet.rosbag.run as run

    calls = iter(range(10**6))
    monkeypatch.setattr(run, "requested", lambda: 2 if next(calls) >= 9 else None)
    out = tmp_path / "out.mcap"
    assert main(["bag", str(logs["ros1"]), "--topic", RAW, "--out", str(out)]) == 130
    assert len(statuses(read_mcap(out), "/front/image_raw")) == 10


# ------------------------------------------------------------------ the API
def test_iter_frames_feeds_a_stream_and_reports_bad_messages(det, logs):
    problems: list = []
    got = list(iter_frames(logs["mcap-file"], [JPEG], problems))
    assert len(got) == N - 1 and [p.stamp_ns for p in problems] == [stamp(12)]
    assert (
        got[0].topic == JPEG and got[0].stamp_ns == stamp(0) and got[0].image.shape == (120, 160, 3)
    )
    raw = [f.image for f in iter_frames(logs["mcap-file"], [RAW])]
    assert all(np.array_equal(a, b) for a, b in zip(raw, frames(), strict=True))
    status = [r.has_glare for r in det.stream(raw)]
    assert status == ON


def test_one_tracker_per_camera_keeps_interleaved_cameras_apart(det):
    """Frames of two cameras interleaved: each keeps its own hysteresis."""
    sun, dark = frames(), [frames()[0]] * N
    a, b = StatusTracker(det), StatusTracker(det, HysteresisConfig())
    on_a, on_b = [], []
    for i in range(N):
        on_a.append(a.update(sun[i], i / 10).has_glare)
        on_b.append(b.update(dark[i], i / 10).has_glare)
    assert on_a == ON and not any(on_b)


def test_the_reader_knows_each_format(logs):
    kinds = {k: LogReader(p).kind for k, p in logs.items()}
    assert kinds == {"ros1": "ros1", "sqlite3": "ros2", "mcap": "ros2", "mcap-file": "mcap"}
    assert all(not LogReader(p).damaged for p in logs.values())


# ------------------------------------------------------------------ encodings
class Msg:
    """A stand-in for a deserialized sensor_msgs/Image."""

    def __init__(self, data, width, height, encoding, step=None, is_bigendian=0, bpp=3):
        self.data = np.frombuffer(bytes(data), np.uint8)
        self.width, self.height, self.encoding = width, height, encoding
        self.step = width * bpp if step is None else step
        self.is_bigendian = is_bigendian


RGB = np.random.default_rng(0).integers(0, 256, (5, 6, 3), dtype=np.uint8)


@pytest.mark.parametrize(
    ("encoding", "pixels", "bpp"),
    [
        ("rgb8", RGB, 3),
        ("bgr8", RGB[..., ::-1], 3),
        ("8UC3", RGB[..., ::-1], 3),
        ("rgba8", np.dstack([RGB, np.full((5, 6), 255, np.uint8)]), 4),
        ("bgra8", np.dstack([RGB[..., ::-1], np.full((5, 6), 255, np.uint8)]), 4),
    ],
)
def test_colour_encodings_give_the_same_rgb(encoding, pixels, bpp):
    msg = Msg(np.ascontiguousarray(pixels).tobytes(), 6, 5, encoding, bpp=bpp)
    assert np.array_equal(image_to_rgb(msg), RGB)


def test_padded_rows_mono_and_big_endian_16_bit():
    padded = np.zeros((5, 20), np.uint8)
    padded[:, :18] = RGB.reshape(5, 18)
    assert np.array_equal(image_to_rgb(Msg(padded.tobytes(), 6, 5, "rgb8", step=20)), RGB)
    gray = RGB[..., 0]
    assert np.array_equal(image_to_rgb(Msg(gray.tobytes(), 6, 5, "mono8", bpp=1))[..., 1], gray)
    v16 = gray.astype(np.uint16) * 257  # 16-bit data: v / 257 back to 8 bits
    big = Msg(v16.astype(">u2").tobytes(), 6, 5, "mono16", bpp=2, is_bigendian=1)
    little = Msg(v16.astype("<u2").tobytes(), 6, 5, "16UC1", bpp=2)
    assert np.array_equal(image_to_rgb(big)[..., 2], gray)
    assert np.array_equal(image_to_rgb(little)[..., 0], gray)


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_patterns_give_back_a_flat_colour(pattern):
    colour = {"r": 200, "g": 120, "b": 40}
    mosaic = np.zeros((8, 8), np.uint8)
    for k, (dy, dx) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        mosaic[dy::2, dx::2] = colour[pattern[k]]
    rgb = image_to_rgb(Msg(mosaic.tobytes(), 8, 8, f"bayer_{pattern}8", bpp=1))
    assert rgb[2:-2, 2:-2].reshape(-1, 3).tolist() == [[200, 120, 40]] * 16


def test_yuv422_grey_stays_grey():
    uyvy = np.tile(np.array([128, 90, 128, 90], np.uint8), (4, 2))  # U Y V Y, 4x4
    rgb = image_to_rgb(Msg(uyvy.tobytes(), 4, 4, "yuv422", bpp=2))
    video_range = round((90 - 16) * 255 / 219)  # BT.601: Y 16..235 is black..white
    assert np.ptp(rgb.astype(int)) <= 1 and abs(int(rgb[0, 0, 0]) - video_range) <= 1


@pytest.mark.parametrize(
    ("msg", "words"),
    [
        (Msg(b"\0" * 10, 6, 5, "rgb8"), "wrong size for its encoding"),
        (Msg(b"\0" * 90, 6, 5, "rgb8", step=10), "wrong size for its encoding"),
        (Msg(b"\0" * 90, 6, 5, "hsv8"), "unknown image encoding 'hsv8'"),
        (Msg(b"", 0, 0, "rgb8"), "nothing to look at"),
        (Msg(b"\0" * 30, 5, 3, "yuv422", bpp=2), "even width"),
    ],
)
def test_bad_images_are_refused_with_a_reason(msg, words):
    with pytest.raises(BadMessage, match=words):
        image_to_rgb(msg)


def test_the_example_log_goes_the_whole_readme_path(tmp_path, capsys):
    from glaredet.rosbag import write_example_log

    log, out = tmp_path / "sun.bag", tmp_path / "glare.mcap"
    topic = write_example_log(log, frames=30, width=160)
    assert main(["bag", str(log)]) == 0
    assert capsys.readouterr().out.startswith(f"{topic}\tsensor_msgs/msg/CompressedImage\t30")
    assert main(["bag", str(log), "--topic", topic, "--out", str(out), "--copy-input"]) == 0
    got = read_mcap(out)
    on = [json.loads(m.data)["has_glare"] for _, m in got["/camera/image_raw/glare/status"]]
    assert on == [
        12 <= i < 24 for i in range(30)
    ]  # the sun in 10..19: on at its 3rd, off at the 5th without
    assert len(got[topic]) == 30
