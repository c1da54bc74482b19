"""The lean inference path, measured choice by choice in one interleaved run:
``make bench``.

For each shipped model, on 640x480 frames (generated scenes; no dataset needed):

- **onnxruntime session options**: the shipped ones (``glaredet.backends.OnnxBackend``:
  all graph optimizations, the memory arena and pattern on, idle threads sleeping instead
  of spinning, 2 threads)
  against one change at a time (1 thread, no arena, no spinning, "extended" instead of
  all optimizations), and an **int8** copy of the network (static QDQ quantization,
  calibrated on generated scenes) for its speed and its masks' IoU against float:
  the network alone and whole frames (resize, representations, network, decision), each
  variant timed in blocks of consecutive calls, the variants taking turns block by block
  (:func:`in_blocks`: a spinning session would slow whichever ran after it), so a slow
  phase of the host slows all.
- **the decision** at network scale (``glaredet.decision.decide``) against the earlier
  path at the frame's size (``lab.studies.network_scale.decide_at_output_size``), at
  640x480 and 1920x1080, with the whole frame's time (``detect``) beside it.

Writes ``results/bench_lean.json``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from glaredet import GlareDetector  # noqa: E402
from glaredet.backends import pad_to_multiple  # noqa: E402
from glaredet.decision import decide  # noqa: E402
from glaredet.detector import PRETRAINED, pretrained_dir  # noqa: E402
from glaredet.io import write_json  # noqa: E402
from glaredet.preprocess import network_input, resize_long_side  # noqa: E402
from glaredet.synthetic import GLARE_FREE_KINDS, example_scene, glare_free_scene  # noqa: E402
from lab.studies.network_scale import decide_at_output_size  # noqa: E402

# one change at a time from the shipped session options
OPTION_VARIANTS: dict[str, dict[str, Any]] = {
    "shipped": {},
    "1 thread": {"threads": 1},
    "no memory arena": {"arena": False},
    "spinning": {"spin": "1"},
    "extended optimization": {"level": "extended"},
}


def session(
    path: Path, threads: int = 2, arena: bool = True, spin: str = "0", level: str = "all"
) -> Any:
    import onnxruntime as ort

    o = ort.SessionOptions()
    o.log_severity_level = 3
    o.graph_optimization_level = (
        ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        if level == "all"
        else ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    )
    o.inter_op_num_threads = 1
    o.intra_op_num_threads = threads
    o.enable_cpu_mem_arena = arena
    o.add_session_config_entry("session.intra_op.allow_spinning", spin)
    return ort.InferenceSession(str(path), o, providers=["CPUExecutionProvider"])


def scenes(n: int) -> list[np.ndarray]:
    """``n`` generated 640x480 frames, with glare and without."""
    out = [example_scene(640, 480, seed=s)[0] for s in range(n)]
    out += [glare_free_scene(k, 640, 480, seed=s) for s in range(2) for k in GLARE_FREE_KINDS]
    return out


def int8_copy(float_onnx: Path, out: Path, inputs: list[np.ndarray], name: str) -> Path:
    """The network quantized to int8 (QDQ, per-channel weights, uint8 activations),
    calibrated on ``inputs``."""
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.items = iter([{name: x} for x in inputs])

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self.items, None)

    pre = out.with_suffix(".pre.onnx")
    quant_pre_process(str(float_onnx), str(pre), skip_symbolic_shape=True)
    quantize_static(
        str(pre), str(out), Reader(), quant_format=QuantFormat.QDQ,
        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, per_channel=True,
    )  # fmt: skip
    return out


def interleaved(
    calls: dict[str, Callable[[], object]], rounds: int, repeats: int
) -> dict[str, float]:
    """Median ms of each call, the calls alternating one by one."""
    for fn in calls.values():
        fn()
    seen: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(rounds * repeats):
        for k, fn in calls.items():
            t = time.perf_counter()
            fn()
            seen[k].append((time.perf_counter() - t) * 1000)
    return {k: statistics.median(v) for k, v in seen.items()}


# the pause before each block, so that the threads of the block before have gone to sleep
BLOCK_PAUSE_S = 0.05


def in_blocks(
    calls: dict[str, Callable[[], object]], rounds: int, repeats: int
) -> dict[str, float]:
    """Median ms of each call, run ``repeats`` times in a row per round, the calls taking
    turns round by round. Sessions whose idle threads spin must not be timed one call
    each in turn: their spinning slows whichever session runs next; in a block, each runs
    as a detector alone in its process would, one frame after another."""
    for fn in calls.values():
        fn()
    seen: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(rounds):
        for k, fn in calls.items():
            time.sleep(BLOCK_PAUSE_S)
            for _ in range(repeats):
                t = time.perf_counter()
                fn()
                seen[k].append((time.perf_counter() - t) * 1000)
    return {k: statistics.median(v) for k, v in seen.items()}


def frame_with(
    sess: Any, input_name: str, det: GlareDetector, frame: np.ndarray
) -> Callable[[], object]:
    """One whole 640x480 frame on ``sess``: resize, representations, network, decision."""
    cfg = det.config
    h, w = frame.shape[:2]

    def run() -> object:
        small = resize_long_side(frame, cfg.input_size)
        x = pad_to_multiple(network_input(small, cfg, resize=False), 2**cfg.depth)[None]
        prob = sess.run(None, {input_name: x})[0][0, 0, : small.shape[0], : small.shape[1]]
        return decide(prob, det.decision, (w, h), image=small)

    return run


def iou(a: np.ndarray, b: np.ndarray) -> float | None:
    union = np.count_nonzero(a | b)
    return None if union == 0 else np.count_nonzero(a & b) / union


def bench_sessions(name: str, tmp: Path, a: argparse.Namespace) -> dict[str, Any]:
    """The session options and int8 for one shipped model."""
    from glaredet.onnxexport import export_onnx

    det = GlareDetector.from_pretrained(name, "onnxruntime")
    cfg = det.config
    frames = scenes(4)
    smalls = [resize_long_side(f, cfg.input_size) for f in frames]
    xs = [pad_to_multiple(network_input(s, cfg, resize=False), 2**cfg.depth)[None] for s in smalls]
    onnx = tmp / f"{name}.onnx"
    export_onnx(pretrained_dir(name), onnx)  # self-contained (the shipped one reads the weights)
    sessions = {k: session(onnx, **kw) for k, kw in OPTION_VARIANTS.items()}
    input_name = sessions["shipped"].get_inputs()[0].name
    sessions["int8"] = session(int8_copy(onnx, tmp / f"{name}.int8.onnx", xs, input_name))
    x = xs[0]
    ms = in_blocks(
        {k: (lambda s=s: s.run(None, {input_name: x})) for k, s in sessions.items()},
        a.rounds, a.repeats,
    )  # fmt: skip
    frame_ms = in_blocks(
        {k: frame_with(s, input_name, det, frames[0]) for k, s in sessions.items()},
        a.rounds, a.repeats,
    )  # fmt: skip
    ious = []
    for s, xi in zip(smalls, xs, strict=True):
        h, w = s.shape[:2]
        maps = [
            sessions[k].run(None, {input_name: xi})[0][0, 0, :h, :w] for k in ("shipped", "int8")
        ]
        found = [decide(m, det.decision, image=s, with_regions=False).mask for m in maps]
        ious.append(iou(*found))
    kept = [v for v in ious if v is not None]
    return {
        "network_ms": {k: round(v, 2) for k, v in ms.items()},
        "speed_vs_shipped": {k: round(ms["shipped"] / v, 3) for k, v in ms.items()},
        "frame_ms": {k: round(v, 2) for k, v in frame_ms.items()},
        "frame_speed_vs_shipped": {
            k: round(frame_ms["shipped"] / v, 3) for k, v in frame_ms.items()
        },
        "int8_mask_iou": {
            "frames_with_glare_in_either": len(kept),
            "mean": round(float(np.mean(kept)), 4) if kept else None,
            "min": round(float(np.min(kept)), 4) if kept else None,
        },
    }


def decision_calls(det: GlareDetector, w: int, h: int) -> dict[str, Callable[[], object]]:
    """The two decisions of one generated ``w x h`` frame, and the whole frame."""
    frame = example_scene(w, h, seed=1)[0]
    small = resize_long_side(frame, det.config.input_size)
    prob = det.probability(frame)
    return {
        "network scale": lambda: decide(prob, det.decision, (w, h), image=small),
        "frame size (before)": lambda: decide_at_output_size(prob, det.decision, (w, h), small),
        "frame": lambda: det.detect(frame),
    }


def bench_decision(name: str, a: argparse.Namespace) -> dict[str, Any]:
    """The decision at network scale against the earlier path, at two frame sizes."""
    det = GlareDetector.from_pretrained(name, "onnxruntime", threads=2)
    out = {}
    for w, h in ((640, 480), (1920, 1080)):
        ms = interleaved(decision_calls(det, w, h), a.rounds, a.repeats)
        now, before, frame_ms = ms["network scale"], ms["frame size (before)"], ms["frame"]
        out[f"{w}x{h}"] = {
            "decision_ms": round(now, 3),
            "decision_before_ms": round(before, 3),
            "decision_speedup": round(before / now, 2),
            "frame_ms": round(frame_ms, 2),
            "decision_share_of_frame": round(now / frame_ms, 4),
            "decision_share_before": round(before / (frame_ms - now + before), 4),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_lean.json"))
    a = ap.parse_args()
    res: dict[str, Any] = {"frame": [640, 480], "threads": 2, "models": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name in PRETRAINED:
            r = bench_sessions(name, Path(tmp), a)
            r["decision"] = bench_decision(name, a)
            res["models"][name] = r
            print(f"{name}: network ms {r['network_ms']}")
            print(f"{name}: speed against the shipped options {r['speed_vs_shipped']}")
            print(f"{name}: whole frames, ms {r['frame_ms']}")
            print(f"{name}: whole frames against the shipped options {r['frame_speed_vs_shipped']}")
            print(f"{name}: int8 masks against float, IoU {r['int8_mask_iou']}")
            for size, d in r["decision"].items():
                print(f"{name} {size}: decision {d}")
    write_json(a.out, res)
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
