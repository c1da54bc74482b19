from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from glaredet.decision import (
    DecisionConfig,
    decide,
    feature_mask,
    grow_regions,
    otsu_threshold,
    regions,
    rescale_white,
    standout_regions,
)
from glaredet.metrics import Counts, counts, scores, summarize

# any probability map, 1x1 to 30x30
PROB_MAPS = arrays(
    np.float32,
    st.tuples(st.integers(1, 30), st.integers(1, 30)),
    elements=st.floats(0, 1, width=32),
)


def test_otsu_matches_opencv_on_uint8():
    rng = np.random.default_rng(0)
    img = np.concatenate([rng.normal(60, 10, 500), rng.normal(190, 15, 300)])
    img = np.clip(img, 0, 255).astype(np.uint8).reshape(20, 40)
    t_cv, _ = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    ours = otsu_threshold(img / 255.0) * 255
    assert abs(ours - t_cv) <= 1.5
    assert np.array_equal(img / 255.0 > otsu_threshold(img / 255.0), img > t_cv)


def test_glare_free_map_gives_no_glare():
    # Otsu alone still "finds" glare in a map of low noise; the floor removes it
    p = np.random.default_rng(0).uniform(0.0, 0.1, (40, 50)).astype(np.float32)
    plain = decide(p, DecisionConfig("otsu"))
    assert plain.has_glare and plain.mask.any()
    ours = decide(p)
    assert not ours.has_glare and not ours.mask.any() and ours.glare_fraction == 0
    assert ours.regions == []


def test_min_area_empties_small_detections():
    p = np.zeros((100, 100), np.float32)
    p[0, 0] = 0.99  # 0.01% of the image
    r = decide(p, DecisionConfig(min_area=0.001))
    assert not r.has_glare and not r.mask.any()
    p[:20, :20] = 0.95
    r = decide(p, DecisionConfig(min_area=0.001))
    assert r.has_glare and r.glare_fraction == pytest.approx(0.04, abs=1e-3)


def test_upsampling_and_regions():
    p = np.zeros((10, 20), np.float32)
    p[2:5, 3:8] = 0.9
    p[7:9, 15:19] = 0.8
    r = decide(p, out_size=(200, 100))
    assert r.mask.shape == (100, 200) and r.probability.shape == (100, 200)
    assert len(r.regions) == 2 and r.regions[0].area >= r.regions[1].area
    x, y, _w, _h = r.regions[0].bbox
    assert 25 <= x <= 35 and 15 <= y <= 25
    d = r.to_dict()
    assert d["width"] == 200 and d["height"] == 100 and len(d["regions"]) == 2


def test_feature_mask_margin():
    m = np.zeros((50, 50), bool)
    m[20:30, 20:30] = True
    f0 = feature_mask(m, 0)
    f5 = feature_mask(m, 5)
    assert f0.dtype == np.uint8 and set(np.unique(f0)) == {0, 255}
    assert (f0 == 0).sum() == 100
    assert f5[16, 25] == 0 and f5[10, 25] == 255
    kp = cv2.ORB_create().detect(np.random.default_rng(0).integers(0, 255, (50, 50), np.uint8), f5)
    assert all(f5[int(k.pt[1]), int(k.pt[0])] == 255 for k in kp)
    assert (feature_mask(np.zeros((3, 3), bool), 4) == 255).all()


def test_regions_empty():
    assert regions(np.zeros((4, 4), bool)) == []


def test_bad_decision_config():
    with pytest.raises(ValueError):
        DecisionConfig(method="magic")
    with pytest.raises(ValueError):
        DecisionConfig(p_min=2)


@settings(max_examples=40, deadline=None)
@given(PROB_MAPS)
def test_decide_any_probability_map(p):
    for method in ("otsu+floor", "otsu", "fixed"):
        r = decide(p, DecisionConfig(method))
        assert r.mask.shape == p.shape and r.mask.dtype == bool
        assert 0.0 <= r.threshold <= 1.0
        assert r.has_glare == bool(r.mask.any())
        assert r.glare_fraction == pytest.approx(r.mask.mean())
        if method == "otsu+floor":
            assert not (r.mask & (p < 0.5)).any()


def test_scores_golden():
    # hand-computed: tp=2, fp=1, fn=3, tn=4
    s = scores(Counts(2, 1, 3, 4))
    assert s["precision"] == pytest.approx(2 / 3)
    assert s["recall"] == pytest.approx(2 / 5)
    assert s["f1"] == pytest.approx(2 * (2 / 3) * (2 / 5) / (2 / 3 + 2 / 5))
    assert s["accuracy"] == pytest.approx(6 / 10)
    assert s["iou"] == pytest.approx(2 / 6)


def test_scores_empty_prediction():
    s = scores(counts(np.zeros((3, 3), bool), np.eye(3, dtype=bool)))
    assert s["precision"] == 0 and s["f1"] == 0 and s["recall"] == 0


def test_summarize_pooled_and_folds():
    recs = []
    for i, c in enumerate([Counts(1, 1, 0, 8), Counts(3, 0, 1, 6)]):
        recs.append({**scores(c), **c.to_dict(), "fold": i})
    s = summarize(recs)
    assert s["images"] == 2
    assert s["f1"] == pytest.approx(
        (scores(Counts(1, 1, 0, 8))["f1"] + scores(Counts(3, 0, 1, 6))["f1"]) / 2
    )
    assert s["pooled_precision"] == pytest.approx(4 / 5)
    assert s["pooled_recall"] == pytest.approx(4 / 5)
    assert "f1_fold_std" in s


@settings(max_examples=150, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(1, 40), st.integers(1, 40))))
def test_regions_match_an_independent_labelling(mask):
    ndimage = pytest.importorskip("scipy.ndimage")
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), int))
    want = []
    for k in range(1, n + 1):
        ys, xs = np.nonzero(labels == k)
        bbox = (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
        want.append((bbox, len(xs), (xs.mean(), ys.mean())))
    got = regions(mask)
    assert sorted((r.bbox, r.area) for r in got) == sorted((w[0], w[1]) for w in want)
    assert [r.area for r in got] == sorted((r.area for r in got), reverse=True)
    cents = sorted(r.centroid for r in got)
    for c, w in zip(cents, sorted(w[2] for w in want), strict=True):
        assert c == pytest.approx(w, abs=0.01)


def test_white_clipping_check_keeps_white_glare_and_drops_an_orange_sky():
    p = np.zeros((20, 40), np.float32)
    p[5:15, 2:12] = 0.95  # white, clipped: glare
    p[5:15, 25:35] = 0.95  # orange, red channel clipped only: a sunset sky
    img = np.full((20, 40, 3), 90, np.uint8)
    img[5:15, 2:12] = 255
    img[5:15, 25:35] = (255, 160, 40)
    white = decide(p, DecisionConfig(p_min=0.5, min_area=0.0), image=img)
    assert white.mask[:, :20].sum() == 100 and not white.mask[:, 20:].any()
    anyc = decide(
        p,
        DecisionConfig(p_min=0.5, min_area=0.0, saturation_channel="max", saturation_level=250),
        image=img,
    )
    assert anyc.mask.sum() == 200
    with pytest.raises(ValueError, match="saturation_channel"):
        DecisionConfig(saturation_channel="mean")


def test_surround_check_keeps_a_light_source_and_drops_a_blown_out_field():
    p = np.zeros((40, 60), np.float32)
    p[5:15, 5:15] = 0.95  # a white light source on a dark background: glare
    p[25:35, 30:50] = 0.95  # a white patch inside a larger white field: blown out
    img = np.full((40, 60, 3), 60, np.uint8)
    img[5:15, 5:15] = 255
    img[20:40, 20:60] = 250  # the field, larger than the detected patch
    img[25:35, 30:50] = 255
    base = DecisionConfig(p_min=0.5, min_area=0.0, min_saturated=0.0)
    off = decide(p, base, image=img)
    assert off.mask.sum() == 100 + 200
    on = decide(p, DecisionConfig(p_min=0.5, min_area=0.0, max_surround=220), image=img)
    assert on.mask[:20, :20].sum() == 100 and not on.mask[20:, 20:].any()
    # a region filling the frame has no surround inside it and is kept
    white = np.full((8, 8), 255, np.uint8)
    assert standout_regions(np.ones((8, 8), bool), white, 220).all()
    assert standout_regions(np.ones((8, 8), bool), white, 256).all()
    with pytest.raises(ValueError, match="max_surround"):
        DecisionConfig(max_surround=300)


def test_decision_from_a_legacy_config_means_the_value_channel():
    old = {"method": "otsu+floor", "p_min": 0.7, "min_area": 0.01, "min_saturated": 0.005}
    d = DecisionConfig.from_dict(old)
    assert (d.saturation_channel, d.saturation_level) == ("max", 250)
    new = DecisionConfig(saturation_channel="min", saturation_level=225)
    assert DecisionConfig.from_dict(new.to_dict()) == new


@settings(max_examples=200, deadline=None)
@given(
    arrays(
        st.sampled_from([np.float32, np.float64]),
        st.integers(1, 300),
        elements=st.floats(-0.5, 1.5, width=32) | st.sampled_from([0.0, 0.5, 1.0, 255 / 256]),
    )
)
def test_fast_histogram_equals_numpys(p):
    """Otsu's histogram by bincount gives numpy's histogram of the clipped values, bin for bin."""
    from glaredet.decision import _histogram01

    expected = np.histogram(np.clip(p.astype(np.float64), 0, 1), bins=256, range=(0.0, 1.0))[0]
    assert np.array_equal(_histogram01(p, 256), expected)
    q = p.copy()
    q[0] = np.nan  # left out, as numpy does
    expected_nan = np.histogram(np.clip(q.astype(np.float64), 0, 1), bins=256, range=(0.0, 1.0))[0]
    assert np.array_equal(_histogram01(q, 256), expected_nan)
    assert np.array_equal(
        _histogram01(p, 100),
        np.histogram(np.clip(p.astype(np.float64), 0, 1), bins=100, range=(0.0, 1.0))[0],
    )


@pytest.mark.parametrize("level", [128, 200, 235, 254])
def test_rescale_white_matches_a_float_reference(level):
    img = np.random.default_rng(level).integers(0, 256, (9, 7, 3), dtype=np.uint8)
    ref = np.clip(np.rint(img.astype(np.float64) * 255 / level), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(rescale_white(img, level), ref)
    assert rescale_white(img, 255) is img


@given(
    arrays(np.uint8, st.tuples(st.integers(1, 6), st.integers(1, 6), st.just(3))),
    st.integers(128, 255),
)
def test_rescale_white_keeps_order_and_never_darkens(img, level):
    out = rescale_white(img, level)
    assert out.shape == img.shape and out.dtype == np.uint8
    assert np.all(out >= img)
    a, b = img.ravel().astype(int), out.ravel().astype(int)
    assert np.all(np.sign(a[:, None] - a[None, :]) * (b[:, None] - b[None, :]) >= 0)


def test_white_level_must_be_a_clipping_level():
    with pytest.raises(ValueError, match="white_level"):
        DecisionConfig(white_level=100)
    with pytest.raises(ValueError, match="white_level"):
        DecisionConfig(white_level=256)


def test_white_level_lets_a_camera_that_clips_low_pass_the_checks():
    # a bright disc that clips at 235 (limited-range white) on a dark frame
    yy, xx = np.mgrid[:40, :40]
    disc = (yy - 20) ** 2 + (xx - 20) ** 2 < 8**2
    prob = np.where(disc, 0.95, 0.02).astype(np.float32)
    rule = DecisionConfig(p_min=0.5, min_area=0.01, min_saturated=0.5, max_surround=240)
    for top, found_at_235 in ((235, True), (200, False)):
        img = np.full((40, 40, 3), 40, np.uint8)
        img[disc] = top
        assert not decide(prob, rule, image=img).has_glare  # nothing reaches 245
        assert decide(prob, replace(rule, white_level=235), image=img).has_glare is found_at_235


def test_upsample_is_the_bilinear_map_clipped_to_unit_range():
    """Overshoot is impossible for bilinear weights, so the clip only guards inputs outside
    [0, 1]; the values inside match a plain float64 bilinear reference of a 2x2 map."""
    from glaredet.decision import upsample

    prob = np.array([[0.0, 1.0], [1.0, 0.0]], np.float32)
    up = upsample(prob, (4, 4))
    assert up.shape == (4, 4) and up.dtype == np.float32
    # cv2's half-pixel centres: output x = 0..3 samples input x = (x + 0.5) / 2 - 0.5
    xs = np.clip((np.arange(4) + 0.5) / 2 - 0.5, 0, 1)
    ref = (1 - xs)[:, None] * xs[None, :] + xs[:, None] * (1 - xs)[None, :]
    np.testing.assert_allclose(up, ref, atol=1e-6)
    wild = upsample(np.array([[-0.5, 2.0]], np.float32), (3, 2))
    assert wild.min() >= 0.0 and wild.max() <= 1.0


@settings(max_examples=150, deadline=None)
@given(
    PROB_MAPS,
    st.floats(0.7, 1.0),
    st.floats(0.0, 0.7),
)
def test_grow_regions_matches_an_independent_labelling(p, seed_level, level):
    """The grown mask is every 8-connected region of ``p >= level`` (scipy's labelling)
    that holds a seed pixel, and nothing else."""
    ndimage = pytest.importorskip("scipy.ndimage")
    seeds = p >= seed_level
    labels, _ = ndimage.label(p >= level, structure=np.ones((3, 3), int))
    want = np.isin(labels, np.unique(labels[seeds])) & (labels > 0)
    got = grow_regions(seeds, p, level)
    assert got.dtype == bool and got.shape == p.shape
    np.testing.assert_array_equal(got, want)


def test_growth_extends_found_regions_but_adds_no_region_and_flags_no_frame():
    p = np.zeros((40, 40), np.float32)
    p[5:25, 5:25] = 0.4  # the found region's faint halo
    p[10:20, 10:20] = 0.9  # its core: above the floor
    p[30:38, 30:38] = 0.45  # a faint blob of its own, never above the floor
    base = DecisionConfig(p_min=0.6, min_area=0.01, min_saturated=0.0)
    plain = decide(p, base)
    grown = decide(p, replace(base, grow_to=0.3))
    assert plain.mask.sum() == 100 and grown.mask.sum() == 400  # the halo joins the core
    assert not grown.mask[30:38, 30:38].any()  # the blob touches no found region
    assert len(grown.regions) == 1 and grown.glare_fraction == pytest.approx(400 / 1600)
    assert grown.found_fraction == pytest.approx(100 / 1600) and plain.found_fraction is None
    assert grown.threshold == plain.threshold
    # a frame without a found region stays glare-free however low the growth level
    faint = np.where(p > 0.5, 0.0, p).astype(np.float32)
    assert not decide(faint, replace(base, grow_to=0.0)).has_glare
    # at or above the applied threshold nothing grows; out of range is refused
    assert np.array_equal(decide(p, replace(base, grow_to=0.95)).mask, plain.mask)
    with pytest.raises(ValueError, match="grow_to"):
        DecisionConfig(grow_to=1.5)


def test_growth_is_at_the_output_size():
    p = np.zeros((10, 10), np.float32)
    p[2:8, 2:8] = 0.4
    p[4:6, 4:6] = 0.95
    d = DecisionConfig(p_min=0.6, min_area=0.0, min_saturated=0.0, grow_to=0.3)
    r = decide(p, d, out_size=(40, 40))
    assert r.mask.shape == (40, 40)
    want = grow_regions(r.probability >= r.threshold, r.probability, 0.3)
    np.testing.assert_array_equal(r.mask, want)


# maps on a 1/64 grid: no value sits within rounding of an Otsu edge (multiples of 1/256)
COARSE_MAPS = arrays(
    np.float32,
    st.tuples(st.integers(1, 24), st.integers(1, 24)),
    elements=st.integers(0, 64).map(lambda k: k / 64),
)


@settings(max_examples=150, deadline=None)
@given(
    COARSE_MAPS,
    st.integers(1, 80),
    st.integers(1, 80),
    st.sampled_from(["otsu+floor", "otsu", "fixed"]),
)
def test_network_scale_mask_is_the_cut_of_the_resized_map(prob, out_w, out_h, method):
    """Without checks or growth, the mask decided at network scale and brought to any
    output size is exactly the cut of the bilinearly resized map (the decision's
    threshold applied at the output), whenever the frame has glare: nothing lost at the
    edges, nothing added."""
    from glaredet.decision import cut, threshold_for, upsample

    d = DecisionConfig(method=method, p_min=0.5, min_area=0.0, min_saturated=0)
    r = decide(prob, d, out_size=(out_w, out_h), with_regions=False)
    assert r.mask.shape == (out_h, out_w) and r.probability.shape == (out_h, out_w)
    if r.has_glare:
        t, t_otsu = threshold_for(prob, d)
        want = cut(upsample(prob, (out_w, out_h)), t, t_otsu, method)
        assert np.array_equal(r.mask, want)
    else:
        assert not r.mask.any()


def test_network_scale_regions_are_scaled_to_the_output():
    """Regions are found on the network's map and scaled: a 4x5 px block at network scale
    is a 16x20 px box at 4x, of 16x its area, centred where the block is."""
    prob = np.zeros((20, 30), np.float32)
    prob[4:9, 10:14] = 1.0
    d = DecisionConfig(method="fixed", p_min=0.5, min_area=0.0, min_saturated=0)
    small = decide(prob, d)
    big = decide(prob, d, out_size=(120, 80))
    assert [r.bbox for r in small.regions] == [(10, 4, 4, 5)]
    (r,) = big.regions
    assert r.bbox == (40, 16, 16, 20) and r.area == 16 * 20
    assert r.centroid == (47.5, 25.5)  # the centre of x 40..55, y 16..35
    _, xs = np.nonzero(big.mask)
    assert xs.min() >= 40 - 2 and xs.max() <= 40 + 16 + 1  # the smooth edge stays within a pixel


@pytest.mark.parametrize("removed", [0.95, 0.52])
def test_a_region_the_checks_removed_stays_out_at_the_output_size(removed):
    """A region removed at network scale (not washed out) does not come back through the
    resized map's cut, even right beside a kept one, and even when it barely passes the
    threshold (0.52 against 0.5)."""
    prob = np.zeros((24, 32), np.float32)
    prob[5:12, 4:10] = 0.95  # washed out below: kept
    prob[5:12, 12:18] = removed  # two pixels apart, grey below: removed
    image = np.full((24, 32, 3), 90, np.uint8)
    image[5:12, 4:10] = 255
    d = DecisionConfig(p_min=0.5, min_area=0.0, min_saturated=0.5)
    r = decide(prob, d, out_size=(128, 96), image=image)
    assert r.has_glare and len(r.regions) == 1 and r.threshold == 0.5
    assert not r.mask[:, 12 * 4 + 4 :].any() and r.mask[30, 25]


def _standout_by_full_map(mask, white, max_surround):
    """standout_regions as first written: each ring drawn over the whole map."""
    from glaredet.decision import SURROUND_RING

    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    inner, outer = (np.ones((2 * r + 1, 2 * r + 1), np.uint8) for r in SURROUND_RING)
    keep = np.zeros(n, bool)
    for i in range(1, n):
        region = (labels == i).astype(np.uint8)
        ring = (cv2.dilate(region, outer) > 0) & ~(cv2.dilate(region, inner) > 0)
        keep[i] = not ring.any() or float(np.median(white[ring])) < max_surround
    return keep[labels]


MASKS_AND_WHITES = st.tuples(st.integers(1, 40), st.integers(1, 40)).flatmap(
    lambda hw: st.tuples(
        arrays(np.bool_, hw, elements=st.booleans()),
        arrays(np.uint8, (*hw, 3), elements=st.sampled_from([0, 120, 200, 240, 250, 255])),
    )
)


@settings(max_examples=150, deadline=None)
@given(MASKS_AND_WHITES, st.sampled_from([200, 240, 250]))
def test_standout_rings_drawn_in_each_box_are_the_full_map_rings(mask_image, level):
    mask, image = mask_image
    white = image.min(axis=2)
    assert np.array_equal(
        standout_regions(mask, white, level), _standout_by_full_map(mask, white, level)
    )


@settings(max_examples=150, deadline=None)
@given(
    MASKS_AND_WHITES,
    st.sampled_from(["min", "max"]),
    st.sampled_from([0.0, 0.005, 0.5]),
    st.sampled_from([240, 256]),
)
def test_both_checks_on_one_labelling_are_the_checks_in_turn(mask_image, channel, share, surround):
    """The decision labels the mask once for both checks; what it keeps is what the two
    public checks keep one after the other."""
    from glaredet.decision import _checked, saturated_regions, washed_out_map

    mask, image = mask_image
    d = DecisionConfig(saturation_channel=channel, min_saturated=share, max_surround=surround)
    want = mask
    if share > 0:
        want = saturated_regions(want, washed_out_map(image, channel), d.saturation_level, share)
    if surround < 256:
        want = standout_regions(want, washed_out_map(image, "min"), surround)
    assert np.array_equal(_checked(mask.copy(), d, image), want)


def _full_frame_mask(mask, cut_out):
    """The output mask by the whole-frame path, as an independent reference: the mask
    dilated by one pixel, resized (nearest) to the output, and the output's cut inside."""
    import cv2

    near = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8))
    h, w = cut_out.shape
    return cut_out & cv2.resize(near, (w, h), interpolation=cv2.INTER_NEAREST_EXACT).astype(bool)


@settings(max_examples=200, deadline=None)
@given(
    COARSE_MAPS,
    st.integers(1, 90),
    st.integers(1, 90),
    st.integers(0, 2**31 - 1),
)
def test_output_mask_checked_near_what_was_left_out_is_the_whole_frame_one(
    prob, out_w, out_h, seed
):
    """to_output_size with the candidates (the decision's path) checks only the output
    rows near the candidates that the mask left out; the mask is the same as the
    whole-frame path's, whatever was left out (nothing, a few pixels, most)."""
    from glaredet.decision import ROUNDING, cut, threshold_for, to_output_size, upsample

    d = DecisionConfig(method="otsu+floor", p_min=0.5, min_area=0.0, min_saturated=0)
    t, t_otsu = threshold_for(prob, d)
    small = cut(prob, t, t_otsu, d.method)
    rng = np.random.default_rng(seed)
    mask = small & (rng.random(small.shape) < rng.choice([0.0, 0.5, 0.95, 1.0]))
    cut_out = cut(upsample(prob, (out_w, out_h)), t, t_otsu, d.method)
    want = _full_frame_mask(mask, cut_out.copy())
    got = to_output_size(mask, cut_out.copy(), prob >= max(t, t_otsu) - ROUNDING)
    assert np.array_equal(got, want)
    assert np.array_equal(to_output_size(mask, cut_out.copy()), want)  # without the cut


def test_nearest_index_is_what_cv2_reads():
    """_nearest_index, the columns the window reads, agrees with cv2's own nearest resize
    for shrinking, growing and odd ratios."""
    import cv2

    from glaredet.decision import _nearest_index

    for n, big in [(1, 7), (5, 5), (7, 3), (90, 1080), (160, 1920), (256, 5184), (3, 1000)]:
        row = np.arange(n, dtype=np.uint16)[None, :]
        want = cv2.resize(row, (big, 1), interpolation=cv2.INTER_NEAREST_EXACT)[0]
        assert np.array_equal(_nearest_index(n, big), want.astype(np.intp))


@settings(max_examples=300, deadline=None)
@given(
    COARSE_MAPS,
    st.integers(1, 90),
    st.integers(1, 90),
    st.sampled_from(["otsu+floor", "otsu", "fixed"]),
    st.sampled_from([1.0, 0.3]),
    st.integers(0, 2**31 - 1),
)
def test_decided_output_mask_is_the_whole_frame_one(prob, out_w, out_h, method, grow, seed):
    """decide's mask at an output size is the whole-frame path's (the network-scale mask
    dilated, resized nearest, inside the cut of the resized map) for every method, with
    growth, and with regions removed by the white-clipping check."""
    from glaredet.decision import cut, upsample

    rng = np.random.default_rng(seed)
    image = np.where(rng.random((*prob.shape, 1)) < 0.5, 255, 60).astype(np.uint8)
    image = np.repeat(image, 3, axis=2)
    d = DecisionConfig(method=method, p_min=0.5, min_area=0.0, min_saturated=0.5, grow_to=grow)
    small = decide(prob, d, image=image, with_regions=False)
    big = decide(prob, d, out_size=(out_w, out_h), image=image, with_regions=False)
    up = upsample(prob, (out_w, out_h))
    if small.mask.any() and grow < small.threshold:
        cut_out = up >= grow
    else:
        cut_out = cut(up, small.threshold, small.otsu_threshold, method)
    assert np.array_equal(big.mask, _full_frame_mask(small.mask, cut_out))


@pytest.mark.parametrize("shape", [(510, 512), (600, 600)])
def test_regions_count_every_region_of_the_most_fragmented_mask(shape):
    """One pixel in every 2x2 block: the most 8-connected regions a mask can hold, just
    under 16-bit labels (510 x 512: 65,280) and past them (600 x 600: 90,000)."""
    mask = np.zeros(shape, bool)
    mask[::2, ::2] = True
    found = regions(mask)
    assert len(found) == mask.sum() and {r.area for r in found} == {1}
    ys, xs = np.nonzero(mask)
    assert {r.bbox for r in found} == {(int(x), int(y), 1, 1) for y, x in zip(ys, xs, strict=True)}
    from glaredet.decision import _components

    labels, stats = _components(mask)
    assert labels.max() == mask.sum() and len(stats) == mask.sum() + 1
