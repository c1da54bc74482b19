"""Fleet scale: glaredet fleet on Ray Data (local, 2 CPUs) and its plain steps."""

from __future__ import annotations

import contextlib
import io
import json
import math
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from glaredet import GlareDetector
from glaredet.cli import main
from glaredet.fleet.decode import decode_unit
from glaredet.fleet.detect import FrameDetector
from glaredet.fleet.units import Unit, plan_units
from glaredet.synthetic import example_scene, sun_video

pa = pytest.importorskip(
    "pyarrow", reason="the fleet extra is not installed (pip install '.[fleet]')"
)


def write_video(path, frames, fps=10.0):
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (w, h))
    for f in frames:
        vw.write(np.ascontiguousarray(f[..., ::-1]))
    vw.release()
    return path


def video_frames(path):
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            return out
        out.append(np.ascontiguousarray(f[..., ::-1]))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """50 small images (the sun in some), a corrupt one, a 1x1, a 16-bit PNG, a short
    video and, with the ros extra, a robot log."""
    root = tmp_path_factory.mktemp("fleet")
    d = root / "cams"
    d.mkdir()
    for i, f in enumerate(sun_video(50, set(range(10, 30)), width=64, height=48, seed=4)):
        cv2.imwrite(str(d / f"img{i:02d}.png"), f[..., ::-1])
    (d / "corrupt.jpg").write_bytes(b"\xff\xd8\xff\xe0 this is not a jpeg")
    cv2.imwrite(str(d / "tiny.png"), np.full((1, 1, 3), 250, np.uint8))
    scene = cv2.resize(example_scene()[0], (80, 60))
    cv2.imwrite(str(d / "deep.png"), scene[..., ::-1].astype(np.uint16) * 257)
    write_video(d / "drive.avi", sun_video(12, range(4, 9), width=64, height=48))
    try:
        from tests.robot_logs import write_log

        write_log(d / "robot.bag", "ros1", width=64)
    except ImportError:
        pass
    return d


# ------------------------------------------------------------------ the plain steps
def test_units_cover_images_videos_logs_listings_and_missing_paths(inputs, tmp_path, monkeypatch):
    import glaredet.fleet.units as units

    listing = tmp_path / "list.csv"
    listing.write_text(f"path\n{inputs / 'img00.png'}\nnope.png\n")
    got = plan_units([str(inputs), str(listing)])
    kinds = [u.kind for u in got]
    assert kinds.count("image") == 53 and kinds.count("video") == 1 and "missing" in kinds
    missing = next(u for u in got if u.kind == "missing")
    assert missing.path.endswith("nope.png") and "no such file" in missing.error
    assert len({u.key for u in got}) == len(got)  # img00 listed twice: one unit
    monkeypatch.setattr(units, "SEGMENT", 5)
    segs = [u for u in plan_units([str(inputs / "drive.avi")], stride=2)]
    assert [(u.start, u.stop) for u in segs] == [(0, 4), (4, 8), (8, -1)]
    rows = [r for u in segs for r in decode_unit(u) if r["end"] < 0]
    assert [r["frame"] for r in rows] == [0, 2, 4, 6, 8, 10]
    assert rows[1]["time_s"] == pytest.approx(0.2)


def test_decoding_never_raises_and_ends_each_unit_with_its_count(inputs):
    bad = list(decode_unit(Unit(str(inputs / "corrupt.jpg"), "image")))
    assert len(bad) == 2 and "corrupt" in bad[0]["error"] and bad[1]["end"] == 1
    deep = next(decode_unit(Unit(str(inputs / "deep.png"), "image")))
    assert deep["image"].dtype == np.uint8 and deep["image"].shape == (60, 80, 3)
    gone = list(decode_unit(Unit(str(inputs / "gone.avi"), "video")))
    assert "no such video" in gone[0]["error"] and gone[-1]["end"] == 1


def test_the_detection_step_is_the_detector_on_each_frame(inputs):
    det = GlareDetector.from_pretrained("default", threads=1)
    step = FrameDetector("default", threads=1)
    rows = [r for u in plan_units([str(inputs / "img15.png"), str(inputs / "tiny.png")])
            for r in decode_unit(u)]  # fmt: skip
    batch = {k: np.asarray([r[k] for r in rows] if k != "image" else None) for k in rows[0]}
    batch["image"] = np.empty(len(rows), object)
    batch["image"][:] = [r["image"] for r in rows]
    out = step(batch)
    for i, r in enumerate(rows):
        if r["end"] >= 0:
            continue
        want = det.detect(r["image"])
        assert out["has_glare"][i] == want.has_glare
        assert out["glare_fraction"][i] == pytest.approx(want.glare_fraction)
        assert (
            json.loads(out["regions"][i])[0]["area"] == want.regions[0].area
            if want.regions
            else True
        )


# ------------------------------------------------------------------ on Ray
ray = pytest.importorskip("ray", reason="the fleet extra is not installed (pip install '.[fleet]')")
pytestmark_ray = pytest.mark.xdist_group("ray")


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def job(local_ray, inputs, tmp_path_factory):
    """The whole job as a user whose first run was killed (SIGKILL, after at least 10
    inputs were done) would run it: ``glaredet fleet`` again on the same --out."""
    out = tmp_path_factory.mktemp("job") / "out.parquet"
    masks = out.parent / "masks"
    args = ["fleet", str(inputs), "--out", str(out), "--masks", str(masks), "--actors", "1"]
    address = ray.get_runtime_context().gcs_address  # the killed run joins the tests' Ray
    killed = subprocess.Popen(
        [sys.executable, "-m", "glaredet.cli", *args, "--address", address],
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 240
    while len(list(out.glob("part-*.parquet"))) < 10 and time.time() < deadline:
        assert killed.poll() is None, "the first run ended before it could be killed"
        time.sleep(0.05)
    killed.kill()
    killed.wait()
    before = {p: p.stat().st_mtime_ns for p in out.glob("part-*.parquet")}
    said = io.StringIO()
    with contextlib.redirect_stderr(said):
        assert main(args) == 0
    from glaredet.fleet.summary import read_table

    return out, read_table(out), (before, said.getvalue())


@pytestmark_ray
def test_one_row_per_frame_as_glaredet_detect_sees_the_images(job, inputs, tmp_path):
    _, table, _ = job
    images = table[table.path.str.endswith((".png", ".jpg"))]
    assert len(images) == 53 and images.frame.eq(0).all()
    jsonl = tmp_path / "d.jsonl"
    assert main(["detect", str(inputs), "--out", str(tmp_path / "m"), "--jsonl", str(jsonl)]) == 1
    by_path = {json.loads(x)["path"]: json.loads(x) for x in jsonl.read_text().splitlines()}
    for row in images.itertuples():
        want = by_path[row.path] if row.path in by_path else by_path[str(row.path)]
        if "error" in want:
            assert (row.error and row.has_glare is None) or math.isnan(row.has_glare)
            continue
        assert row.has_glare == want["has_glare"]
        assert row.glare_fraction == pytest.approx(want["glare_fraction"], abs=1e-6)
        assert len(row.regions) == len(want["regions"])
    corrupt = images[images.path.str.endswith("corrupt.jpg")].iloc[0]
    assert "corrupt" in corrupt.error and corrupt.model == "default"
    assert images[images.path.str.endswith("tiny.png")].iloc[0].width == 1
    assert images.has_glare.sum() >= 15  # the sun is in 20 of the 50


@pytestmark_ray
def test_videos_and_logs_are_expanded_to_their_frames(job, inputs):
    _, table, _ = job
    det = GlareDetector.from_pretrained("default", threads=1)
    video = table[table.path.str.endswith("drive.avi")].sort_values("frame")
    frames = video_frames(inputs / "drive.avi")
    assert video.frame.tolist() == list(range(len(frames))) == list(range(12))
    assert video.has_glare.tolist() == [det.detect(f).has_glare for f in frames]
    assert video.time_s.tolist() == pytest.approx([i / 10 for i in range(12)])
    log = table[table.path.str.endswith("robot.bag")]
    if len(log):
        assert sorted(set(log.topic)) == ["/front/image_raw", "/rear/image_raw/compressed"]
        assert len(log) == 60 and log.error.notna().sum() == 1  # the corrupt JPEG
        assert log.stamp_ns.notna().all()


@pytestmark_ray
def test_masks_and_the_summary(job, tmp_path, capsys):
    out, table, _ = job
    with_mask = table[table.mask_path.notna()]
    assert len(with_mask) == (table.error.isna()).sum()
    first = with_mask.iloc[0]
    m = cv2.imread(first.mask_path, cv2.IMREAD_GRAYSCALE)
    assert m.shape == (first.height, first.width)
    plot = tmp_path / "glare.png"
    assert main(["fleet-summary", str(out), "--plot", str(plot), "--json"]) == 0
    rows = {r["source"]: r for r in json.loads(capsys.readouterr().out)}
    video = next(r for s, r in rows.items() if s.endswith("drive.avi"))
    assert video["frames"] == 12 and video["longest_run_s"] is not None
    assert plot.stat().st_size > 1000


@pytestmark_ray
def test_a_killed_job_resumes_without_redoing_finished_inputs(job, inputs):
    out, table, (before, said) = job
    assert 10 <= len(before) < len(plan_units([str(inputs)]))
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())
    assert f"{len(before)} done before" in said
    n_log = 60 if (inputs / "robot.bag").exists() else 0
    assert len(table) == 53 + 12 + n_log and table.unit.nunique() == len(list(out.glob("part-*")))
    assert list(out.glob(".part-*")) == []
    assert main(["fleet", str(inputs), "--out", str(out), "--model", "fast"]) == 1  # another model
    assert main(["fleet", str(inputs), "--out", str(out)]) == 1  # masks no longer written


@pytestmark_ray
def test_ctrl_c_stops_the_job_and_keeps_what_is_done(
    local_ray, inputs, tmp_path, monkeypatch, capsys
):
    import glaredet.fleet.pipeline as pipeline

    out = tmp_path / "out.parquet"
    # SIGINT asks for a stop once the first input is done
    monkeypatch.setattr(pipeline, "requested", lambda: 2 if list(out.glob("part-*")) else None)
    files = [str(inputs / f"img{i:02d}.png") for i in range(4)]
    assert main(["fleet", *files, "--out", str(out), "--actors", "1"]) == 130
    assert "stopped by the user" in capsys.readouterr().err
    done = len(list(out.glob("part-*.parquet")))
    assert 1 <= done <= 4


def test_an_out_that_is_not_a_fleet_folder_is_refused(inputs, tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    assert main(["fleet", str(inputs / "img00.png"), "--out", str(other)]) == 1
    assert "not a fleet job's" in capsys.readouterr().err
    assert main(["fleet", str(inputs), "--out", str(tmp_path / "o"), "--stride", "0"]) == 2
