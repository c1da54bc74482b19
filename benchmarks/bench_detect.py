"""Latency of GlareDetector.detect on a 640x480 frame, split into its stages.

Stages: representations (resize + maps), network (torch forward + sigmoid), decision
(Otsu, floor, upsampling, regions). Median of 30 runs after 3 warm-ups. Run: ``make bench``.
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]

from glaredet import GlareDetector  # noqa: E402
from glaredet.decision import decide  # noqa: E402
from glaredet.preprocess import network_input  # noqa: E402
from glaredet.synthetic import example_scene  # noqa: E402


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(repeats: int = 30) -> dict:
    det = GlareDetector.from_pretrained()
    frame, _ = example_scene(640, 480, seed=1)
    stages: dict[str, list[float]] = {
        "representations": [],
        "network": [],
        "decision": [],
        "total": [],
    }
    for i in range(repeats + 3):
        t0 = time.perf_counter()
        x = torch.from_numpy(network_input(frame, det.config))[None]
        t1 = time.perf_counter()
        with torch.inference_mode():
            prob = torch.sigmoid(det.network(x))[0, 0].numpy()
        t2 = time.perf_counter()
        decide(prob, det.decision, out_size=(640, 480))
        t3 = time.perf_counter()
        if i >= 3:
            for k, v in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t3 - t0), strict=True):
                stages[k].append(v)
    med = {k: statistics.median(v) for k, v in stages.items()}
    print(
        f"GlareDetector.detect on 640x480, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, {cpu_model()}"
    )
    for k, v in med.items():
        print(f"  {k:<16} {v * 1000:7.2f} ms")
    print(f"  frames/s         {1 / med['total']:7.1f}")
    return {
        "frame": [640, 480],
        "threads": torch.get_num_threads(),
        "cpu": cpu_model(),
        "median_ms": {k: v * 1000 for k, v in med.items()},
        "fps": 1 / med["total"],
    }


if __name__ == "__main__":
    res = main()
    out = ROOT / "results" / "bench_detect.json"
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {out.relative_to(ROOT)}", file=sys.stderr)
