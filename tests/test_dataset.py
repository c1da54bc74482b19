from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from glaredet.dataset import (
    MaskSizeWarning,
    binarize_mask,
    check_dataset,
    find_samples,
    load_folds,
    load_mask,
    load_sample,
    load_sample_and_style,
    make_folds,
    mask_style,
    mask_white_share,
)
from glaredet.errors import DatasetError
from glaredet.io import write_image

FOLDS = Path(__file__).resolve().parents[1] / "results" / "folds.json"


def _make_dataset(root: Path, n: int = 4) -> Path:
    rng = np.random.default_rng(0)
    for i in range(n):
        d = root / "RGB" / f"try_{i:03d}"
        (d / "images").mkdir(parents=True)
        (d / "masks").mkdir(parents=True)
        write_image(d / "images" / f"try_{i:03d}.jpg", rng.integers(0, 256, (20, 30, 3), np.uint8))
        m = np.zeros((20, 30, 3), np.uint8)
        m[5:10, 5:10] = (255, 0, 0)  # red, as some released masks are
        write_image(d / "masks" / f"try_{i:03d}_GT.png", m)
    return root


def test_binarize_red_and_pink_are_glare():
    m = np.zeros((1, 4, 3), np.uint8)
    m[0, 0] = (255, 0, 0)
    m[0, 1] = (255, 160, 200)
    m[0, 2] = (120, 120, 120)  # JPEG noise, below threshold
    m[0, 3] = (255, 255, 255)
    assert binarize_mask(m).tolist() == [[True, True, False, True]]


def test_synthetic_layout(tmp_path):
    root = _make_dataset(tmp_path)
    assert [s.id for s in find_samples(root)] == [f"try_{i:03d}" for i in range(4)]
    image, mask = load_sample(find_samples(root / "RGB")[0])
    assert image.shape == (20, 30, 3) and mask.shape == (20, 30) and mask.sum() == 25


def test_missing_image_and_resized_mask_are_reported(tmp_path):
    root = _make_dataset(tmp_path)
    (root / "RGB/try_001/images/try_001.jpg").unlink()
    write_image(root / "RGB/try_002/masks/try_002_GT.png", np.zeros((40, 60, 3), np.uint8))
    rep = check_dataset(root)
    assert rep.usable == ["try_000", "try_002", "try_003"]
    kinds = {p.id: (p.kind, p.usable) for p in rep.problems}
    assert kinds == {"try_001": ("missing image", False), "try_002": ("mask size differs", True)}
    with pytest.warns(MaskSizeWarning):
        m = load_mask(root / "RGB/try_002/masks/try_002_GT.png", (30, 20))
    assert m.shape == (20, 30)


def test_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="no sample folders"):
        find_samples(tmp_path)
    with pytest.raises(DatasetError, match="no such folder"):
        find_samples(tmp_path / "nope")


def test_folds_are_a_seeded_partition():
    ids = [f"s{i}" for i in range(23)]
    folds = make_folds(ids, k=8, seed=3)
    assert sorted(x for f in folds for x in f) == sorted(ids)
    assert {len(f) for f in folds} <= {2, 3}
    assert make_folds(list(reversed(ids)), k=8, seed=3) == folds
    assert make_folds(ids, k=8, seed=4) != folds
    with pytest.raises(ValueError):
        make_folds(ids[:3], k=8)


# ------------------------------------------------------------- the real dataset
@pytest.mark.slow
def test_real_dataset_report(real_report):
    rep = real_report
    assert len(rep.usable) == 199 and rep.folders == 200
    by_id = {p.id: p for p in rep.problems}
    assert by_id["try_102"].kind == "missing image" and not by_id["try_102"].usable
    assert by_id["try_017"].kind == "mask size differs" and by_id["try_017"].usable
    assert "try_102" not in rep.usable and "try_017" in rep.usable
    assert rep.width_range == (168, 5184) and rep.height_range == (100, 3456)
    assert rep.glare_fraction["empty"] == 0
    json.dumps(rep.to_json())


def test_real_red_mask_is_not_empty(dataset_dir):
    s = {x.id: x for x in find_samples(dataset_dir)}["try_001"]
    raw = np.asarray(__import__("PIL.Image", fromlist=["Image"]).open(s.mask).convert("L"))
    m = load_mask(s.mask)
    assert m.mean() > 0.001
    assert (raw > 127).sum() < m.sum()  # the naive grayscale rule loses this red mask


def test_real_try_017_mask_resized(dataset_dir):
    s = {x.id: x for x in find_samples(dataset_dir)}["try_017"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        image, mask = load_sample(s)
    assert mask.shape == image.shape[:2] == (506, 900)
    assert any(issubclass(w.category, MaskSizeWarning) for w in caught)


def test_committed_folds_cover_every_pair_once(real_report):
    folds = load_folds(FOLDS)
    assert len(folds) == 8
    flat = [x for f in folds for x in f]
    assert len(flat) == len(set(flat)) == 199
    assert set(flat) == set(real_report.usable)
    assert folds == make_folds(flat, k=8, seed=json.loads(FOLDS.read_text())["seed"])


def _mask(white: int, red: int, pink: int = 0) -> np.ndarray:
    """A 10x10 mask with ``white`` white, ``red`` pure red and ``pink`` (255, 160, 160)
    pixels, JPEG-like noise on the background (never above 127)."""
    m = np.random.default_rng(0).integers(0, 60, (10, 10, 3)).astype(np.uint8)
    flat = m.reshape(-1, 3)
    flat[:white] = (250, 252, 248)
    flat[white : white + red] = (255, 3, 1)
    flat[white + red : white + red + pink] = (255, 160, 160)
    return m


def test_white_share_counts_white_among_glare_pixels():
    assert mask_white_share(_mask(30, 0)) == 1.0
    assert mask_white_share(_mask(0, 40)) == 0.0
    assert mask_white_share(_mask(10, 30)) == pytest.approx(0.25)
    assert mask_white_share(_mask(0, 10, pink=10)) == pytest.approx(0.5)  # pink: all > 127
    assert mask_white_share(np.zeros((4, 4, 3), np.uint8)) == 1.0  # glare-free: not red
    gray = np.zeros((4, 4), np.uint8)
    gray[0, :2] = 200  # a single-channel mask draws its glare white
    assert mask_white_share(gray) == 1.0


def test_mask_styles_by_white_share():
    assert mask_style(0.0) == "red" and mask_style(0.049) == "red"
    assert mask_style(0.05) == "mixed" and mask_style(0.94) == "mixed"
    assert mask_style(0.95) == "white" and mask_style(1.0) == "white"


def test_load_sample_and_style_is_load_sample_plus_the_white_share(tmp_path):
    root = _make_dataset(tmp_path)
    for s in find_samples(root):
        image, mask, share = load_sample_and_style(s)
        i2, m2 = load_sample(s)
        assert np.array_equal(image, i2) and np.array_equal(mask, m2)
        assert share == mask_white_share(np.asarray(Image.open(s.mask).convert("RGB")))
