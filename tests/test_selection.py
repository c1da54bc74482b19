from __future__ import annotations

import numpy as np

from glaredet.decision import DecisionConfig
from glaredet.selection import GATE_GRID, OutOfFold, choose_gate, evaluate, nested


def _item(i: int, fold: int, washed_out_false_alarm: bool) -> OutOfFold:
    truth = np.zeros((40, 40), bool)
    truth[5:15, 5:15] = True
    prob = np.where(truth, 0.9, 0.02).astype(np.float32)
    value = np.where(truth, 255, 120).astype(np.uint8)
    # a glare-free crop with a confident but not washed-out blob (a white wall, say)
    cp = np.full((40, 40), 0.02, np.float32)
    cp[10:30, 10:30] = 0.9
    cv = np.full((40, 40), 200 if not washed_out_false_alarm else 255, np.uint8)
    return OutOfFold(
        f"s{i}", fold, DecisionConfig(p_min=0.5), prob, value, truth, crops=[(cp, cv, (40, 40))]
    )


def test_washed_out_gate_removes_bright_non_glare():
    items = [_item(i, i % 2, False) for i in range(6)]
    recs, fa, n = evaluate(items, (0.002, 0.0))
    assert n == 6 and fa == 6  # without the check every crop is a false alarm
    recs, fa, n = evaluate(items, (0.002, 0.02))
    assert fa == 0 and all(r["f1"] == 1.0 for r in recs)
    gate, table = choose_gate(items)
    assert gate[1] > 0 and len(table) == len(GATE_GRID)


def test_nested_uses_other_folds_only():
    items = [_item(i, i % 2, False) for i in range(6)]
    recs, gates, fa, n = nested(items)
    assert sorted(gates) == [0, 1] and len(recs) == 6 and fa == 0 and n == 6
    assert {r["id"] for r in recs} == {f"s{i}" for i in range(6)}
