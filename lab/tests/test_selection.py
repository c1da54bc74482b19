from __future__ import annotations

import numpy as np
import pytest

from glaredet.decision import DecisionConfig
from glaredet.errors import ResultsError
from lab.selection import (
    GATE_GRID,
    GROW_ALL_KEY,
    MIN_RECALL,
    WHITE_GRID,
    OutOfFold,
    at_floor,
    at_growth,
    average,
    choose_floor,
    choose_gate,
    choose_growth,
    decision_from_cv,
    evaluate,
    nested,
    nested_floor,
    nested_growth,
    with_gate,
)


def _rgb(v: np.ndarray) -> np.ndarray:
    return np.dstack([v, v, v]).astype(np.uint8)


def _item(i: int, fold: int, crop_rgb: tuple[int, int, int] = (200, 200, 200)) -> OutOfFold:
    truth = np.zeros((40, 40), bool)
    truth[5:15, 5:15] = True
    prob = np.where(truth, 0.9, 0.02).astype(np.float32)
    small = _rgb(np.where(truth, 255, 120))
    # a glare-free crop with a confident blob of colour crop_rgb (a white wall, an orange sky)
    cp = np.full((40, 40), 0.02, np.float32)
    cp[10:30, 10:30] = 0.9
    cs = np.zeros((40, 40, 3), np.uint8)
    cs[:] = crop_rgb
    return OutOfFold(
        f"s{i}", fold, DecisionConfig(p_min=0.5), prob, small, truth, crops=[(cp, cs, (40, 40))]
    )


def test_washed_out_gate_removes_bright_non_glare():
    items = [_item(i, i % 2) for i in range(6)]
    recs, fa, n = evaluate(items, (0.002, 0.0))
    assert n == 6 and fa == 6  # without the check every crop is a false alarm
    recs, fa, n = evaluate(items, (0.002, 0.02, "max", 250))
    assert fa == 0 and all(r["f1"] == 1.0 for r in recs)
    gate, table = choose_gate(items)
    assert gate[1] > 0 and len(table) == len(GATE_GRID)


def test_white_clipping_tells_an_orange_sky_from_glare():
    """An orange sky saturates red only: V >= 250 keeps it, min(R, G, B) >= level does not."""
    items = [_item(i, i % 2, crop_rgb=(255, 170, 40)) for i in range(4)]
    _, fa_max, _ = evaluate(items, (0.002, 0.02, "max", 250))
    recs, fa_min, _ = evaluate(items, (0.002, 0.02, "min", 235))
    assert fa_max == 4 and fa_min == 0 and all(r["f1"] == 1.0 for r in recs)
    gate, _ = choose_gate(items)
    assert gate[2] == "min"
    # a grid of V-clipping gates only: the orange sky cannot be told apart, the table is that grid's
    grid = [g for g in GATE_GRID if g[2] == "max"]
    gate, table = choose_gate(items, grid=grid)
    assert gate in grid and len(table) == len(grid)
    _, _, gates, fa, _ = nested_floor(items, rule="default", grid=grid)
    assert all(g in grid for g in gates.values()) and fa > 0


def test_nested_uses_other_folds_only():
    items = [_item(i, i % 2) for i in range(6)]
    recs, gates, fa, n = nested(items)
    assert sorted(gates) == [0, 1] and len(recs) == 6 and fa == 0 and n == 6
    assert {r["id"] for r in recs} == {f"s{i}" for i in range(6)}
    _, budget_gates, _, _ = nested(items, rule="budget")
    assert sorted(budget_gates) == [0, 1]


def _ring_item(i: int, fold: int, ring_is_glare: bool) -> OutOfFold:
    """A core at probability 0.9 inside a ring at 0.75 on a 0.02 background; the mask is
    the core alone or core and ring, so the best floor is above 0.75 or at most 0.7."""
    prob = np.full((40, 40), 0.02, np.float32)
    prob[5:25, 5:25] = 0.75
    prob[10:20, 10:20] = 0.9
    truth = prob >= (0.7 if ring_is_glare else 0.8)
    small = _rgb(np.where(prob > 0.5, 255, 120))
    return OutOfFold(f"r{i}", fold, DecisionConfig(p_min=0.3), prob, small, truth)


def test_choose_floor_and_nested_floor():
    core = [_ring_item(i, 0, ring_is_glare=False) for i in range(3)]
    ring = [_ring_item(i + 3, 1, ring_is_glare=True) for i in range(3)]
    assert choose_floor(core) == 0.8
    assert choose_floor(ring) == 0.5  # 0.3 to 0.7 tie: the one nearest 0.5
    assert all(it.base.p_min == 0.8 for it in at_floor(ring, 0.8))
    assert all(it.base.p_min == 0.3 for it in ring)  # at_floor copies
    # nested: each fold gets the floor of the other one, so both folds lose here
    recs, floors, gates, fa, n = nested_floor(core + ring)
    assert floors == {0: 0.5, 1: 0.8} and gates == {} and (fa, n) == (0, 0)
    assert [r["id"] for r in recs] == sorted(f"r{i}" for i in range(6))
    assert all(r["f1"] < 1.0 for r in recs)
    _, floors, gates, _, _ = nested_floor(core + ring, rule="default")
    assert floors == {0: 0.5, 1: 0.8} and sorted(gates) == [0, 1]
    # one kind of image in both folds: the floor chosen on the other fold fits
    recs, floors, _, _, _ = nested_floor([*core, _ring_item(9, 1, ring_is_glare=False)])
    assert set(floors.values()) == {0.8} and all(r["f1"] == 1.0 for r in recs)


def test_with_gate_and_rules():
    d = with_gate(DecisionConfig(p_min=0.6), (0.02, 0.05, "max", 240))
    assert (d.p_min, d.min_area, d.min_saturated, d.saturation_channel, d.saturation_level) == (
        0.6,
        0.02,
        0.05,
        "max",
        240,
    )
    assert with_gate(d, (0.01, 0.0)).saturation_channel == "max"  # a 2-tuple keeps it
    with pytest.raises(ValueError, match="selection rule"):
        choose_gate([_item(0, 0)], rule="best")


def test_average_means_probabilities_and_floors():
    from dataclasses import replace

    a = [_item(0, 0), _item(1, 1)]
    b = [replace(it, prob=np.full_like(it.prob, 0.4), base=DecisionConfig(p_min=0.3)) for it in a]
    b = [replace(it, crops=[(np.zeros_like(c[0]), c[1], c[2]) for c in it.crops]) for it in b]
    ens = average([a, b])
    assert [it.id for it in ens] == ["s0", "s1"]
    truth = a[0].truth
    assert np.allclose(ens[0].prob[truth], 0.65) and np.allclose(ens[0].prob[~truth], 0.21)
    assert ens[0].prob.dtype == np.float32 and ens[0].base.p_min == 0.4
    assert np.allclose(ens[0].crops[0][0].max(), 0.45) and ens[0].crops[0][1] is a[0].crops[0][1]
    # one member alone is itself; members that disagree are refused
    assert np.array_equal(average([a])[1].prob, a[1].prob)
    with pytest.raises(ValueError, match="input_size"):
        average([a, [replace(it, prob=it.prob[:20]) for it in a]])
    with pytest.raises(ValueError, match="disagree"):
        average([a, a[::-1]])
    with pytest.raises(ValueError):
        average([a, a[:1]])
    with pytest.raises(ValueError, match="at least one"):
        average([])


def test_collect_members_needs_one_model_per_fold():
    from pathlib import Path

    from lab.selection import collect_members

    with pytest.raises(ValueError, match="2 folds but 1 fold models"):
        collect_members({}, [["try_001"], ["try_002"]], [[Path("m0"), Path("m1")], [Path("m0")]])


def test_decision_from_cv_reads_the_choice_asked_for():
    """Each (rule, floor, checks) reads its own key; the floor comes only with floor="cv";
    what a file lacks is a ResultsError naming the file, an unknown choice a ValueError."""
    gate = {
        "chosen_on_all_folds": [0.01, 0.005, "max", 250, 256],
        "cv_floor_p_min_chosen_on_all_folds": 0.7,
        "cv_floor_chosen_on_all_folds": [0.01, 0.005, "max", 250, 240],
        "cv_floor_white_chosen_on_all_folds": [0.005, 0.005, "min", 245, 240],
    }
    base = DecisionConfig(p_min=0.4)
    own = decision_from_cv({"gate": gate}, base)
    assert (own.p_min, own.saturation_channel, own.max_surround) == (0.4, "max", 256)
    cv = decision_from_cv({"gate": gate}, base, floor="cv")
    assert (cv.p_min, cv.max_surround) == (0.7, 240)
    white = decision_from_cv({"gate": gate}, base, floor="cv", checks="white")
    assert (white.p_min, white.min_area, white.saturation_channel) == (0.7, 0.005, "min")
    assert all(g[2] == "min" for g in WHITE_GRID) and set(WHITE_GRID) < set(GATE_GRID)
    with pytest.raises(ResultsError, match=r"cv\.json: no white-clipping checks"):
        decision_from_cv({"gate": gate}, base, "budget", "cv", "white", source="cv.json")
    with pytest.raises(ResultsError, match="--floor cv"):
        decision_from_cv({"gate": gate}, base, checks="white")
    with pytest.raises(ResultsError, match="not an assembled"):
        decision_from_cv([1, 2], base)
    with pytest.raises(ValueError, match="unknown choice"):
        decision_from_cv({"gate": gate}, base, rule="best")


def _halo_item(i: int, fold: int, halo_is_glare: bool) -> OutOfFold:
    """A core at 0.9 in a halo at 0.35, and apart from them a faint blob at 0.4 that is
    never glare; the mask is the core alone or core and halo (then recall without growth
    is 100/400)."""
    prob = np.full((40, 40), 0.02, np.float32)
    prob[2:22, 2:22] = 0.35
    prob[7:17, 7:17] = 0.9
    prob[30:38, 30:38] = 0.4
    truth = prob >= (0.3 if halo_is_glare else 0.8)
    truth[30:38, 30:38] = False
    small = _rgb(np.where(prob > 0.5, 255, 120))
    return OutOfFold(f"h{i}", fold, DecisionConfig(p_min=0.6), prob, small, truth)


def test_choose_growth_and_nested_growth():
    halo = [_halo_item(i, 0, halo_is_glare=True) for i in range(3)]
    core = [_halo_item(i + 3, 1, halo_is_glare=False) for i in range(3)]
    # the halo needs growing to 0.35 or below; the blob is never added (not connected)
    assert choose_growth(halo) == 0.35
    recs = evaluate(at_growth(halo, 0.35), (0.002, 0.0))[0]
    assert all(r["f1"] == 1.0 for r in recs)
    assert choose_growth(core) == 1.0  # full recall already: no growth
    assert all(it.base.grow_to == 1.0 for it in halo)  # at_growth copies
    # none reaches the recall asked for: the level of the highest recall
    assert choose_growth(halo, min_recall=1.01) == 0.35 and 0.25 < MIN_RECALL < 1
    # nested: each fold grows by the other's choice; the floors are the folds' own
    recs, levels, fa, n = nested_growth(halo + core, {0: 0.6, 1: 0.6})
    assert levels == {0: 1.0, 1: 0.35} and (fa, n) == (0, 0)
    assert [r["id"] for r in recs] == sorted(f"h{i}" for i in range(6))
    assert all(r["recall"] == 0.25 for r in recs if r["id"] in {"h0", "h1", "h2"})
    # given levels and gates are applied as they are
    _, levels, _, _ = nested_growth(halo + core, {0: 0.6, 1: 0.6}, levels={0: 0.3, 1: 0.3})
    assert levels == {0: 0.3, 1: 0.3}


def test_decision_from_cv_reads_the_growth_level():
    gate = {
        "chosen_on_all_folds": [0.01, 0.005, "max", 250, 256],
        "cv_floor_p_min_chosen_on_all_folds": 0.6,
        "cv_floor_white_chosen_on_all_folds": [0.005, 0.005, "min", 245, 240],
        GROW_ALL_KEY: 0.3,
    }
    base = DecisionConfig(p_min=0.4)
    d = decision_from_cv({"gate": gate}, base, floor="cv", checks="white", grow=True)
    assert (d.p_min, d.grow_to, d.saturation_channel) == (0.6, 0.3, "min")
    assert decision_from_cv({"gate": gate}, base, floor="cv", checks="white").grow_to == 1.0
    with pytest.raises(ResultsError, match="--floor cv"):
        decision_from_cv({"gate": gate}, base, grow=True)
    del gate[GROW_ALL_KEY]
    with pytest.raises(ResultsError, match=r"old\.json: no growth level"):
        decision_from_cv(
            {"gate": gate}, base, floor="cv", checks="white", grow=True, source="old.json"
        )


def test_gates_old_and_new():
    from glaredet.decision import DecisionConfig
    from lab.selection import GATE_GRID, with_gate

    base = DecisionConfig(max_surround=200)
    assert with_gate(base, (0.02, 0.0)).max_surround == 200  # 2 values keep the base's
    assert with_gate(base, (0.02, 0.01, "min", 245)).max_surround == 256  # stored before
    assert with_gate(base, (0.02, 0.01, "max", 250, 220)).max_surround == 220
    assert all(len(g) == 5 for g in GATE_GRID) and any(g[4] == 256 for g in GATE_GRID)
    with pytest.raises(ValueError, match="gate"):
        with_gate(base, (0.02,))


def test_a_cv_of_frame_score_models_scores_masks_without_the_score(tmp_path):
    """_assemble_cv: with a learned frame score that calls every image clear, the
    "frame_score" rule (the folds' decisions as trained) has F1 0 on every image, and the
    pixel rules score the masks as for a model without a score."""
    from dataclasses import replace

    from glaredet.framescore import FrameScore
    from lab.experiments import _assemble_cv

    never = FrameScore((0.0,) * 7, -10.0, 0.5)  # sigmoid(-10): below every threshold
    plain = [_ring_item(i, i % 2, ring_is_glare=False) for i in range(4)]
    scored = [replace(it, base=replace(it.base, frame_score=never)) for it in plain]
    with_score = _assemble_cv(tmp_path / "a", "rgb", [], scored, {})
    without = _assemble_cv(tmp_path / "b", "rgb", [], plain, {})
    assert with_score["summary"]["frame_score"]["f1"] == 0.0
    assert "frame_score" not in without["summary"]
    for rule in ("default", "floor_only", "cv_floor", "otsu"):
        assert with_score["summary"][rule] == without["summary"][rule], rule
        assert without["summary"][rule]["f1"] > 0.0, rule
