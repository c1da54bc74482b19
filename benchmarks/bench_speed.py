"""Frames per second of glaredet, side by side in one run: ``make bench``.

For 640x480 and 1280x720 frames: median end-to-end latency of ``GlareDetector.detect``
(representations + network + decision; the frame is already decoded) for each shipped
model (``glaredet.detector.PRETRAINED``) on both backends, for a paper-sized U-Net (width
64, one RGB branch, 31 M parameters, random weights, default's input size) on both
backends, and for the learning-free V >= 240 threshold. Also each shipped model's latency
split into stages, and the peak memory (max RSS of a fresh process) of detecting a
5184x3456 image.

Writes ``results/bench.json`` and ``results/bench.md``, the Markdown table docs/RESULTS.md draws on.
``--extra NAME=DIR`` measures a trained model folder beside them (a recipe not shipped, e.g.
a fold model under ``runs/``), with its frames per second as a ratio to ``default``'s:
``python benchmarks/bench_speed.py --out results/bench_lite0.json --extra
lite0=runs/cv_default/default-r256-lite0/rgb+photometric/fold_0``.
"""

from __future__ import annotations

import argparse
import os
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
sys.path.insert(0, str(ROOT))  # benchmarks.efficiency, whatever the working folder

from glaredet import GlareDetector  # noqa: E402
from glaredet.decision import decide  # noqa: E402
from glaredet.detector import PRETRAINED  # noqa: E402
from glaredet.io import atomic_open, write_json  # noqa: E402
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


def timed(fn: Callable[[], object], n: int) -> list[float]:
    """Seconds of each of ``n`` calls of ``fn``."""
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    return statistics.median(timed(fn, repeats)) * 1000


def paper_sized_model(tmp: Path, input_size: int) -> Path:
    """A width-64 single-RGB-branch U-Net (the paper's size) with random weights."""
    from benchmarks.efficiency import random_model
    from glaredet.model import ModelConfig

    cfg = ModelConfig(representations=("rgb",), width=64, depth=4, input_size=input_size)
    return random_model(tmp / "paper_unet", cfg)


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
import sys
import numpy as np
from glaredet import GlareDetector
def hwm():  # peak resident memory of this process, MB (reset by exec, unlike ru_maxrss)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
det = GlareDetector.from_pretrained(sys.argv[1], backend=sys.argv[2], threads=2)
image = np.load(sys.argv[3])
before = hwm()
r = det.detect(image)
assert r.mask.shape == (3456, 5184)
print(before, hwm())
"""


def peak_memory(name: str, backend: str) -> dict[str, float]:
    """Max RSS of a fresh process that loads the model and a 5184x3456 image (an .npy made
    here, so that making the synthetic scene does not count), then detects."""
    with tempfile.TemporaryDirectory() as tmp:
        npy = Path(tmp) / "big.npy"
        np.save(npy, example_scene(5184, 3456, seed=2)[0])
        out = subprocess.run(
            [sys.executable, "-c", PEAK_SCRIPT, name, backend, str(npy)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
    return {"before_detect_mb": float(out[0]), "peak_mb": float(out[1])}


def main(
    repeats: int, threads: int, rounds: int = 40, extra: dict[str, Path] | None = None
) -> dict[str, Any]:
    """All configurations measured round-robin: ``rounds`` short bursts of ``repeats / rounds``
    frames each, interleaved, so that a noisy neighbour on a shared machine slows every
    configuration alike; the median is over all frames of all bursts. ``extra``: model
    folders by name, measured beside the shipped models."""
    extra = extra or {}
    frames = {f"{w}x{h}": example_scene(w, h, seed=1)[0] for w, h in SIZES}
    times: dict[tuple[str, str, str], list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        paper_dir = paper_sized_model(Path(tmp), GlareDetector.from_pretrained().config.input_size)
        dets: dict[tuple[str, str], Any] = {}
        for backend in BACKENDS:
            for m in PRETRAINED:
                dets[(m, backend)] = GlareDetector.from_pretrained(m, backend, threads)
            dets[("paper-sized U-Net", backend)] = GlareDetector.load(paper_dir, backend, threads)
            for name, path in extra.items():
                dets[(name, backend)] = GlareDetector.load(path, backend, threads)
        for r in range(rounds):
            for (name, backend), det in dets.items():
                n = max(1, repeats // rounds)
                if name.startswith("paper"):
                    n = max(1, n // 6)
                for size, frame in frames.items():
                    ts = burst(lambda d=det, f=frame: d.detect(f), n)
                    times.setdefault((name, backend, size), []).extend(ts)
            for size, frame in frames.items():
                ts = burst(lambda f=frame: value_channel(f) >= 240, max(1, repeats // rounds))
                times.setdefault(("V >= 240 threshold", "numpy", size), []).extend(ts)
            print(f"  round {r + 1}/{rounds} done", flush=True)
        split = {
            m: stages(dets[(m, "onnxruntime")], frames["640x480"], repeats) for m in PRETRAINED
        }
    rows: list[dict[str, Any]] = []
    for (name, backend, size), ts in times.items():
        ms = statistics.median(ts) * 1000
        rows.append(
            {"model": name, "backend": backend, "frame": size, "median_ms": ms, "frames": len(ts)}
        )
        print(f"  {name:<18} {backend:<12} {size:<9} {ms:8.2f} ms", flush=True)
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
        for m in PRETRAINED
        for b in BACKENDS
        for s in frames
    }
    ratios.update(
        {
            f"onnxruntime / torch, {m}, {s}": fps(m, "onnxruntime", s) / fps(m, "torch", s)
            for m in PRETRAINED
            for s in frames
        }
    )
    ratios.update(
        {
            f"{n} / default, {b}, {s}": fps(n, b, s) / fps("default", b, s)
            for n in extra
            for b in BACKENDS
            for s in frames
        }
    )
    memory = {f"{n}, onnxruntime": peak_memory(n, "onnxruntime") for n in PRETRAINED}
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "threads": threads,
        "repeats": repeats,
        "extra": {n: str(p) for n, p in extra.items()},
        "rounds": rounds,
        "rows": rows,
        "ratios": ratios,
        "onnxruntime_640x480_stages_ms": split,
        "peak_memory_5184x3456": memory,
    }


def burst(fn: Callable[[], object], n: int) -> list[float]:
    """Seconds of each of ``n`` calls, after a pause (worker threads of the previous
    configuration stop spinning) and one warm-up call."""
    time.sleep(0.1)
    fn()
    return timed(fn, n)


def markdown(res: dict[str, Any]) -> str:
    sizes = [f"{w}x{h}" for w, h in SIZES]
    lines = [
        f"CPU: {res['cpu']}, {res['threads']} threads; median over {res['repeats']} frames in "
        f"{res['rounds']} interleaved rounds (paper-sized U-Net: fewer), decode excluded.",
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
    lines.append("")
    for m, st in res["onnxruntime_640x480_stages_ms"].items():
        lines.append(
            f"{m} on onnxruntime, 640x480, by stage: "
            + ", ".join(f"{k} {v:.1f} ms" for k, v in st.items())
        )
    for k, v in res["peak_memory_5184x3456"].items():
        lines.append(
            f"5184x3456 image, {k}: peak memory {v['peak_mb']:.0f} MB "
            f"({v['before_detect_mb']:.0f} MB with the model and the decoded image loaded)"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "bench.json"))
    ap.add_argument(
        "--extra",
        nargs="+",
        default=[],
        metavar="NAME=DIR",
        help="trained model folders measured beside the shipped models",
    )
    a = ap.parse_args()
    extra = {}
    for item in a.extra:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            ap.error(f"--extra takes NAME=DIR, got {item!r}")
        extra[name] = Path(path)
    result = main(a.repeats, a.threads, extra=extra)
    write_json(a.out, result)
    table = markdown(result)
    with atomic_open(Path(a.out).with_suffix(".md"), "w") as fh:
        fh.write(table + "\n")
    print(table)
    print(f"wrote {a.out}", file=sys.stderr)
