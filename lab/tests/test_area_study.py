"""The area-matched cut and the nested share line of lab/studies/area.py."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from lab.studies import area as sa
from lab.studies import common


@settings(max_examples=80, deadline=None)
@given(
    st.integers(1, 20),
    st.integers(1, 20),
    st.floats(0.0, 1.0),
    st.integers(0, 2**31 - 1),
)
def test_area_cut_keeps_the_asked_share(h, w, share, seed):
    """With distinct values, ``prob >= t`` keeps exactly ceil(share * n) pixels (at least
    one, and share clipped below at SHARE_MIN)."""
    rng = np.random.default_rng(seed)
    prob = rng.permutation(h * w).reshape(h, w) / max(h * w - 1, 1)
    t = sa.area_cut(prob, share)
    # share * n with n = h * w, as the cut computes it (share * h * w rounds otherwise:
    # 0.025 * 12 * 10 is 3.0000000000000004, 0.025 * 120 is 3.0)
    want = max(1, int(np.ceil(max(share, sa.SHARE_MIN) * (h * w))))
    assert int(np.count_nonzero(prob >= t)) == min(want, h * w)


def test_area_cut_with_ties_keeps_at_least_the_share():
    prob = np.array([[0.9, 0.5, 0.5, 0.5], [0.1, 0.1, 0.1, 0.1]])
    t = sa.area_cut(prob, 0.25)  # two pixels asked: the tie at 0.5 keeps four
    assert t == 0.5 and np.count_nonzero(prob >= t) == 4
    assert sa.area_cut(prob, 1.0) == 0.1


def test_fit_share_recovers_a_power_law():
    means = np.geomspace(0.001, 0.5, 30)
    shares = np.exp(-0.3) * means**0.8
    a, b = sa.fit_share(means, shares)
    assert abs(a + 0.3) < 1e-9 and abs(b - 0.8) < 1e-9


def test_fitted_shares_never_use_their_own_fold():
    """Changing fold 0's shares changes no prediction for fold 0, and changes fold 1's."""
    rng = np.random.default_rng(1)
    means = rng.uniform(0.01, 0.3, 40)
    shares = np.clip(means * rng.uniform(0.5, 2, 40), 0, 1)
    folds = np.repeat([0, 1, 2, 3], 10)
    base = sa.fitted_shares(means, shares, folds)
    other = shares.copy()
    other[folds == 0] = rng.uniform(0.001, 0.9, 10)
    moved = sa.fitted_shares(means, other, folds)
    np.testing.assert_array_equal(base[folds == 0], moved[folds == 0])
    assert not np.allclose(base[folds == 1], moved[folds == 1])


def test_cut_mask_empties_what_is_under_the_minimum_area():
    up = np.zeros((10, 10), np.float32)
    up[0, 0] = 0.9
    assert not common.cut_mask(up, 0.5, 0.02).any()  # 1% < 2%
    up[0, 1] = 0.9
    assert common.cut_mask(up, 0.5, 0.02).sum() == 2
