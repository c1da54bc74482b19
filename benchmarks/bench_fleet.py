"""Frames per second of ``glaredet fleet`` (Ray Data, 1 and 2 actors) against
``glaredet detect`` on the same frames: ``make bench``.

500 JPEG frames (640x480, the built-in sun scene) are written first. In one run, one
after the other: decoding alone (``read_image`` on every file: the decode cost a frame),
``glaredet detect DIR --jsonl`` (its thread pool), and ``glaredet fleet`` with 1 and 2
actors on a local Ray of this machine's CPUs (started once, its start timed apart). The
default model on onnxruntime; each fleet run includes its actors' start. Writes
``results/bench_fleet.json``; docs/DESIGN.md (Fleet) works the cluster scaling out from
these figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from glaredet.cli import main as cli  # noqa: E402
from glaredet.io import read_image, write_json  # noqa: E402
from glaredet.synthetic import sun_video  # noqa: E402


def make_frames(folder: Path, n: int) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, f in enumerate(sun_video(n, range(n // 4, 3 * n // 4), width=640, height=480)):
        p = folder / f"frame_{i:05d}.jpg"
        cv2.imwrite(str(p), np.ascontiguousarray(f[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 90])
        paths.append(p)
    return paths


def timed(fn: object, *args: object, **kwargs: object) -> float:
    t0 = time.perf_counter()
    fn(*args, **kwargs)  # type: ignore[operator]
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_fleet.json"))
    a = ap.parse_args()
    import ray

    from glaredet.fleet import detect_dataset

    cpus = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        paths = make_frames(t / "frames", a.frames)
        decode_s = timed(lambda: [read_image(p) for p in paths])
        rows: dict[str, dict[str, float]] = {}

        def detect() -> None:
            code = cli(["detect", str(t / "frames"), "--out", str(t / "d"), "--jsonl",
                        str(t / "d.jsonl"), "--backend", "onnxruntime", "--force"])  # fmt: skip
            assert code == 0

        s = timed(detect)
        rows["glaredet detect"] = {"seconds": s, "fps": a.frames / s}
        ray_s = timed(lambda: ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False))
        for actors in (1, 2):
            out = t / f"fleet{actors}.parquet"
            f = detect_dataset([str(t / "frames")], out, actors=actors)
            rows[f"glaredet fleet, {actors} actor(s)"] = {
                "seconds": f.seconds, "fps": a.frames / f.seconds, "steady_fps": f.steady_fps,
                "first_part_s": f.first_part_s,
            }  # fmt: skip
        ray.shutdown()
    base = rows["glaredet detect"]["fps"]
    print(f"decode alone: {1000 * decode_s / a.frames:.1f} ms a frame; Ray's start {ray_s:.1f} s")
    for name, r in rows.items():
        line = f"{name:28s} {r['fps']:6.1f} frames/s  {r['fps'] / base:.2f}x glaredet detect"
        if "steady_fps" in r:
            line += f"; after its first output ({r['first_part_s']:.1f} s): "
            line += f"{r['steady_fps']:.1f} frames/s, {r['steady_fps'] / base:.2f}x"
        print(line)
    write_json(a.out, {
        "frames": a.frames, "frame": [640, 480], "cpus": cpus, "model": "default",
        "backend": "onnxruntime", "decode_ms_per_frame": round(1000 * decode_s / a.frames, 2),
        "ray_start_s": round(ray_s, 2),
        "rows": {k: {kk: round(vv, 3) for kk, vv in v.items()} for k, v in rows.items()},
    })  # fmt: skip
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
