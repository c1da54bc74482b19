"""The released glare dataset: find pairs, binarize masks, report problems, folds.

Layout of the release (``maesfahani/glaredetection``)::

    ROOT/RGB/try_NNN/images/try_NNN.jpg      the photo
    ROOT/RGB/try_NNN/masks/try_NNN_GT.jpg    its hand-drawn mask

``ROOT`` may be the dataset folder or its ``RGB`` folder. Masks are binarized as
docs/DESIGN.md (Data) says: a pixel is glare where the maximum over its channels is > 127
(masks are JPEG and drawn white, red or pink). A mask whose size differs from its image is
resized to the image with nearest-neighbour and a warning.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from PIL import Image

from glaredet.errors import DatasetError, ImageReadError
from glaredet.io import IMAGE_EXTENSIONS, read_image, write_json

__all__ = [
    "DatasetReport",
    "MaskSizeWarning",
    "Problem",
    "Sample",
    "binarize_mask",
    "check_dataset",
    "dataset_version",
    "find_samples",
    "load_folds",
    "load_mask",
    "load_sample",
    "load_sample_and_style",
    "make_folds",
    "mask_style",
    "mask_white_share",
    "save_folds",
]


class MaskSizeWarning(UserWarning):
    """A mask did not have its image's size and was resized (nearest-neighbour)."""


@dataclass(frozen=True)
class Sample:
    """One sample folder of the release. ``image`` or ``mask`` is None when absent."""

    id: str
    image: Path | None
    mask: Path | None

    @property
    def complete(self) -> bool:
        return self.image is not None and self.mask is not None


@dataclass(frozen=True)
class Problem:
    """Something wrong with one sample. ``usable`` says whether the pair can still be used."""

    id: str
    kind: str
    message: str
    usable: bool


def _rgb_root(root: Path) -> Path:
    if not root.exists():
        raise DatasetError(
            f"{root}: no such folder; clone https://github.com/maesfahani/glaredetection "
            "and pass its path"
        )
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder; pass the dataset folder")
    if (root / "RGB").is_dir():
        return root / "RGB"
    return root


def _first_image(folder: Path) -> Path | None:
    if not folder.is_dir():
        return None
    files = sorted(
        f for f in folder.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_EXTENSIONS
    )
    return files[0] if files else None


def dataset_version(root: str | os.PathLike[str]) -> str:
    """Which release a dataset folder is: its git commit, else the commit named in ABOUT.md."""
    import re
    import subprocess

    base = Path(root)
    try:
        r = subprocess.run(
            ["git", "-C", str(base), "rev-parse", "--show-toplevel", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        lines = r.stdout.split()
        if r.returncode == 0 and len(lines) == 2 and Path(lines[0]).resolve() == base.resolve():
            return f"git:{lines[1]}"
    except (OSError, subprocess.SubprocessError):
        pass
    for name in ("ABOUT.md", "README.md"):
        f = base / name
        if f.is_file():
            m = re.search(r"commit\s+([0-9a-f]{7,40})", f.read_text(errors="replace"))
            if m:
                return f"maesfahani/glaredetection@{m.group(1)}"
    return "unknown"


def find_samples(root: str | os.PathLike[str]) -> list[Sample]:
    """All sample folders under ``root`` (complete or not), sorted by id.

    Raises:
        DatasetError: ``root`` is missing or holds no sample folder in the released layout.
    """
    base = _rgb_root(Path(root))
    samples = []
    for d in sorted(base.iterdir()):
        if not d.is_dir() or not ((d / "images").is_dir() or (d / "masks").is_dir()):
            continue
        samples.append(Sample(d.name, _first_image(d / "images"), _first_image(d / "masks")))
    if not samples:
        raise DatasetError(
            f"{root}: no sample folders (expected RGB/<id>/images/*.jpg and "
            "RGB/<id>/masks/*_GT.jpg, as in the released dataset)"
        )
    return samples


def binarize_mask(mask: np.ndarray) -> np.ndarray:
    """Glare where max over channels > 127 (docs/DESIGN.md, Data).

    ``(H, W[, C]) uint8 -> (H, W) bool``."""
    m = np.asarray(mask)
    if m.ndim == 3:
        m = m.max(axis=2)
    return m > 127


# A mask's style by the share of its glare pixels drawn white (mask_white_share): "red"
# masks (under RED_BELOW) draw only a light's core, the sun's disc without its bloom
# (results/study_annotations.json); "white" from WHITE_FROM; "mixed" between.
RED_BELOW = 0.05
WHITE_FROM = 0.95
MASK_STYLES = ("white", "mixed", "red")


def mask_white_share(mask: np.ndarray) -> float:
    """Of the glare pixels of a mask (``(H, W, 3)`` or ``(H, W)`` uint8; glare by
    :func:`binarize_mask`), the share drawn white (smallest channel > 127; every glare
    pixel of a single-channel mask); 1.0 for a mask without glare (nothing is drawn red,
    so a glare-free image is never taken for a red mask)."""
    m = np.asarray(mask)
    glare = binarize_mask(m)
    n = int(np.count_nonzero(glare))
    if n == 0 or m.ndim == 2:
        return 1.0
    return float(np.count_nonzero(m.min(axis=2)[glare] > 127)) / n


def mask_style(share: float) -> str:
    """``"red"``, ``"mixed"`` or ``"white"`` for a mask's :func:`mask_white_share`."""
    if share < RED_BELOW:
        return "red"
    return "white" if share >= WHITE_FROM else "mixed"


def load_mask(path: str | os.PathLike[str], size: tuple[int, int] | None = None) -> np.ndarray:
    """Read and binarize a mask: ``-> (H, W) bool``.

    Args:
        path: the mask file.
        size: ``(width, height)`` of its image; a mask of another size is resized to it
            with nearest-neighbour and a :class:`MaskSizeWarning`.
    """
    return _fit_mask(read_image(path), size, path)


def _fit_mask(raw: np.ndarray, size: tuple[int, int] | None, path: object) -> np.ndarray:
    """:func:`load_mask` of an already read mask file ``raw``."""
    m = binarize_mask(raw)
    if size is not None and (m.shape[1], m.shape[0]) != tuple(size):
        warnings.warn(
            f"{path}: mask is {m.shape[1]}x{m.shape[0]} but its image is {size[0]}x{size[1]}; "
            "resized with nearest-neighbour",
            MaskSizeWarning,
            stacklevel=3,
        )
        m = cv2.resize(m.astype(np.uint8), tuple(size), interpolation=cv2.INTER_NEAREST) > 0
    return m


def _read_pair(sample: Sample) -> tuple[np.ndarray, np.ndarray]:
    """The image and the mask file of a complete sample, as read."""
    if sample.image is None or sample.mask is None:
        raise DatasetError(f"{sample.id}: incomplete sample (image or mask missing)")
    return read_image(sample.image), read_image(sample.mask)


def load_sample(sample: Sample) -> tuple[np.ndarray, np.ndarray]:
    """Image ``(H, W, 3) uint8`` RGB and mask ``(H, W) bool`` of a complete sample."""
    image, raw = _read_pair(sample)
    return image, _fit_mask(raw, (image.shape[1], image.shape[0]), sample.mask)


def load_sample_and_style(sample: Sample) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`load_sample` and the mask file's :func:`mask_white_share`, from one read."""
    image, raw = _read_pair(sample)
    mask = _fit_mask(raw, (image.shape[1], image.shape[0]), sample.mask)
    return image, mask, mask_white_share(raw)


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) as displayed (EXIF orientation applied), read from the header only."""
    try:
        with Image.open(path) as im:
            w, h = im.size
            orientation = im.getexif().get(0x0112, 1)
    except (OSError, ValueError) as exc:
        raise ImageReadError(path, f"cannot read image header ({exc})") from exc
    return (h, w) if orientation in (5, 6, 7, 8) else (w, h)


@dataclass
class DatasetReport:
    """What :func:`check_dataset` found. ``usable`` are the ids of pairs that can be used."""

    root: str
    folders: int
    usable: list[str]
    problems: list[Problem] = field(default_factory=list)
    width_range: tuple[int, int] = (0, 0)
    height_range: tuple[int, int] = (0, 0)
    glare_fraction: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["pairs"] = len(self.usable)
        return d

    def to_text(self) -> str:
        lines = [
            f"dataset: {self.root}",
            f"sample folders: {self.folders}",
            f"usable pairs: {len(self.usable)}",
        ]
        if self.problems:
            lines.append(f"problems ({len(self.problems)}):")
            for p in self.problems:
                tag = "resolved, pair used" if p.usable else "skipped"
                lines.append(f"  {p.id}: {p.kind}: {p.message} [{tag}]")
        else:
            lines.append("problems: none")
        if self.usable:
            lines.append(
                f"image width: {self.width_range[0]}..{self.width_range[1]} px, "
                f"height: {self.height_range[0]}..{self.height_range[1]} px"
            )
            g = self.glare_fraction
            lines.append(
                "glare fraction per image: "
                f"min {g['min']:.2%}, 25% {g['p25']:.2%}, median {g['median']:.2%}, "
                f"75% {g['p75']:.2%}, max {g['max']:.2%}, mean {g['mean']:.2%}; "
                f"empty masks: {int(g['empty'])}"
            )
        return "\n".join(lines)


def check_dataset(root: str | os.PathLike[str], progress: bool = False) -> DatasetReport:
    """Inspect every sample: completeness, readability, sizes, glare fraction.

    Never raises for a bad sample: it becomes a :class:`Problem`. Raises DatasetError only
    when ``root`` is not a dataset folder at all.
    """
    from tqdm import tqdm

    samples = find_samples(root)
    usable: list[str] = []
    problems: list[Problem] = []
    widths: list[int] = []
    heights: list[int] = []
    fractions: list[float] = []
    for s in tqdm(samples, desc="checking", unit="pair", disable=not progress):
        if s.image is None:
            problems.append(Problem(s.id, "missing image", "no file in images/", False))
            continue
        if s.mask is None:
            problems.append(Problem(s.id, "missing mask", "no file in masks/", False))
            continue
        try:
            w, h = _image_size(s.image)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", MaskSizeWarning)
                mask = load_mask(s.mask, (w, h))
        except ImageReadError as exc:
            problems.append(Problem(s.id, "unreadable", str(exc), False))
            continue
        for wmsg in caught:
            if issubclass(wmsg.category, MaskSizeWarning):
                text = str(wmsg.message).split(": ", 1)[-1]
                problems.append(Problem(s.id, "mask size differs", text, True))
        usable.append(s.id)
        widths.append(w)
        heights.append(h)
        fractions.append(float(mask.mean()))
    report = DatasetReport(str(root), len(samples), usable, problems)
    if usable:
        f = np.asarray(fractions)
        report.width_range = (min(widths), max(widths))
        report.height_range = (min(heights), max(heights))
        report.glare_fraction = {
            "min": float(f.min()),
            "p25": float(np.percentile(f, 25)),
            "median": float(np.median(f)),
            "p75": float(np.percentile(f, 75)),
            "max": float(f.max()),
            "mean": float(f.mean()),
            "empty": float((f == 0).sum()),
        }
    return report


def make_folds(ids: list[str], k: int = 8, seed: int = 0) -> list[list[str]]:
    """Split ``ids`` into ``k`` folds by a seeded shuffle; sizes differ by at most one.

    The ids are sorted first, so the folds depend only on the set of ids, ``k`` and ``seed``.

    >>> make_folds(["a", "b", "c", "d"], k=2, seed=0)
    [['a', 'c'], ['b', 'd']]
    """
    if k < 2:
        raise ValueError(f"k must be >= 2, got {k}")
    if len(ids) < k:
        raise ValueError(f"cannot make {k} folds from {len(ids)} samples")
    order = sorted(set(ids))
    perm = np.random.default_rng(seed).permutation(len(order))
    return [sorted(order[i] for i in chunk) for chunk in np.array_split(perm, k)]


def save_folds(path: str | os.PathLike[str], folds: list[list[str]], **meta: Any) -> None:
    """Write folds as JSON (atomically) with any extra metadata."""
    doc = {**meta, "k": len(folds), "folds": folds}
    write_json(path, doc)


def load_folds(path: str | os.PathLike[str]) -> list[list[str]]:
    """Read folds written by :func:`save_folds`; checks that no id is in two folds."""
    doc = json.loads(Path(path).read_text())
    folds = [list(map(str, f)) for f in doc["folds"]]
    seen: set[str] = set()
    for f in folds:
        dup = seen.intersection(f)
        if dup:
            raise DatasetError(f"{path}: ids in more than one fold: {sorted(dup)[:5]}")
        seen.update(f)
    return folds
