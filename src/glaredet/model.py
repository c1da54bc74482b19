"""The multi-branch U-Net of the paper (docs/DESIGN.md, Network) and its config.

One encoder branch per selected representation; each branch is a stack of conv blocks
(3x3 conv, batch norm, ReLU, twice) with 2x2 max-pooling in between, ``depth`` poolings.
The branches' deepest features are concatenated; the decoder upsamples with 2x2
transposed convolutions, concatenates the skip features of **all** branches at the same
scale, and merges them with a conv block; a 1x1 conv gives one glare logit per pixel (with
``decoder_stride`` 2 the decoder stops at half resolution and its logits are upsampled
bilinearly). With ``context`` on, the concatenated deepest features pass through
:class:`GlobalContext` first (an offset from their mean over the whole image).
With one representation it is the plain U-Net. With ``encoder`` ``"lite0"`` the RGB
branch is EfficientNet-Lite0's first ``encoder_blocks`` blocks
(:class:`glaredet.backbone.LiteEncoder`, ImageNet-pretrained in training) instead, its own
channels at each scale; the decoder is the same. Any H, W is accepted: the input is padded
to a multiple of ``2 ** depth`` inside and the output cropped back.

A model is its :class:`ModelConfig` (JSON) plus its weights (safetensors); see
:mod:`glaredet.modelio`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

from glaredet.backbone import LiteEncoder
from glaredet.modelconfig import ModelConfig

__all__ = ["EnsembleNet", "GlobalContext", "ModelConfig", "MultiBranchUNet", "build_model"]


def _conv(cin: int, cout: int, separable: bool) -> nn.Module:
    if separable and cin > 4:
        return nn.Sequential(
            nn.Conv2d(cin, cin, 3, padding=1, groups=cin, bias=False),
            nn.Conv2d(cin, cout, 1, bias=False),
        )
    return nn.Conv2d(cin, cout, 3, padding=1, bias=False)


class ConvBlock(nn.Sequential):
    """(3x3 conv, batch norm, ReLU) twice: ``(N, cin, H, W) -> (N, cout, H, W)``."""

    def __init__(self, cin: int, cout: int, separable: bool = False) -> None:
        super().__init__(
            _conv(cin, cout, separable),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
            _conv(cout, cout, separable),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )


class GlobalContext(nn.Module):
    """``(N, C, h, w) -> (N, C, h, w)``: the features plus a per-image, per-channel offset
    computed from their mean over all positions (1x1 conv to ``hidden`` channels, ReLU,
    1x1 conv back). The second conv starts at zero, so a fresh network starts as the one
    without this path."""

    def __init__(self, channels: int, hidden: int) -> None:
        super().__init__()
        self.reduce = nn.Conv2d(channels, hidden, 1)
        self.expand = nn.Conv2d(hidden, channels, 1)
        nn.init.zeros_(self.expand.weight)
        nn.init.zeros_(cast(torch.Tensor, self.expand.bias))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        g = x.mean(dim=(2, 3), keepdim=True)
        return x + self.expand(F.relu(self.reduce(g)))


class Encoder(nn.Module):
    """One branch: ``(N, C, H, W) ->`` features at ``depth + 1`` scales."""

    def __init__(self, cin: int, width: int, depth: int, separable: bool) -> None:
        super().__init__()
        chans = [width * 2**i for i in range(depth + 1)]
        self.channels = tuple(chans)
        self.blocks = nn.ModuleList(
            [
                ConvBlock(cin if i == 0 else chans[i - 1], chans[i], separable)
                for i in range(depth + 1)
            ]
        )

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        feats = []
        for i, block in enumerate(self.blocks):
            if i > 0:
                x = F.max_pool2d(x, 2)
            x = block(x)
            feats.append(x)
        return feats


def _padded(core: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, m: int) -> torch.Tensor:
    """``core`` on ``x`` padded at the bottom and right to multiples of ``m`` (reflect, or
    replicate when a side is not longer than its padding), cropped back to ``x``'s size."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % m, (-w) % m
    if ph or pw:
        mode = "reflect" if h > ph and w > pw else "replicate"
        x = F.pad(x, (0, pw, 0, ph), mode=mode)
    return core(x)[..., :h, :w]


class MultiBranchUNet(nn.Module):
    """``(N, sum(C_i), H, W) float32 -> (N, 1, H, W)`` glare logits, any H, W >= 1.

    The input channels are the representations of ``config`` stacked in canonical order
    (as :func:`glaredet.representations.compute` returns them, moved to channels-first).
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        w, d = config.width, config.depth
        self.splits = list(config.in_channels)
        # the decoder's last level: 0 ends at full resolution, 1 at stride 2 (upsampled)
        self.last = config.decoder_stride.bit_length() - 1
        full = self.last == 0
        self.encoders = nn.ModuleList(
            [
                LiteEncoder(
                    w,
                    ConvBlock(c, w, config.separable) if full else None,
                    config.encoder_blocks,
                    config.encoder_expand,
                )
                if name == "rgb" and config.encoder == "lite0"
                else Encoder(c, w, d, config.separable)
                for name, c in zip(config.representations, config.in_channels, strict=True)
            ]
        )
        # each scale's skip channels, summed over the branches
        skips = [
            sum(cast(tuple[int, ...], e.channels)[i] for e in self.encoders) for i in range(d + 1)
        ]
        self.ups = nn.ModuleList()
        self.merges = nn.ModuleList()
        cur = skips[d]
        self.context = GlobalContext(cur, max(cur // 8, 8)) if config.context else None
        for i in range(d - 1, self.last - 1, -1):
            ch = w * 2**i
            self.ups.append(nn.ConvTranspose2d(cur, ch, 2, stride=2))
            self.merges.append(ConvBlock(ch + skips[i], ch, config.separable))
            cur = ch
        self.head = nn.Conv2d(cur, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _padded(self.core, x, 2**self.config.depth)

    def core(self, x: torch.Tensor) -> torch.Tensor:
        """The network without padding: H and W must be multiples of ``2 ** depth``."""
        parts = torch.split(x, self.splits, dim=1)
        feats = [enc(p) for enc, p in zip(self.encoders, parts, strict=True)]
        y = torch.cat([f[-1] for f in feats], dim=1)
        if self.context is not None:
            y = self.context(y)
        for k, (up, merge) in enumerate(zip(self.ups, self.merges, strict=True)):
            level = self.config.depth - 1 - k
            y = up(y)
            y = merge(torch.cat([y, *[f[level] for f in feats]], dim=1))
        y = self.head(y)
        if self.last:
            y = F.interpolate(y, size=x.shape[-2:], mode="bilinear", align_corners=False)
        return y


class EnsembleNet(nn.Module):
    """``(N, sum(C_i), H, W) float32 -> (N, 1, H, W)`` logits of the **mean probability**
    of the member networks of ``config.members`` (:class:`MultiBranchUNet` each).

    The input is the union of the members' representations stacked in canonical order;
    each member reads its own channels. The output is ``logit(mean_i sigmoid(member_i))``
    (probabilities clipped to [1e-6, 1 - 1e-6] first), so ``sigmoid`` of it is the members'
    mean probability, like any network's output here.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        if not config.members:
            raise ValueError("EnsembleNet needs a config with members (ModelConfig.ensemble)")
        self.config = config
        self.members = nn.ModuleList([MultiBranchUNet(m) for m in config.members])
        start, at = 0, {}
        for name, c in zip(config.representations, config.in_channels, strict=True):
            at[name] = list(range(start, start + c))
            start += c
        for i, m in enumerate(config.members):
            idx = torch.tensor([j for n in m.representations for j in at[n]], dtype=torch.long)
            self.register_buffer(f"channels_{i}", idx, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _padded(self.core, x, 2**self.config.depth)

    def core(self, x: torch.Tensor) -> torch.Tensor:
        """The ensemble without padding: H and W must be multiples of ``2 ** depth``."""
        probs = []
        for i, net in enumerate(self.members):
            part = torch.index_select(x, 1, getattr(self, f"channels_{i}"))
            probs.append(torch.sigmoid(cast(MultiBranchUNet, net).core(part)))
        p = torch.stack(probs).mean(0).clamp(1e-6, 1 - 1e-6)
        return torch.log(p) - torch.log1p(-p)


def build_model(config: ModelConfig) -> MultiBranchUNet | EnsembleNet:
    """A freshly initialised network for ``config`` (an :class:`EnsembleNet` if it has
    members)."""
    return EnsembleNet(config) if config.members else MultiBranchUNet(config)
