"""Frames per second of glaredet, side by side in one run: ``make bench``.

For 640x480 and 1280x720 frames: median end-to-end latency of ``GlareDetector.detect``
(representations + network + decision; the frame is already decoded) for the shipped
``default`` and ``fast`` models on both backends, for a paper-sized U-Net (width 64, one RGB
branch, 31 M parameters, random weights, default's input size) on both backends, and for
the learning-free V >= 240 threshold. Also the default model's latency split into stages,
and the peak memory (max RSS of a fresh process) of detecting a 5184x3456 image.

Writes ``results/bench.json`` and ``results/bench.md``, the Markdown table the README shows.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from glaredet import GlareDetector  # noqa: E402
from glaredet.decision import decide  # noqa: E402
from glaredet.preprocess import network_input, resize_long_side  # noqa: E402
from glaredet.representations import value_channel  # noqa: E402
from glaredet.synthetic import example_scene  # noqa: E402

SIZES = ((640, 480), (1280, 720))
BACKENDS = ("onnxruntime", "torch")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1000


def paper_sized_model(tmp: Path, input_size: int) -> Path:
    """A width-64 single-RGB-branch U-Net (the paper's size) with random weights."""
    import torch

    from glaredet.decision import DecisionConfig
    from glaredet.model import ModelConfig, build_model
    from glaredet.modelio import save_model
    from glaredet.onnxexport import export_onnx

    torch.manual_seed(0)
    cfg = ModelConfig(representations=("rgb",), width=64, depth=4, input_size=input_size)
    out = tmp / "paper_unet"
    save_model(out, build_model(cfg), DecisionConfig())
    export_onnx(out)
    return out


def stages(det: GlareDetector, frame: np.ndarray, repeats: int) -> dict[str, float]:
    """Median ms of: representations (resize + maps), network, decision."""
    cfg = det.config
    small = resize_long_side(frame, cfg.input_size)
    x = network_input(small, cfg, resize=False)
    prob = det.backend.probability(x)
    h, w = frame.shape[:2]
    return {
        "representations": median_ms(
            lambda: network_input(resize_long_side(frame, cfg.input_size), cfg, resize=False),
            repeats,
        ),
        "network": median_ms(lambda: det.backend.probability(x), repeats),
        "decision": median_ms(lambda: decide(prob, det.decision, (w, h), image=small), repeats),
    }


PEAK_SCRIPT = """
import resource, sys
from glaredet import GlareDetector
from glaredet.synthetic import example_scene
det = GlareDetector.from_pretrained(sys.argv[1], backend=sys.argv[2], threads=2)
image, _ = example_scene(5184, 3456, seed=2)
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
r = det.detect(image)
assert r.mask.shape == (3456, 5184)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(before / 1024, peak / 1024)
"""


def peak_memory(name: str, backend: str) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, "-c", PEAK_SCRIPT, name, backend],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return {"before_detect_mb": float(out[0]), "peak_mb": float(out[1])}


def main(repeats: int, threads: int) -> dict[str, Any]:
    frames = {f"{w}x{h}": example_scene(w, h, seed=1)[0] for w, h in SIZES}
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        paper_dir = paper_sized_model(Path(tmp), GlareDetector.from_pretrained().config.input_size)
        models: dict[str, Callable[[str], GlareDetector]] = {
            "default": lambda b: GlareDetector.from_pretrained("default", b, threads),
            "fast": lambda b: GlareDetector.from_pretrained("fast", b, threads),
            "paper-sized U-Net": lambda b: GlareDetector.load(paper_dir, b, threads),
        }
        for backend in BACKENDS:
            for name, make in models.items():
                det = make(backend)
                n = max(5, repeats // 6) if name.startswith("paper") else repeats
                for size, frame in frames.items():
                    ms = median_ms(lambda d=det, f=frame: d.detect(f), n)
                    rows.append({"model": name, "backend": backend, "frame": size, "median_ms": ms})
                    print(f"  {name:<18} {backend:<12} {size:<9} {ms:8.2f} ms", flush=True)
    for size, frame in frames.items():
        ms = median_ms(lambda f=frame: value_channel(f) >= 240, repeats)
        rows.append(
            {"model": "V >= 240 threshold", "backend": "numpy", "frame": size, "median_ms": ms}
        )
    for r in rows:
        r["fps"] = 1000.0 / r["median_ms"]

    def fps(model: str, backend: str, size: str) -> float:
        return next(
            r["fps"]
            for r in rows
            if r["model"] == model and r["backend"] == backend and r["frame"] == size
        )

    ratios = {
        f"{m} / paper-sized U-Net, {b}, {s}": fps(m, b, s) / fps("paper-sized U-Net", b, s)
        for m in ("default", "fast")
        for b in BACKENDS
        for s in frames
    }
    ratios.update(
        {
            f"onnxruntime / torch, {m}, {s}": fps(m, "onnxruntime", s) / fps(m, "torch", s)
            for m in ("default", "fast")
            for s in frames
        }
    )
    det = GlareDetector.from_pretrained("default", "onnxruntime", threads)
    split = stages(det, frames["640x480"], repeats)
    memory = {f"{n}, onnxruntime": peak_memory(n, "onnxruntime") for n in ("default", "fast")}
    return {
        "cpu": cpu_model(),
        "cores": __import__("os").cpu_count(),
        "threads": threads,
        "repeats": repeats,
        "rows": rows,
        "ratios": ratios,
        "default_onnxruntime_640x480_stages_ms": split,
        "peak_memory_5184x3456": memory,
    }


def markdown(res: dict[str, Any]) -> str:
    sizes = [f"{w}x{h}" for w, h in SIZES]
    lines = [
        f"CPU: {res['cpu']}, {res['threads']} threads; median of {res['repeats']} frames "
        "(paper-sized U-Net: fewer), decode excluded.",
        "",
        "| model | backend | " + " | ".join(f"{s} ms | {s} fps" for s in sizes) + " |",
        "|---|---|" + "---:|---:|" * len(sizes),
    ]
    keys = []
    for r in res["rows"]:
        k = (r["model"], r["backend"])
        if k not in keys:
            keys.append(k)
    for m, b in keys:
        cells = []
        for s in sizes:
            r = next(r for r in res["rows"] if (r["model"], r["backend"], r["frame"]) == (m, b, s))
            cells.append(f"{r['median_ms']:.1f} | {r['fps']:.0f}")
        lines.append(f"| {m} | {b} | " + " | ".join(cells) + " |")
    lines += ["", "| ratio (frames/s) | value |", "|---|---:|"]
    lines += [f"| {k} | {v:.1f}x |" for k, v in res["ratios"].items()]
    st = res["default_onnxruntime_640x480_stages_ms"]
    lines += [
        "",
        "default on onnxruntime, 640x480, by stage: "
        + ", ".join(f"{k} {v:.1f} ms" for k, v in st.items()),
    ]
    for k, v in res["peak_memory_5184x3456"].items():
        lines.append(
            f"5184x3456 image, {k}: peak memory {v['peak_mb']:.0f} MB "
            f"({v['before_detect_mb']:.0f} MB before detect)"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=60)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "bench.json"))
    a = ap.parse_args()
    result = main(a.repeats, a.threads)
    Path(a.out).write_text(json.dumps(result, indent=1) + "\n")
    table = markdown(result)
    Path(a.out).with_suffix(".md").write_text(table + "\n")
    print(table)
    print(f"wrote {a.out}", file=sys.stderr)
