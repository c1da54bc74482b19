"""lab.studies.map_scale: a map through a coarser scale, checked by hand."""

import numpy as np
import pytest

from lab.studies.map_scale import coarser


def _logit(p):
    return np.log(p) - np.log1p(-p)


def _sigmoid(z):
    return 1 / (1 + np.exp(-z))


def test_factor_one_is_the_map_itself():
    p = np.random.default_rng(0).random((7, 5)).astype(np.float32)
    assert coarser(p, 1) is p


def test_a_constant_map_stays_constant_and_sizes_are_kept():
    for shape in [(1, 1), (5, 3), (16, 24)]:
        out = coarser(np.full(shape, 0.8, np.float32), 2)
        assert out.shape == shape and out.dtype == np.float32
        np.testing.assert_allclose(out, 0.8, atol=1e-6)


def test_logits_averaged_in_cells_then_bilinear_with_half_pixel_centres():
    rng = np.random.default_rng(1)
    p = rng.uniform(0.05, 0.95, (4, 4))
    z = _logit(p)
    small = z.reshape(2, 2, 2, 2).mean(axis=(1, 3))  # the 2x2 cells' mean logits
    out = coarser(p, 2)
    # pixel (0, 0) sits a quarter cell before the first cell's centre: the border's value
    assert out[0, 0] == pytest.approx(_sigmoid(small[0, 0]), abs=1e-5)
    # pixel (1, 1) sits a quarter of the way from cell (0, 0) to cell (1, 1)
    w = np.array([0.75, 0.25])
    assert out[1, 1] == pytest.approx(_sigmoid(w @ small @ w), abs=1e-5)
    assert out[2, 1] == pytest.approx(_sigmoid(w[::-1] @ small @ w), abs=1e-5)


def test_a_last_partial_cell_averages_what_it_holds():
    p = np.array([[0.2], [0.6], [0.9]])
    out = coarser(p, 2)
    z = _logit(p[:, 0])
    # cells: rows 0-1, and row 2 alone; 2 rows back to 3 (scale 2/3): row 0 maps to
    # -0.17 and row 2 to 1.17, both past the border, so each takes its cell's value
    assert out[2, 0] == pytest.approx(_sigmoid(z[2]), abs=1e-5)
    assert out[0, 0] == pytest.approx(_sigmoid((z[0] + z[1]) / 2), abs=1e-5)
