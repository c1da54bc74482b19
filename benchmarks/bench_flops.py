"""Where a network's operations go: counted per part (each encoder branch, the decoder),
for a 640x480 frame, at each recipe's input size or at the sizes asked for.

No timing: the counts are exact for a given network and input (torch's FLOP counter, as
:func:`benchmarks.efficiency.count_flops` counts them; a multiply-add is 2), so one run
on any machine gives the same table. It answers issue 51's budget question: what a
network of a recipe costs at another input size before anyone trains it, and how much of
that is the encoder, which no narrower decoder makes cheaper.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_flops.py [--recipe NAME ...]
[--sizes 192,224,256]`` (default: the shipped models at their own input sizes). Writes
``results/bench_flops.json``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))

from benchmarks.efficiency import flops_by_part  # noqa: E402
from glaredet.io import write_json  # noqa: E402
from glaredet.preprocess import network_input, resize_long_side  # noqa: E402
from glaredet.synthetic import example_scene  # noqa: E402

FRAME = (640, 480)  # width, height: issue 51's frame


def part_gflop(config: Any, frame: Any) -> dict[str, float]:
    """GFLOP of a :class:`glaredet.model.ModelConfig`'s network for ``frame ((H, W, 3)
    uint8)`` by part: ``"encoder <representation>"`` for each branch, ``"decoder"`` (the
    up-sampling, merges, context and head) and ``"total"``."""
    import torch

    from glaredet.model import build_model

    net = build_model(config).eval()
    x = network_input(resize_long_side(frame, config.input_size), config, resize=False)
    parts = flops_by_part(net, torch.from_numpy(x)[None])
    out: dict[str, float] = {}
    for i, name in enumerate(config.representations):
        out[f"encoder {name}"] = parts.pop(f"encoders.{i}") / 1e9
    out["decoder"] = sum(parts.values()) / 1e9
    out["total"] = sum(out.values())
    return {k: round(v, 4) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--recipe",
        action="append",
        default=[],
        metavar="NAME",
        help="a shipped or lab recipe (repeatable; default: default, fast)",
    )
    ap.add_argument(
        "--sizes",
        default="",
        metavar="N,N,...",
        help="input sizes (long side, px) to count each recipe at (default: its own)",
    )
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_flops.json"))
    a = ap.parse_args()
    try:
        sizes = [int(s) for s in a.sizes.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--sizes {a.sizes!r}: expected input sizes in pixels, e.g. 192,224,256")
    if any(s < 16 for s in sizes):
        ap.error(f"--sizes {a.sizes!r}: an input size is at least 16 px")
    from lab.recipes import recipe

    frame = example_scene(*FRAME)[0]
    rows = []
    for name in a.recipe or ["default", "fast"]:
        config = recipe(name)[0]
        for size in sizes or [config.input_size]:
            gflop = part_gflop(replace(config, input_size=size), frame)
            rows.append({"recipe": name, "input_size": size, "gflop": gflop})
            cells = ", ".join(f"{k} {v:.3f}" for k, v in gflop.items())
            print(f"{name:28s} {size:4d} px: {cells}")
    write_json(Path(a.out), {"frame": list(FRAME), "unit": "GFLOP a frame", "rows": rows})
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
