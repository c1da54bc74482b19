"""The efficiency benchmark's FLOP counter against counts worked out by hand."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) counts the operations")

from benchmarks.efficiency import count_flops, matmul_gflops  # noqa: E402
from glaredet.model import ModelConfig, build_model  # noqa: E402


@pytest.mark.parametrize(
    ("layer", "shape", "by_hand"),
    [  # Conv2d(in, out, k, ...), no bias: out x in/groups x k x k taps a pixel
        # out 8 x (in 3 x 3 x 3 taps) x 16 x 16 pixels, a multiply-add being 2 operations
        (torch.nn.Conv2d(3, 8, 3, padding=1, bias=False), (1, 3, 16, 16), 2 * 8 * 27 * 256),
        # depthwise: each of 8 channels sees its own 3 x 3 taps: 2 x 8 x 9 x 256
        (torch.nn.Conv2d(8, 8, 3, padding=1, groups=8, bias=False), (1, 8, 16, 16), 36864),
        # stride 2 halves each side: 2 x batch 2 x 4 x (4 x 9) x 8 x 8
        (torch.nn.Conv2d(4, 4, 3, stride=2, padding=1, bias=False), (2, 4, 16, 16), 36864),
        (torch.nn.Linear(10, 5, bias=False), (3, 10), 2 * 3 * 10 * 5),
    ],
)  # fmt: skip
def test_one_layer_is_counted_as_by_hand(layer, shape, by_hand):
    assert count_flops(layer, torch.zeros(shape)) == by_hand


def test_a_network_costs_in_proportion_to_its_pixels():
    cfg = ModelConfig(("rgb", "photometric"), width=4, depth=3, input_size=64)
    net, c = build_model(cfg), sum(cfg.in_channels)
    small = count_flops(net, torch.zeros(1, c, 32, 32))
    large = count_flops(net, torch.zeros(1, c, 64, 64))
    assert small > 0 and large == 4 * small


def test_the_matrix_rate_is_a_rate():
    assert 0.1 < matmul_gflops(1, n=256, repeats=3) < 10_000
