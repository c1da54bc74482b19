"""EfficientNet-Lite0's block layout, torch-free (:mod:`glaredet.modelconfig` checks a
config against it without importing torch; :mod:`glaredet.backbone` builds from it).

A lite0 encoder keeps the first ``n`` of the blocks below (``ModelConfig.encoder_blocks``);
the stride after its last block sets the U-Net's ``depth``: 11 blocks (the default) end at
stride 16 with 112 channels, 8 at stride 16 with 80, 5 at stride 8 with 40. A slimmer
one keeps a share of each block's expanded channels (``ModelConfig.encoder_expand``,
:func:`lite0_mid`).
"""

from __future__ import annotations

__all__ = [
    "LITE0_BLOCKS",
    "LITE0_STAGES",
    "LITE0_STEM",
    "lite0_blocks",
    "lite0_depth",
    "lite0_mid",
    "lite0_scales",
]

# (expansion, kernel, stride, output channels, repeats) of EfficientNet-Lite0's stages
LITE0_STAGES: tuple[tuple[int, int, int, int, int], ...] = (
    (1, 3, 1, 16, 1),
    (6, 3, 2, 24, 2),
    (6, 5, 2, 40, 2),
    (6, 3, 2, 80, 3),
    (6, 5, 1, 112, 3),
    (6, 5, 2, 192, 4),
    (6, 3, 1, 320, 1),
)
LITE0_STEM = 32
# the most blocks a lite0 encoder keeps: the first five stages, up to stride 16 (the
# deepest stage, stride 32, holds most of the network's weights and is left out)
LITE0_BLOCKS = 11


def lite0_blocks(n: int = LITE0_BLOCKS) -> list[tuple[int, int, int, int, int]]:
    """The first ``n`` blocks of EfficientNet-Lite0 as ``(cin, cout, expand, kernel,
    stride)`` (a stage's first block takes its stride, the others 1)."""
    out, cin = [], LITE0_STEM
    for expand, kernel, stride, cout, repeats in LITE0_STAGES:
        for r in range(repeats):
            out.append((cin, cout, expand, kernel, stride if r == 0 else 1))
            cin = cout
    if not 1 <= n <= len(out):
        raise ValueError(f"EfficientNet-Lite0 has {len(out)} blocks, asked for {n}")
    return out[:n]


def lite0_scales(n: int = LITE0_BLOCKS) -> dict[int, tuple[int, int]]:
    """``{stride: (index of the last block at that stride, its channels)}`` over the first
    ``n`` blocks (the stem is at stride 2): where an encoder of ``n`` blocks takes each
    scale's features."""
    stride, scales = 2, {}
    for i, (_cin, cout, _e, _k, s) in enumerate(lite0_blocks(n)):
        stride *= s
        scales[stride] = (i, cout)
    return scales


def lite0_depth(n: int = LITE0_BLOCKS) -> int:
    """The U-Net ``depth`` an encoder of the first ``n`` blocks serves: log2 of the stride
    after its last block (4 for 6-11 blocks, 3 for 4-5, 2 for 2-3, 1 for one)."""
    return max(lite0_scales(n)).bit_length() - 1


def lite0_mid(cin: int, expand: int, share: float = 1.0) -> int:
    """The expanded channels of a block of ``cin`` input channels and expansion ``expand``
    that keeps ``share`` in (0, 1] of EfficientNet-Lite0's ``cin * expand``: a multiple of 8
    (at least 8, at most all), rounded to the nearest; a block without expansion
    (``expand`` 1) keeps all."""
    full = cin * expand
    if expand == 1 or share >= 1.0:
        return full
    return min(full, max(8, round(full * share / 8) * 8))
