"""The region growth and the growth levels of lab/studies/hysteresis.py."""

from __future__ import annotations

from collections import deque

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from lab.studies import hysteresis as sh


def _flood(core: np.ndarray, low: np.ndarray) -> np.ndarray:
    """Breadth-first flood fill from every core pixel through ``low | core``, 8 neighbours."""
    allowed = low | core
    out = core.copy()
    todo = deque(zip(*np.nonzero(core), strict=True))
    h, w = core.shape
    while todo:
        y, x = todo.popleft()
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                v, u = y + dy, x + dx
                if 0 <= v < h and 0 <= u < w and allowed[v, u] and not out[v, u]:
                    out[v, u] = True
                    todo.append((v, u))
    return out


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 14),
    st.integers(1, 14),
    st.floats(0.2, 0.8),
    st.floats(0.0, 0.3),
    st.integers(0, 2**31 - 1),
)
def test_grow_is_a_flood_fill_from_the_core(h, w, p_low, p_core, seed):
    rng = np.random.default_rng(seed)
    low = rng.random((h, w)) < p_low
    core = rng.random((h, w)) < p_core
    np.testing.assert_array_equal(sh.grow(core, low), _flood(core, low))


def test_grow_adds_no_region_without_a_seed():
    """Two blobs above the low level, one seeded: only that one is kept, seed included."""
    low = np.zeros((10, 20), bool)
    low[2:8, 1:6] = True
    low[2:8, 12:18] = True
    core = np.zeros_like(low)
    core[4, 3] = True
    core[0, 19] = True  # a seed outside every low blob stays, alone
    got = sh.grow(core, low)
    want = np.zeros_like(low)
    want[2:8, 1:6] = True
    want[0, 19] = True
    np.testing.assert_array_equal(got, want)
    assert not sh.grow(np.zeros_like(low), low).any()


def test_growth_levels():
    assert sh.growth_level("otsu", 0.7, 0.33) == 0.33
    assert abs(sh.growth_level("minus0.2", 0.7, 0.33) - 0.5) < 1e-9
    assert sh.growth_level("minus0.4", 0.3, 0.1) == sh.MIN_LEVEL
    assert sh.GROWTHS == ["otsu"] + [f"minus{d:g}" for d in sh.DELTAS]
