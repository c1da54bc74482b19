"""Frames per second of ``glaredet video`` on a 640x480 synthetic video: ``make bench``.

The whole pipeline of the command: decode (OpenCV), detect, smooth, annotate, encode the
output video and write the STATUS lines. A 120-frame MJPG video of the built-in sun scene
is made first. Prints frames/s for the shipped models on onnxruntime; writes
``results/bench_video.json``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from glaredet import GlareDetector  # noqa: E402
from glaredet.io import write_json  # noqa: E402
from glaredet.synthetic import sun_video  # noqa: E402
from glaredet.video import run_video  # noqa: E402


def make_video(path: Path, n: int) -> Path:
    frames = sun_video(n, range(n // 4, 3 * n // 4), width=640, height=480)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (640, 480))
    for f in frames:
        vw.write(np.ascontiguousarray(f[..., ::-1]))
    vw.release()
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_video.json"))
    a = ap.parse_args()
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        src = make_video(Path(tmp) / "in.avi", a.frames)
        for name in ("default", "fast"):
            det = GlareDetector.from_pretrained(name, "onnxruntime", a.threads)
            run_video(det, str(src), max_frames=5)  # warm up
            s = run_video(
                det, str(src), out=Path(tmp) / f"{name}.mp4", jsonl=Path(tmp) / f"{name}.jsonl"
            )
            rows[name] = {"frames": s.frames, "seconds": s.seconds, "fps": s.fps}
            print(f"glaredet video, 640x480, {name} on onnxruntime: {s.fps:.1f} frames/s")
    res = {"frame": [640, 480], "threads": a.threads, "backend": "onnxruntime", "rows": rows}
    write_json(a.out, res)
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
