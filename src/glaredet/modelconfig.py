"""What defines a network: :class:`ModelConfig` (JSON-serialisable, no torch needed).

Kept apart from :mod:`glaredet.model` so that inference with onnxruntime reads a model's
config without importing torch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

from glaredet import representations as reps
from glaredet.checks import Field, check_fields
from glaredet.lite0layout import LITE0_BLOCKS, lite0_depth

__all__ = ["ENCODERS", "ModelConfig"]

# what the RGB branch's encoder can be (ModelConfig.encoder)
ENCODERS = ("unet", "lite0")


@dataclass(frozen=True)
class ModelConfig:
    """What defines a network. All fields are JSON-serialisable.

    Attributes:
        representations: non-empty subset of ``rgb, hsv, contrast, photometric``,
            stored in canonical order.
        width: channels of the first level of each branch (doubling per level).
        depth: number of 2x2 poolings (the paper's U-Net uses 4).
        input_size: long side, in pixels, the image is resized to before the network.
        window: contrast window of the representations.
        separable: depthwise-separable 3x3 convolutions (cheaper) instead of full ones.
        context: a global-context path at the bottleneck: the mean of the deepest
            features over the whole image, through two 1x1 convolutions, added to every
            position (each pixel's logit can depend on the whole frame, e.g. on how large
            and how bright its brightest region is). Off in the networks trained before it
            (their stored configs leave it out).
        encoder: the RGB branch's encoder: ``"unet"``, the U-Net's from-scratch conv
            blocks like every other branch, or ``"lite0"``, EfficientNet-Lite0's first
            eleven blocks, which training starts from ImageNet weights
            (:mod:`glaredet.backbone`; needs ``rgb`` among the representations and
            ``depth`` 4). ``"unet"`` in the networks trained before it (their stored
            configs leave it out).
        encoder_blocks: how many of EfficientNet-Lite0's blocks the ``"lite0"`` encoder
            keeps, 1 to 11 (a lighter, shallower encoder with fewer); the stride after
            the last one must be ``2 ** depth`` (:func:`glaredet.lite0layout.lite0_depth`:
            6-11 blocks at depth 4, 4-5 at depth 3). 11 in the networks trained before it
            (their stored configs leave it out); unused by the ``"unet"`` encoder.
        decoder_stride: where the decoder ends: 1, its last merge at the input's full
            resolution (every network trained before this field; their configs leave it
            out), or 2, one level earlier, its logits then upsampled bilinearly to the
            input's size — no decoder layer runs at full resolution and the lite0
            encoder's from-scratch stride-1 block goes too (a U-Net branch still runs its
            first block there, which feeds its pooling): a fifth of a width-8 lite0-only
            network's operations.
        encoder_expand: the share of the expanded channels that each of the ``"lite0"``
            encoder's inverted-residual blocks keeps, in [0.125, 1]
            (:func:`glaredet.lite0layout.lite0_mid`): 1, all of them (every network trained
            before this field); less, a slimmer encoder whose blocks start from the
            ImageNet weights of the channels that matter most
            (:func:`glaredet.backbone.load_imagenet_weights`). Its operations shrink about
            in proportion.
        members: empty for one network; for an ensemble (:meth:`ensemble`) the member
            networks' configs, whose probabilities are averaged. The ensemble's
            representations are then the union of theirs, ``input_size``, ``window`` and
            ``depth`` theirs (which they must share, so that every member sees the input
            resized and padded as it would alone); ``width`` and ``separable`` are the
            first member's and unused.
    """

    representations: tuple[str, ...] = ("rgb", "photometric")
    width: int = 16
    depth: int = 4
    input_size: int = 320
    window: int = reps.DEFAULT_WINDOW
    separable: bool = False
    context: bool = False
    encoder: str = "unet"
    encoder_blocks: int = LITE0_BLOCKS
    decoder_stride: int = 1
    encoder_expand: float = 1.0
    members: tuple[ModelConfig, ...] = ()

    def __post_init__(self) -> None:
        check_fields(self, _RULES)
        names = self.representations
        if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
            raise ValueError(f"representations must be a list of names, got {names!r}")
        object.__setattr__(self, "representations", reps.canonical(self.representations))
        if self.members:
            self._check_members()
        if self.width < 1:
            raise ValueError(f"width must be >= 1, got {self.width}")
        if not 1 <= self.depth <= 6:
            raise ValueError(f"depth must be in 1..6, got {self.depth}")
        if self.input_size < 2**self.depth:
            raise ValueError(f"input_size must be >= {2**self.depth}, got {self.input_size}")
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {', '.join(ENCODERS)}, got {self.encoder!r}")
        if self.encoder == "lite0" and not self.members:
            self._check_lite0()

    def _check_lite0(self) -> None:
        if "rgb" not in self.representations:
            raise ValueError(
                "the lite0 encoder reads the rgb representation, got representations "
                f"{list(self.representations)}"
            )
        want = lite0_depth(self.encoder_blocks)
        if self.depth != want:
            raise ValueError(
                f"the lite0 encoder's first {self.encoder_blocks} blocks end at stride "
                f"{2**want}: depth must be {want}, got {self.depth}"
            )

    def _check_members(self) -> None:
        ms = tuple(
            m if isinstance(m, ModelConfig) else ModelConfig.from_dict(m) for m in self.members
        )
        object.__setattr__(self, "members", ms)
        for f, v in _ensemble_fields(ms).items():
            if getattr(self, f) != v:
                raise ValueError(
                    f"an ensemble's {f} must be {v!r} (from its members), got {getattr(self, f)!r}"
                )

    @classmethod
    def ensemble(cls, members: Sequence[ModelConfig]) -> ModelConfig:
        """The config of the ensemble of ``members`` (at least one, sharing ``input_size``,
        ``window`` and ``depth``; see the class docstring)."""
        first = members[0] if members else None
        return cls(
            **_ensemble_fields(members),
            width=first.width if first else 1,
            separable=first.separable if first else False,
            members=tuple(members),
        )

    @property
    def in_channels(self) -> tuple[int, ...]:
        return tuple(reps.CHANNELS[n] for n in self.representations)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["representations"] = list(self.representations)
        if self.members:
            d["members"] = [m.to_dict() for m in self.members]
        else:
            del d["members"]  # one network: the config as before ensembles existed
        if not self.context:
            del d["context"]  # without the context path: the config as before it existed
        if self.encoder == "unet":
            del d["encoder"]  # the U-Net's own encoder: the config as before lite0 existed
        if self.encoder_blocks == LITE0_BLOCKS:
            del d["encoder_blocks"]  # all eleven: the config as before lighter ones existed
        if self.decoder_stride == 1:
            del d["decoder_stride"]  # full resolution: the config as before stride 2 existed
        if self.encoder_expand == 1.0:
            del d["encoder_expand"]  # every channel: the config as before slimmer ones existed
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown model config keys {sorted(unknown)}; known: {sorted(known)}")
        kw = dict(d)
        if "representations" in kw:
            kw["representations"] = tuple(kw["representations"])
        if "members" in kw:
            if not isinstance(kw["members"], list):
                raise ValueError("an ensemble's members must be a list of model configs")
            kw["members"] = tuple(cls.from_dict(m) for m in kw["members"])
        return cls(**kw)


# the bounds of a network anyone may load: a file saying input_size 100000 would make every
# frame allocate gigabytes (glaredet.checks)
MAX_INPUT_SIZE = 2048
_RULES = {
    "width": Field("int", 1, 256),
    "depth": Field("int", 1, 6),
    "input_size": Field("int", 2, MAX_INPUT_SIZE),
    "window": Field("int", 3, 255),
    "separable": Field("bool"),
    "context": Field("bool"),
    "encoder": Field("str"),
    "encoder_blocks": Field("int", 1, LITE0_BLOCKS),
    "decoder_stride": Field("int", 1, 2),
    "encoder_expand": Field("number", 0.125, 1.0, "the share of lite0's expanded channels kept"),
}


def _ensemble_fields(members: Sequence[ModelConfig]) -> dict[str, Any]:
    """What an ensemble's config takes from its members (checked: not empty, no nested
    ensembles, one ``input_size``, ``window`` and ``depth``)."""
    if not members:
        raise ValueError("an ensemble needs at least one member")
    if any(m.members for m in members):
        raise ValueError("an ensemble member cannot itself be an ensemble")
    shared = sorted({(m.input_size, m.window, m.depth) for m in members})
    if len(shared) != 1:
        raise ValueError(
            "ensemble members must share input_size, window and depth, got "
            f"(input_size, window, depth) {shared}"
        )
    return {
        "representations": reps.canonical([n for m in members for n in m.representations]),
        "input_size": shared[0][0],
        "window": shared[0][1],
        "depth": shared[0][2],
    }
