"""Frames per second of ``glaredet bag`` against ``glaredet video`` on the same frames:
``make bench``.

The same 640x480 frames of the built-in sun scene, three ways: an MJPG video (what
``glaredet video`` reads), an MCAP log of JPEG ``CompressedImage`` messages, and an MCAP
log of raw ``rgb8`` ``Image`` messages. Each round runs the three one after the other
(interleaved, so a slow phase of the host slows all three), with the shipped default model
on onnxruntime: the video writes its STATUS lines, the bag its status and mask topics.
Prints each one's frames/s and the bag's ratio to the video in the same round; writes
``results/bench_bag.json``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.bench_video import make_video  # noqa: E402
from glaredet import GlareDetector  # noqa: E402
from glaredet.io import write_json  # noqa: E402
from glaredet.rosbag import run_bag  # noqa: E402
from glaredet.synthetic import sun_video  # noqa: E402
from glaredet.video import run_video  # noqa: E402
from tests.robot_logs import compressed_message, jpeg_bytes, raw_message  # noqa: E402


def make_log(path: Path, n: int, compressed: bool) -> Path:
    """An MCAP file of ``n`` 640x480 frames at 30 Hz on ``/cam``."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    kind = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    folder = path.with_suffix("")
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        con = w.add_connection("/cam", kind, typestore=store)
        for i, f in enumerate(sun_video(n, range(n // 4, 3 * n // 4), width=640, height=480)):
            ns = 10**18 + i * 10**9 // 30
            if compressed:
                msg = compressed_message(store, False, ns, jpeg_bytes(f))
            else:
                msg = raw_message(store, False, ns, f)
            w.write(con, ns, store.serialize_cdr(msg, kind))
    next(folder.glob("*.mcap")).rename(path)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_bag.json"))
    a = ap.parse_args()
    det = GlareDetector.from_pretrained("default", "onnxruntime", a.threads)
    fps: dict[str, list[float]] = {"video (MJPG)": [], "bag (JPEG)": [], "bag (rgb8)": []}
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        video = make_video(t / "in.avi", a.frames)
        logs = {
            "bag (JPEG)": make_log(t / "j.mcap", a.frames, True),
            "bag (rgb8)": make_log(t / "r.mcap", a.frames, False),
        }
        run_video(det, str(video), max_frames=5)  # warm up
        for r in range(a.rounds):
            t0 = time.perf_counter()
            s = run_video(det, str(video), jsonl=t / f"v{r}.jsonl")
            fps["video (MJPG)"].append(s.frames / (time.perf_counter() - t0))
            for name, log in logs.items():
                t0 = time.perf_counter()
                b = run_bag(det, log, t / f"{name[5:9]}{r}.mcap", ["/cam"])
                fps[name].append(b.topics["/cam"].frames / (time.perf_counter() - t0))
    ratios = {
        name: [b / v for b, v in zip(fps[name], fps["video (MJPG)"], strict=True)] for name in logs
    }
    for name, values in fps.items():
        line = f"{name:14s} {statistics.median(values):6.1f} frames/s"
        if name in ratios:
            line += f"   {statistics.median(ratios[name]):.2f}x the video's, same rounds"
        print(line)
    write_json(
        a.out,
        {
            "frame": [640, 480],
            "frames": a.frames,
            "rounds": a.rounds,
            "threads": a.threads,
            "model": "default",
            "backend": "onnxruntime",
            "fps": {k: [round(x, 2) for x in v] for k, v in fps.items()},
            "median_ratio_to_video": {k: round(statistics.median(v), 3) for k, v in ratios.items()},
        },
    )
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
