"""The plug-in expected-F1 cut of lab/studies/expected_f1.py."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from lab.studies import expected_f1 as se


def _brute_force(p: np.ndarray) -> float:
    """The best plug-in F1 over every non-empty subset of the pixels (independent of the
    top-k argument the study relies on)."""
    flat = p.ravel()
    total = flat.sum()
    best = 0.0
    for r in range(1, flat.size + 1):
        for subset in itertools.combinations(range(flat.size), r):
            best = max(best, 2 * flat[list(subset)].sum() / (r + total))
    return best


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8))
def test_the_cut_reaches_the_best_subset(values):
    """No subset of the pixels has a higher plug-in F1 than the threshold's set, and the
    returned F1 is that of the set ``prob >= t``."""
    p = np.array(values)
    t, f = se.expected_f1_cut(p)
    if p.sum() == 0:
        assert t == float("inf") and f == 0.0
        return
    kept = p >= t
    assert abs(f - 2 * p[kept].sum() / (kept.sum() + p.sum())) < 1e-9
    assert f >= _brute_force(p) - 1e-9


def test_golden_cut():
    # p = (0.9, 0.8, 0.1, 0.1), sum 1.9: k=1 -> 1.8/2.9 = 0.621, k=2 -> 3.4/3.9 = 0.872,
    # k=4 -> 3.8/5.9 = 0.644 (k=3 is not a threshold's set: the 0.1s tie)
    t, f = se.expected_f1_cut(np.array([[0.9, 0.1], [0.8, 0.1]]))
    assert t == 0.8 and abs(f - 3.4 / 3.9) < 1e-12


def test_an_unsure_map_cuts_lower_than_a_sure_one():
    """The cut moves with the map: the same bright core, a wide weak surround lowers it."""
    sure = np.zeros(100)
    sure[:5] = 0.95
    sure[5:20] = 0.2
    unsure = sure.copy()
    unsure[20:] = 0.3
    assert se.expected_f1_cut(sure)[0] == 0.95
    assert se.expected_f1_cut(unsure)[0] < 0.95


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.05, 50.0))
def test_odds_rescaling_round_trips(p, c):
    q = float(se.rescale_odds(np.array(p), c))
    assert 0.0 <= q <= 1.0
    assert abs(se.unscale_odds(q, c) - p) < 1e-9
    if 1e-6 < p < 1 - 1e-6:  # away from 0 and 1, where 1 - q carries no digits
        want = (p / (1 - p)) / c
        assert abs(q / (1 - q) - want) < 1e-6 * want


def test_ef1_threshold_is_on_the_raw_map():
    """With the odds divided by c, the cut is still a value of the raw map, and the higher
    c (the less the map is trusted), the higher (or equal) the cut."""
    rng = np.random.default_rng(3)
    prob = rng.beta(0.5, 2.0, (16, 16))
    cuts = [se.ef1_threshold(prob, c) for c in (1.0, 3.0, 10.0)]
    for t in cuts:
        assert np.isclose(prob, t, rtol=0, atol=1e-9).any()
    assert cuts[0] <= cuts[1] <= cuts[2]


def test_crop_alarms_count_the_crops_each_rule_flags():
    """A crop whose map stays under every floor is flagged by neither rule; a crop with a
    bright block over the minimum area is flagged by both at every floor."""
    from glaredet.decision import DecisionConfig
    from lab import selection

    quiet = np.full((32, 32), 0.05, np.float32)
    loud = quiet.copy()
    loud[:12, :12] = 0.95
    small = np.zeros((32, 32, 3), np.uint8)
    it = selection.OutOfFold(
        id="x",
        fold=0,
        base=DecisionConfig(),
        prob=quiet,
        small=small,
        truth=np.zeros((32, 32), bool),
        crops=[(quiet, small, (64, 64)), (loud, small, (64, 64))],
    )
    out = se.crop_alarms(it, 3.0)
    assert out.shape == (len(se.P_MIN_GRID), 2)
    assert (out == 1).all()
