"""What each network costs and how much of the CPU it uses, in one interleaved run:
``make bench``.

For a 640x480 frame (``--frame WxH``: another size; ``make bench`` also runs 1920x1080,
where the decision's output-size work grows and the network's does not) and each of the
shipped models and a paper-sized U-Net (width 64, one
RGB branch, random weights, the default's input size):

- the network's operations per frame, counted (:func:`benchmarks.efficiency.count_flops`);
- this run's single-precision matrix-multiply rate on the same threads (the ceiling), and
  the network's achieved GFLOP/s on onnxruntime as a share of it;
- the frame's stages (representations, network, decision: median ms) and the decision's
  share of the frame;
- frames/s end to end (``detect``), as ratios to the paper-sized U-Net and to the
  learning-free V >= 240 threshold.

``--candidate RECIPE`` (repeatable) adds the network of a recipe that is not shipped, with
random weights (what a network of that shape costs: the same operations and network time
as trained; e.g. a student before it is trained), named ``RECIPE (untrained)``. Its random
map finds no glare, so its decision is the cheap one of a frame without glare: its
frames/s is an upper bound, and ``network_vs_paper_unet`` compares the networks alone.
``--model DIR`` (repeatable) adds a trained model folder that is not shipped (a config,
weights and its ``model.onnx``), named by its folder: its real map and decision, so its
frames/s is the one a user would see on this frame.

Each round measures the matrix rate and every model one after the other, so a slow phase
of the host slows all of them. Writes ``results/bench_efficiency.json``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.bench_speed import median_ms, paper_sized_model, stages  # noqa: E402
from benchmarks.efficiency import count_flops, matmul_gflops, random_model  # noqa: E402
from glaredet import GlareDetector  # noqa: E402
from glaredet.detector import PRETRAINED  # noqa: E402
from glaredet.io import write_json  # noqa: E402
from glaredet.modelio import load_network, read_model_files  # noqa: E402
from glaredet.preprocess import network_input, resize_long_side  # noqa: E402
from glaredet.representations import value_channel  # noqa: E402
from glaredet.synthetic import example_scene  # noqa: E402

PAPER = "paper-sized U-Net"
UNTRAINED = " (untrained)"  # the name's suffix of a --candidate


def flops_per_frame(folder: Path, frame: object) -> int:
    import torch

    net = load_network(read_model_files(folder)).eval()
    cfg = net.config
    x = network_input(resize_long_side(frame, cfg.input_size), cfg, resize=False)  # type: ignore[arg-type]
    return count_flops(net, torch.from_numpy(x)[None])  # (1, C, h, w)


def untrained_model(tmp: Path, name: str) -> Path:
    """A recipe's network (a shipped or lab recipe) with seeded random weights, saved and
    exported to ONNX under ``tmp``."""
    from lab.recipes import recipe

    return random_model(tmp / f"candidate-{Path(name).stem}", recipe(name)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frame", default="640x480", metavar="WxH", help="the frame's size")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_efficiency.json"))
    ap.add_argument(
        "--candidate",
        action="append",
        default=[],
        metavar="RECIPE",
        help="also a recipe's network with random weights (repeatable)",
    )
    ap.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="DIR",
        help="also a trained model folder with its model.onnx, named by the folder (repeatable)",
    )
    a = ap.parse_args()
    width, sep, height = a.frame.partition("x")
    if not (sep and width.isdigit() and height.isdigit()) or min(int(width), int(height)) < 1:
        ap.error(f"--frame {a.frame!r}: expected WIDTHxHEIGHT, e.g. 1920x1080")
    taken = {*PRETRAINED, PAPER, *(Path(c).stem + UNTRAINED for c in a.candidate)}
    for m in a.model:
        if Path(m).name in taken:
            ap.error(f"--model {m}: a model named {Path(m).name!r} is already in the run")
        taken.add(Path(m).name)
    frame = example_scene(int(width), int(height))[0]
    with tempfile.TemporaryDirectory() as tmp:
        from glaredet.detector import pretrained_dir

        folders = {n: pretrained_dir(n) for n in PRETRAINED}
        folders[PAPER] = paper_sized_model(
            Path(tmp), GlareDetector.from_pretrained().config.input_size
        )
        for c in a.candidate:
            folders[Path(c).stem + UNTRAINED] = untrained_model(Path(tmp), c)
        for m in a.model:
            folders[Path(m).name] = Path(m)
        dets = {n: GlareDetector.load(f, "onnxruntime", a.threads) for n, f in folders.items()}
        flops = {n: flops_per_frame(f, frame) for n, f in folders.items()}
        rate: list[float] = []
        seen: dict[str, dict[str, list[float]]] = {n: {} for n in dets}
        v240: list[float] = []
        for _ in range(a.rounds):
            rate.append(matmul_gflops(a.threads))
            for name, det in dets.items():
                got = stages(det, frame, a.repeats)
                got["frame"] = median_ms(lambda d=det: d.detect(frame), a.repeats)
                for k, v in got.items():
                    seen[name].setdefault(k, []).append(v)
            v240.append(median_ms(lambda: value_channel(frame) >= 240, a.repeats))
    ceiling = statistics.median(rate)
    v240_ms = statistics.median(v240)
    med = {n: {k: statistics.median(v) for k, v in s.items()} for n, s in seen.items()}
    rows = {}
    for name, m in med.items():
        achieved = flops[name] / (m["network"] / 1000) / 1e9
        rows[name] = {
            "gflop_per_frame": round(flops[name] / 1e9, 4),
            "ms": {k: round(v, 2) for k, v in m.items()},
            "achieved_gflops": round(achieved, 2),
            "share_of_matmul": round(achieved / ceiling, 4),
            "decision_share_of_frame": round(m["decision"] / m["frame"], 4),
            "fps": round(1000 / m["frame"], 2),
            "fps_vs_paper_unet": round(med[PAPER]["frame"] / m["frame"], 2),
            "fps_vs_v240": round(v240_ms / m["frame"], 4),
            "network_vs_paper_unet": round(med[PAPER]["network"] / m["network"], 2),
            "untrained": name.endswith(UNTRAINED),
        }
    print(f"matrix multiply, {a.threads} thread(s): {ceiling:.1f} GFLOP/s (median of {a.rounds})")
    print(f"V >= 240 threshold: {v240_ms:.2f} ms a frame")
    for name, r in rows.items():
        ms = r["ms"]
        print(
            f"{name:18s} {r['gflop_per_frame']:.3f} GFLOP/frame, "
            f"{r['achieved_gflops']:.1f} GFLOP/s ({100 * r['share_of_matmul']:.0f}% of matmul); "
            f"representations {ms['representations']} "
            f"+ network {ms['network']} + decision {ms['decision']} ms "
            f"(decision {100 * r['decision_share_of_frame']:.0f}% of {ms['frame']} ms); "
            f"{r['fps']} frames/s = {r['fps_vs_paper_unet']}x the paper U-Net, "
            f"{r['fps_vs_v240']}x V >= 240; network alone {r['network_vs_paper_unet']}x"
            + (" (untrained: no glare found, frames/s an upper bound)" if r["untrained"] else "")
        )
    write_json(a.out, {
        "frame": [int(width), int(height)], "threads": a.threads, "backend": "onnxruntime",
        "rounds": a.rounds, "matmul_gflops": [round(x, 2) for x in rate],
        "v240_ms": round(v240_ms, 3), "models": rows,
    })  # fmt: skip
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
