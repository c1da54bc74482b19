"""The training config (:class:`TrainConfig`): what a recipe sets, checked on creation.

A recipe is a model config plus a training config, stored as a JSON file
(:mod:`glaredet.training.recipes`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from glaredet.errors import UnknownNameError
from glaredet.losses import LOSSES

__all__ = [
    "HARD_NEGATIVE_LEVEL",
    "MAX_COLOR_JITTER",
    "OVEREXPOSE_GAIN",
    "TrainConfig",
    "recipe_identity",
    "recipe_trajectory",
]

# min(R, G, B) from which a pixel of a candidate glare-free window counts as washed out
HARD_NEGATIVE_LEVEL = 235
# range of the exposure gain of an over-exposed crop (see TrainConfig.overexpose)
OVEREXPOSE_GAIN = (1.1, 1.6)
# the largest TrainConfig.color_jitter: brightness and contrast +-60%, gamma 40-160 (near
# 6.7 the lowest factor would reach 0)
MAX_COLOR_JITTER = 4.0


@dataclass(frozen=True)
class TrainConfig:
    """A training recipe.

    Attributes:
        epochs: passes over the training images.
        batch_size: crops per step.
        crop: side of the square training crops, in network-scale pixels.
        scale_min, scale_max: range of the random zoom applied (with a small rotation) to
            seven crops in ten before cropping; below 1 the frame shrinks and its borders
            are reflected to fill the crop, above 1 the glare grows past its size at
            inference.
        color_jitter: strength of the photometric changes of the crops, a factor on the
            ranges of brightness (+-15%), contrast (+-15%), saturation (+-20%), hue (+-2%
            of the circle) and gamma (85-115); at 2 the brightness change alone takes a
            clipped white anywhere from 178 to 255, as another camera's exposure or
            limited range would record it; 0 leaves them out (noise and compression stay).
        lr, weight_decay: AdamW; the learning rate follows a cosine schedule with a short
            linear warm-up.
        loss: ``"wce"`` (the paper's weighted cross-entropy), ``"wce+dice"`` (plus a soft
            Dice term) or ``"wce+lovasz"`` (plus a Lovasz hinge term), the added term with
            weight ``dice_weight`` (named before the Lovasz term existed); see
            :mod:`glaredet.losses`.
        pos_weight: weight of the glare class in the cross-entropy.
        thin_weight: extra weight in the cross-entropy of the glare pixels of thin
            structures (rays, streaks: :func:`glaredet.losses.thin_parts`), which the masks
            draw and the networks miss; 0 weighs them as any glare pixel.
        edge_weight: extra weight in the cross-entropy of the pixels within
            ``glaredet.losses.EDGE_RADIUS`` px of the mask's edge, inside and outside
            (:func:`glaredet.losses.edge_parts`): where the cut between glare and its
            surround is drawn, which decides most of a region's F1; 0 weighs them as any.
        negative_crops: share of crops drawn to contain no glare (the released images all
            contain glare; these teach the network that bright is not glare).
        hard_negatives: share of those glare-free crops taken as the most washed-out of
            several candidate windows (the most pixels with min(R, G, B) >=
            ``HARD_NEGATIVE_LEVEL``: clipped sky, white walls, lamps that are not glare),
            instead of any one window.
        lookalikes: share of the crops onto which one clipped white shape that is not a
            light source is painted away from the glare (a cloud-like blob, a flat plane
            from the bottom edge, or a panel), the mask unchanged.
        overexpose: share of the crops (glare or not) brightened by a gain drawn from
            ``OVEREXPOSE_GAIN`` and clipped at 255, as an over-exposed camera records
            them: white clouds, snow and white cars clip, and stay "not glare" in the
            mask, so that the network cannot take clipping alone for glare.
        paste_glare: share of the crops of an image (not the glare-free ones) onto which one
            glare region of another image of the batch is pasted, screen-blended, its mask
            added to the crop's (:func:`glaredet.copypaste.paste_glare`): the same kinds
            of light over other scenes.
        veiling: share of the crops without glare (glare-free frames and glare-free
            windows; not box frames) given the veiling glare of a sun just outside the
            view (:func:`glaredet.synthetic.veiling_glare`), its wash-out mask their mask:
            glare with no disc to segment.
        ema: decay per step of an exponential moving average of the weights (and batch-norm
            statistics); 0 turns it off. When on, validation, checkpoint selection and the
            saved model use the averaged weights, which vary less from epoch to epoch than
            the raw ones (a validation set of about 18 images picks among them).
        val_fraction: share of the training images held out for checkpoint selection and
            the decision floor (never the test images).
        channels_last: train with channels-last tensors (1.4-1.5x faster steps for the
            separable networks on CPU, ``benchmarks/bench_layout.py``). The outputs agree
            with channels-first to float rounding, but rounding compounds over a training
            run, so it is part of the recipe: the recipes whose results were stored
            before it existed keep channels-first and reproduce them.
        drop_red_masks: leave out of training and validation the images whose mask is
            drawn red (:func:`glaredet.dataset.mask_style`): in the release those draw only
            a light's core, where the others draw its bloom too, so the network learns one
            convention. Test images are scored whatever their mask. On the release it
            lowers F1 for every kind of mask (``sep256-white``, docs/EXPERIMENTS.md).
        train_share: share of the training images (after ``drop_red_masks``) that take part,
            validation included: a seeded subset, each smaller share's images among every
            larger share's (the same permutation's first images), for learning curves. 1.0
            (every image) is the usual.
        distill_weight: weight of the distillation term added to the loss
            (:func:`glaredet.losses.soft_bce`; :mod:`glaredet.distill`): its target is the
            teachers' mean probability on crops of an image as the teachers saw it, and the
            mask on glare-free, pasted, painted or brightened crops. 0 turns it off.
        teachers: the recipes whose trained networks teach, joined by ``+``
            (``"sep256+sep256-s2"``): the cross-validation takes each fold's
            models of those recipes; ``glaredet train`` needs their model directories
            (``--teacher DIR``). Empty when ``distill_weight`` is 0.
        encoder_lr: the learning rate of an ImageNet-pretrained encoder's weights
            (``ModelConfig.encoder`` ``"lite0"``) as a share of ``lr``; the rest of the
            network (the other branches, the decoder) learns at ``lr``. Unused by a network
            without one.
        box_weight: weight of the box term (:func:`glaredet.losses.box_peak_loss`) on the
            frames of box sources (YOLO labels): each glare box's top ``box_share`` of
            logits must be high; the box grown by ``box_margin`` of its size on every side
            is left out of the per-pixel terms (its bloom is glare or not, the box cannot
            say), and the rest of the frame is no glare. Unused without box sources.
        box_share: the share of a glare box's pixels that must be glare (0.5: at least half
            of it covered, what ``glaredet eval`` counts).
        box_margin: how far the left-out surround of a box reaches, as a share of its width
            and height on each side.
        box_classes: the box classes that are glare, joined by ``+`` (``"sun"``,
            ``"sun+headlights"``), in place of each manifest's class map; empty: the
            manifests' maps. A class left out is no glare (taught as such).
        frame_score: fit a learned frame score (:mod:`glaredet.framescore`) on the
            validation frames at the end of training, when they hold frames with glare and
            without (a manifest's sources); the model then decides ``has_glare`` by it in
            place of the hand-set checks. Off by default: scored by models that never saw
            the source (``glaredet eval --leave-source-out``, ``fast-mixed``), the score
            fitted on about 50 validation frames flagged more glare-free frames of a new
            camera than the checks and found fewer glare frames of the release
            (docs/RESULTS.md, Real cameras).
        init_recipe: the recipe whose trained model this training starts from (fine-tuning
            it, e.g. on more sources): ``python -m lab cv`` starts each fold from that
            recipe's model of the same fold, ``glaredet train`` needs ``--init MODEL``.
            Empty: from ImageNet weights or scratch, as the network says.
        mask_repeats: how many times each masked frame (a drawn mask, not a box or
            glare-free frame) is drawn per epoch (1: once, as every other frame). Mixed
            with a manifest's other sources, the release's masks are a fifth of an epoch;
            repeating them keeps the per-pixel supervision of a masks-only training.
        teacher_only: the training frames without a drawn mask (box frames, glare-free
            frames) learn from the teachers' maps alone: their boxes and "no glare" are set
            aside, and only the distillation term reaches them (no negative, pasted,
            painted, brightened or veiled crops of them either). A student of a teacher
            then learns the teacher's maps of every source, not its labels; the validation
            frames keep their labels. Needs ``distill_weight > 0``.
        blend: the share of the fine-tuned weights in the saved model, the rest the weights
            of the model it started from (``init``): weight-space ensembling, after the
            last epoch; the floor is tuned again on the validation frames and the frame
            score fitted on the blend. 1: the fine-tuned model as it is. On the release's
            folds 0-2, the default fine-tuned on every source lost 0.009 of pixel F1 at its
            floor, the half-way blend 0.003 (docs/RESULTS.md). Needs ``init``.
        seed: seeds the split, the shuffling, the augmentation and the initial weights.
        threads: torch CPU threads (None: torch's default).
    """

    epochs: int = 60
    batch_size: int = 8
    crop: int = 256
    scale_min: float = 0.7
    scale_max: float = 1.4
    color_jitter: float = 1.0
    lr: float = 2e-3
    weight_decay: float = 1e-4
    loss: str = "wce+dice"
    pos_weight: float = 3.0
    dice_weight: float = 1.0
    thin_weight: float = 0.0
    edge_weight: float = 0.0
    negative_crops: float = 0.3
    hard_negatives: float = 0.0
    overexpose: float = 0.0
    lookalikes: float = 0.0
    paste_glare: float = 0.0
    veiling: float = 0.0
    ema: float = 0.0
    val_fraction: float = 0.1
    channels_last: bool = False
    drop_red_masks: bool = False
    train_share: float = 1.0
    distill_weight: float = 0.0
    teachers: str = ""
    encoder_lr: float = 1.0
    box_weight: float = 1.0
    box_share: float = 0.5
    box_margin: float = 0.25
    box_classes: str = ""
    frame_score: bool = False
    mask_repeats: int = 1
    teacher_only: bool = False
    init_recipe: str = ""
    blend: float = 1.0
    seed: int = 0
    threads: int | None = None

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise UnknownNameError("loss", self.loss, tuple(LOSSES))
        if self.epochs < 1 or self.batch_size < 1 or self.crop < 16:
            raise ValueError("epochs and batch_size must be >= 1 and crop >= 16")
        if not isinstance(self.mask_repeats, int) or not 1 <= self.mask_repeats <= 100:
            raise ValueError(
                f"mask_repeats must be an integer in [1, 100], got {self.mask_repeats!r}"
            )
        shares = (
            self.negative_crops,
            self.hard_negatives,
            self.overexpose,
            self.lookalikes,
            self.paste_glare,
            self.veiling,
        )
        if not all(0.0 <= x <= 1.0 for x in shares):
            raise ValueError(
                "negative_crops, hard_negatives, overexpose, lookalikes, paste_glare and "
                "veiling must be in [0, 1]"
            )
        if not 0.0 < self.scale_min <= self.scale_max:
            raise ValueError(
                f"need 0 < scale_min <= scale_max, got {self.scale_min} and {self.scale_max}"
            )
        if not 0.0 <= self.color_jitter <= MAX_COLOR_JITTER:
            raise ValueError(
                f"color_jitter must be in [0, {MAX_COLOR_JITTER}], got {self.color_jitter}"
            )
        if self.thin_weight < 0:
            raise ValueError(f"thin_weight must be >= 0, got {self.thin_weight}")
        if self.edge_weight < 0:
            raise ValueError(f"edge_weight must be >= 0, got {self.edge_weight}")
        if not 0.0 <= self.ema < 1.0:
            raise ValueError(f"ema must be in [0, 1), got {self.ema}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if not 0.0 < self.train_share <= 1.0:
            raise ValueError(f"train_share must be in (0, 1], got {self.train_share}")
        if self.distill_weight < 0:
            raise ValueError(f"distill_weight must be >= 0, got {self.distill_weight}")
        if not 0.0 < self.encoder_lr <= 1.0:
            raise ValueError(f"encoder_lr must be in (0, 1], got {self.encoder_lr}")
        if self.box_weight < 0 or not 0.0 < self.box_share <= 1.0 or self.box_margin < 0:
            raise ValueError(
                "need box_weight >= 0, box_share in (0, 1] and box_margin >= 0, got "
                f"{self.box_weight}, {self.box_share} and {self.box_margin}"
            )
        if not 0.0 < self.blend <= 1.0:
            raise ValueError(f"blend must be in (0, 1], got {self.blend}")
        if self.teacher_only and self.distill_weight <= 0:
            raise ValueError(
                "teacher_only needs distillation (distill_weight > 0 and teachers): the "
                "frames it sets the labels of aside learn from the teachers' maps alone"
            )
        if (self.distill_weight > 0) != bool(self.teachers):
            raise ValueError(
                "distill_weight > 0 needs teachers (recipe names joined by '+'), and "
                "teachers need distill_weight > 0"
            )

    @property
    def glare_classes(self) -> set[str] | None:
        """The classes of :attr:`box_classes` (None: the manifests' class maps decide)."""
        return {c for c in self.box_classes.split("+") if c} or None

    @property
    def teacher_recipes(self) -> list[str]:
        """The recipe names in :attr:`teachers` (empty without distillation)."""
        return [t for t in self.teachers.split("+") if t]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})

    def identity(self) -> dict[str, Any]:
        """What decides the results (:func:`recipe_identity` of :meth:`to_dict`)."""
        return recipe_identity(self.to_dict())

    def trajectory(self) -> dict[str, Any]:
        """What decides the epochs (:meth:`identity` less :attr:`blend`, applied after
        them): a checkpoint of the same trajectory resumes under another blend."""
        return recipe_trajectory(self.to_dict())


# Fields added after results were stored, with the value that means "as before".
_NEUTRAL = {
    "hard_negatives": 0.0,
    "overexpose": 0.0,
    "lookalikes": 0.0,
    "paste_glare": 0.0,
    "veiling": 0.0,
    "ema": 0.0,
    "channels_last": False,
    "thin_weight": 0.0,
    "edge_weight": 0.0,
    "drop_red_masks": False,
    "train_share": 1.0,
    "distill_weight": 0.0,
    "teachers": "",
    "scale_min": 0.7,
    "scale_max": 1.4,
    "color_jitter": 1.0,
    "encoder_lr": 1.0,
    "box_weight": 1.0,
    "box_share": 0.5,
    "box_margin": 0.25,
    "box_classes": "",
    "frame_score": False,
    "mask_repeats": 1,
    "teacher_only": False,
    "init_recipe": "",
    "blend": 1.0,
}


def recipe_identity(train: dict[str, Any]) -> dict[str, Any]:
    """A stored training config without what does not change results: ``threads``, and
    fields added later at their neutral value (so older checkpoints and results match)."""
    return {
        k: v
        for k, v in train.items()
        if k != "threads" and not (k in _NEUTRAL and v == _NEUTRAL[k])
    }


def recipe_trajectory(train: dict[str, Any]) -> dict[str, Any]:
    """:func:`recipe_identity` less ``blend``, which is applied after the last epoch: what
    decides a training's epochs (a checkpoint resumes under another blend)."""
    return {k: v for k, v in recipe_identity(train).items() if k != "blend"}
