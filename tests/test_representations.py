from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from glaredet import representations as reps
from glaredet.errors import InvalidImageError, UnknownNameError
from glaredet.synthetic import example_scene
from tests.reference import ref_contrast_raw, ref_hsv, ref_photometric


def _images():
    rng = np.random.default_rng(1)
    yield "noise", rng.integers(0, 256, (13, 21, 3), dtype=np.uint8)
    scene, _ = example_scene(40, 30, seed=3)
    yield "scene", scene
    yield "constant", np.full((9, 7, 3), 200, np.uint8)
    yield "tiny", rng.integers(0, 256, (2, 3, 3), dtype=np.uint8)
    yield "one", np.array([[[255, 10, 40]]], np.uint8)


IMAGES = dict(_images())


@pytest.mark.parametrize("name", list(IMAGES))
def test_hsv_matches_reference(name):
    img = IMAGES[name]
    ours = reps.hsv(img).astype(np.float64)
    ref = ref_hsv(img)
    dh = np.abs(ours[..., 0] - ref[..., 0])
    dh = np.minimum(dh, 1 - dh)  # hue is circular
    assert dh.max() <= 1e-4
    assert np.abs(ours[..., 1:] - ref[..., 1:]).max() <= 1e-4


@pytest.mark.parametrize("name", list(IMAGES))
@pytest.mark.parametrize("window", [17, 5])
def test_contrast_matches_reference(name, window):
    img = IMAGES[name]
    raw = reps.contrast_raw(img, window=window)
    ref = ref_contrast_raw(img, window)
    assert np.abs(raw - ref).max() <= 1e-4
    clipped = reps.contrast(img, window=window)
    assert clipped.shape == (*img.shape[:2], 1)
    assert np.abs(clipped[..., 0] - np.clip(ref, 0, 1)).max() <= 1e-4


@pytest.mark.parametrize("name", list(IMAGES))
def test_photometric_matches_reference(name):
    img = IMAGES[name]
    assert np.abs(reps.photometric(img) - ref_photometric(img)).max() <= 1e-4


def test_rgb_is_scaled():
    img = IMAGES["noise"]
    np.testing.assert_allclose(reps.rgb(img), img / 255.0, atol=1e-7)


def test_contrast_is_high_on_edges_and_zero_on_flat():
    img = np.zeros((40, 40, 3), np.uint8)
    img[:, 20:] = 255
    c = reps.contrast_raw(img)
    assert c[20, 0] < 1e-6 and c[20, 39] < 1e-6
    assert c[20, 19] > 1.0  # raw I_C may exceed 1 near a strong edge


# Documented tolerance of the paper's stride approximation (representations.contrast): on a
# natural-looking scene the mean abs error of clipped I_C at stride 4 stays below 0.02.
def test_stride_mode_approximates_exact():
    img, _ = example_scene(160, 120, seed=0)
    exact = reps.contrast(img)
    approx = reps.contrast(img, stride=4)
    assert approx.shape == exact.shape
    assert np.abs(approx - exact).mean() < 0.02
    np.testing.assert_allclose(reps.contrast(img, stride=1), exact)
    # at grid points the stride mode is exact
    np.testing.assert_allclose(approx[::4, ::4], exact[::4, ::4], atol=1e-6)


def test_compute_stacks_in_canonical_order():
    img = IMAGES["noise"]
    out = reps.compute(img, ["photometric", "rgb"])
    assert out.shape == (13, 21, 6) and out.dtype == np.float32
    np.testing.assert_allclose(out[..., :3], reps.rgb(img))
    np.testing.assert_allclose(out[..., 3:], reps.photometric(img))
    assert reps.compute(img, "contrast+hsv").shape[-1] == 4
    assert reps.compute(img, reps.NAMES).shape[-1] == 10


def test_unknown_name_lists_valid_ones():
    with pytest.raises(UnknownNameError) as exc:
        reps.compute(IMAGES["noise"], ["rgb", "depth"])
    msg = str(exc.value)
    assert "depth" in msg and all(n in msg for n in reps.NAMES)
    with pytest.raises(UnknownNameError):
        reps.canonical([])


@pytest.mark.parametrize(
    "bad",
    [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 3), np.float32), np.zeros((0, 4, 3), np.uint8)],
)
def test_bad_arrays_raise(bad):
    with pytest.raises(InvalidImageError):
        reps.compute(bad, ["rgb"])


def test_bad_window_raises():
    with pytest.raises(ValueError):
        reps.contrast(IMAGES["noise"], window=4)
    with pytest.raises(ValueError):
        reps.contrast(IMAGES["noise"], stride=0)


@settings(max_examples=40, deadline=None)
@given(
    arrays(
        np.uint8,
        st.tuples(st.integers(1, 40), st.integers(1, 40), st.just(3)),
        elements=st.integers(0, 255),
    ),
    st.sampled_from([1, 3]),
)
def test_any_image_gives_finite_values_in_range(img, stride):
    out = reps.compute(img, reps.NAMES, stride=stride)
    assert out.shape == (*img.shape[:2], 10)
    assert out.dtype == np.float32
    assert np.isfinite(out).all()
    assert out.min() >= 0.0 and out.max() <= 1.0


@pytest.mark.parametrize(
    "names", ["rgb", "rgb,photometric", "hsv,contrast", "rgb,hsv,contrast,photometric"]
)
def test_channels_first_is_the_transposed_stack(names):
    img = example_scene(53, 37, seed=3)[0]
    hwc = reps.compute(img, names)
    chw = reps.compute(img, names, channels_first=True)
    assert chw.flags.c_contiguous and chw.dtype == np.float32
    assert np.array_equal(chw, hwc.transpose(2, 0, 1))


IMAGES_ANY = arrays(
    np.uint8,
    st.tuples(st.integers(1, 30), st.integers(1, 30), st.just(3)),
    elements=st.integers(0, 255),
)


@settings(max_examples=60, deadline=None)
@given(IMAGES_ANY)
def test_saturation_alone_is_the_s_of_the_reference_hsv(img):
    assert np.allclose(reps.saturation(img), ref_hsv(img)[..., 1], atol=1e-6, rtol=0)


@settings(max_examples=40, deadline=None)
@given(IMAGES_ANY)
def test_photometric_is_the_same_alone_and_in_any_stack(img):
    """The stack shares its maps with photometric (S, contrast, RGB computed once); the
    result is the one photometric gives alone, and the reference's."""
    alone = reps.photometric(img)
    for names in (
        "photometric",
        "rgb,photometric",
        "hsv,photometric",
        "rgb,hsv,contrast,photometric",
    ):
        assert np.allclose(reps.compute(img, names)[..., -3:], alone, atol=1e-6, rtol=0)
    assert np.allclose(alone, ref_photometric(img), atol=1e-5, rtol=0)
