"""Channels-first (NCHW) against channels-last (NHWC) tensors, side by side in one run.

Training: for the networks of the ``default``, ``fast`` (= ``ablation-sep160``) and ``plain256``
recipes: one training step (forward, weighted cross-entropy + Dice, backward, AdamW step)
on a batch of the recipe's size and crop, 2 threads, the two memory layouts measured in
interleaved rounds from the same initial weights. Prints the median step times, their
ratio and how far the two layouts' outputs and gradients differ (float rounding only).
``TrainConfig.channels_last`` turns it on for a recipe.

Inference: the torch backend (``glaredet.backends.TorchBackend``, channels-last by
default) on each shipped model, the network alone on a 640x480 frame's network input,
both layouts in interleaved rounds, and the largest difference of their probabilities.
Run: ``make bench``.
"""

from __future__ import annotations

import copy
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from glaredet.backends import TorchBackend  # noqa: E402
from glaredet.detector import PRETRAINED  # noqa: E402
from glaredet.io import write_json  # noqa: E402
from glaredet.model import build_model  # noqa: E402
from glaredet.modelio import load_network, read_model_files  # noqa: E402
from glaredet.preprocess import network_input  # noqa: E402
from glaredet.synthetic import example_scene  # noqa: E402
from glaredet.training.loop import loss_of as _loss  # noqa: E402
from lab.recipes import recipe  # noqa: E402

# the separable 192-px network (the default before sep256), the fast one, the plain U-Net
RECIPES = ("sep192", "fast", "plain256")
ROUNDS = 12


def _step(net, opt, x, y, train) -> float:
    t0 = time.perf_counter()
    opt.zero_grad(set_to_none=True)
    loss = _loss(net(x), y, train)
    loss.backward()
    opt.step()
    return time.perf_counter() - t0


def _agreement(net_a, net_b, x, y, train) -> tuple[float, float]:
    """Max output difference and relative gradient norm difference, same weights."""
    out = []
    for net, xx in ((net_a, x), (net_b, x.contiguous(memory_format=torch.channels_last))):
        net.zero_grad(set_to_none=True)
        logits = net(xx)
        _loss(logits, y, train).backward()
        out.append((logits.detach(), [p.grad.clone() for p in net.parameters()]))
    (la, ga), (lb, gb) = out
    diff = float((la - lb).abs().max())
    num = sum(float(((p - q) ** 2).sum()) for p, q in zip(ga, gb, strict=True))
    den = sum(float((p**2).sum()) for p in ga)
    return diff, (num / den) ** 0.5


def main() -> dict:
    torch.set_num_threads(2)
    rows = {}
    for name in RECIPES:
        model, train = recipe(name)
        torch.manual_seed(0)
        nchw = build_model(model)
        nhwc = copy.deepcopy(nchw).to(memory_format=torch.channels_last)
        gen = torch.Generator().manual_seed(0)
        shape = (train.batch_size, sum(model.in_channels), train.crop, train.crop)
        x = torch.rand(shape, generator=gen)
        y = (torch.rand((train.batch_size, 1, train.crop, train.crop), generator=gen) > 0.8).float()
        out_diff, grad_diff = _agreement(nchw, nhwc, x, y, train)
        x_cl = x.contiguous(memory_format=torch.channels_last)
        opts = {
            "nchw": torch.optim.AdamW(nchw.parameters(), lr=1e-4),
            "nhwc": torch.optim.AdamW(nhwc.parameters(), lr=1e-4),
        }
        nchw.train()
        nhwc.train()
        times: dict[str, list[float]] = {"nchw": [], "nhwc": []}
        for r in range(ROUNDS + 1):
            a = _step(nchw, opts["nchw"], x, y, train)
            b = _step(nhwc, opts["nhwc"], x_cl, y, train)
            if r:  # the first round warms up
                times["nchw"].append(a)
                times["nhwc"].append(b)
        med = {k: statistics.median(v) for k, v in times.items()}
        rows[name] = {
            "batch": list(shape),
            "step_s": med,
            "speedup_channels_last": med["nchw"] / med["nhwc"],
            "max_output_difference": out_diff,
            "relative_gradient_difference": grad_diff,
        }
    print(f"training step, 2 threads, median of {ROUNDS} interleaved rounds")
    print("| recipe | batch | NCHW s | channels-last s | speed-up | output diff | grad diff |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for name, r in rows.items():
        b = "x".join(map(str, r["batch"]))
        print(
            f"| {name} | {b} | {r['step_s']['nchw']:.3f} | {r['step_s']['nhwc']:.3f} | "
            f"{r['speedup_channels_last']:.2f}x | {r['max_output_difference']:.1e} | "
            f"{r['relative_gradient_difference']:.1e} |"
        )
    infer = inference()
    print(f"torch backend, network on a 640x480 frame, 2 threads, median of {INFER_ROUNDS}")
    print("| model | NCHW ms | channels-last ms | speed-up | max probability diff |")
    print("|---|---:|---:|---:|---:|")
    for name, r in infer.items():
        print(
            f"| {name} | {r['ms']['nchw']:.1f} | {r['ms']['nhwc']:.1f} | "
            f"{r['speedup_channels_last']:.2f}x | {r['max_probability_difference']:.1e} |"
        )
    return {"threads": 2, "rounds": ROUNDS, "recipes": rows, "inference_640x480": infer}


INFER_ROUNDS = 30


def inference() -> dict[str, dict]:
    """Each shipped model's network in the torch backend, both layouts interleaved."""
    frame, _ = example_scene(640, 480, seed=1)
    rows = {}
    for name in PRETRAINED:
        files = read_model_files(ROOT / "src" / "glaredet" / "weights" / name)
        x = network_input(frame, files.model)
        backends = {
            "nchw": TorchBackend(load_network(files), channels_last=False),
            "nhwc": TorchBackend(load_network(files), channels_last=True),
        }
        probs = {k: b.probability(x) for k, b in backends.items()}  # also the warm-up
        times: dict[str, list[float]] = {k: [] for k in backends}
        for _ in range(INFER_ROUNDS):
            for k, b in backends.items():
                t0 = time.perf_counter()
                b.probability(x)
                times[k].append(time.perf_counter() - t0)
        ms = {k: statistics.median(v) * 1000 for k, v in times.items()}
        rows[name] = {
            "input": list(x.shape),
            "ms": ms,
            "speedup_channels_last": ms["nchw"] / ms["nhwc"],
            "max_probability_difference": float(np.max(np.abs(probs["nchw"] - probs["nhwc"]))),
        }
    return rows


if __name__ == "__main__":
    res = main()
    out = ROOT / "results" / "bench_layout.json"
    write_json(out, res)
    print(f"wrote {out.relative_to(ROOT)}")
