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


def test_the_parts_of_a_network_sum_to_its_count():
    """Each branch's encoder and the decoder are counted apart, and nothing is lost."""
    from benchmarks.efficiency import flops_by_part

    cfg = ModelConfig(("rgb", "photometric"), width=4, depth=3, input_size=64)
    net, x = build_model(cfg), torch.zeros(1, sum(cfg.in_channels), 32, 48)
    parts = flops_by_part(net, x)
    assert list(parts)[:2] == ["encoders.0", "encoders.1"] and "head" in parts
    assert all(v > 0 for v in parts.values())
    assert sum(parts.values()) == count_flops(net, x)


def test_the_flop_table_splits_a_recipe_into_encoders_and_decoder():
    from benchmarks.bench_flops import part_gflop
    from glaredet.synthetic import example_scene

    cfg = ModelConfig(("rgb", "photometric"), width=4, depth=3, input_size=64)
    frame = example_scene(64, 48)[0]
    got = part_gflop(cfg, frame)
    assert list(got) == ["encoder rgb", "encoder photometric", "decoder", "total"]
    assert got["total"] == pytest.approx(sum(v for k, v in got.items() if k != "total"), abs=2e-4)
    # a 64-px input of a 64x48 frame is the frame itself: the network's count of it
    from glaredet.preprocess import network_input

    x = torch.from_numpy(network_input(frame, cfg, resize=False))[None]
    assert got["total"] == pytest.approx(count_flops(build_model(cfg), x) / 1e9, abs=2e-4)
