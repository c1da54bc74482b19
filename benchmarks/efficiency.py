"""What a network costs and what the CPU can do, for the efficiency benchmark.

- :func:`count_flops`: floating-point operations of one forward pass, counted by torch's
  ``FlopCounterMode`` (a multiply-add is 2; convolutions and matrix products are counted,
  elementwise operations are not, the usual convention); :func:`flops_by_part` the same
  per top-level part of the network (each encoder branch, the decoder);
- :func:`matmul_gflops`: this machine's single-precision matrix-multiply rate on the
  given threads, the ceiling a network's achieved rate is put against;
- :func:`random_model`: a network of a given config with seeded random weights, saved as a
  model folder (a network costs the same untrained as trained).
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

__all__ = ["count_flops", "flops_by_part", "matmul_gflops", "random_model"]


def random_model(out: Path, config: Any, onnx: bool = True) -> Path:
    """A :class:`glaredet.model.ModelConfig`'s network with weights seeded at 0, saved to
    ``out`` with the default decision, and its ONNX graph beside it unless ``onnx`` is
    False. Returns ``out``."""
    import torch

    from glaredet.decision import DecisionConfig
    from glaredet.model import build_model
    from glaredet.modelio import save_model
    from glaredet.onnxexport import export_onnx

    torch.manual_seed(0)
    save_model(out, build_model(config), DecisionConfig())
    if onnx:
        export_onnx(out)
    return out


def count_flops(network: Any, x: Any) -> int:
    """Operations of ``network(x)`` (``x``: a tensor of the network's input shape).

    >>> import torch
    >>> count_flops(torch.nn.Conv2d(3, 8, 3, padding=1, bias=False), torch.zeros(1, 3, 16, 16))
    110592
    """
    return int(_counted(network, x).get_total_flops())


def _counted(network: Any, x: Any) -> Any:
    """The ``FlopCounterMode`` that watched one ``network(x)`` without gradients."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        network(x)
    return counter


def flops_by_part(network: Any, x: Any) -> dict[str, int]:
    """Operations of ``network(x)`` per top-level child module of ``network`` (by its
    attribute name; a ``ModuleList``'s items as ``name.i``), in the order they were built;
    they sum to :func:`count_flops`'s total.

    >>> import torch
    >>> conv = torch.nn.Conv2d
    >>> net = torch.nn.Sequential(conv(3, 8, 1, bias=False), conv(8, 1, 1, bias=False))
    >>> flops_by_part(net, torch.zeros(1, 3, 4, 4))
    {'0': 768, '1': 256}
    """
    import torch

    counts = _counted(network, x).get_flop_counts()
    top = type(network).__name__
    parts: dict[str, int] = {}
    for name, child in network.named_children():
        names = (
            [f"{name}.{i}" for i in range(len(child))]
            if isinstance(child, torch.nn.ModuleList)
            else [name]
        )
        for n in names:
            parts[n] = int(sum(counts.get(f"{top}.{n}", {}).values()))
    return parts


def matmul_gflops(threads: int, n: int = 1024, repeats: int = 7) -> float:
    """Median GFLOP/s of an ``n x n`` float32 matrix product on ``threads`` threads."""
    import torch

    kept = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a, b = torch.randn(n, n), torch.randn(n, n)
        torch.mm(a, b)  # warm up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            torch.mm(a, b)
            times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(kept)
    return 2 * n**3 / statistics.median(times) / 1e9
