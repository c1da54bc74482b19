"""Mask colour groups and per-group summaries of lab/studies/annotations.py."""

from __future__ import annotations

import pytest

from lab.studies import annotations as sa


def test_summary_means_and_area_ratio_per_group():
    def rec(i: str, f1: float, tp: int, fp: int, fn: int) -> dict:
        r = {"precision": f1, "recall": f1, "f1": f1, "tp": tp, "fp": fp, "fn": fn}
        return {"id": i, "k": r}

    records = [rec("a", 0.2, 10, 20, 0), rec("b", 0.4, 10, 30, 0), rec("c", 0.9, 5, 0, 5)]
    out = sa.summary(records, {"a": "red", "b": "red", "c": "white"}, "k")
    assert out["red"]["images"] == 2 and out["red"]["f1"] == pytest.approx(0.3)
    assert out["red"]["median_predicted_to_true_area"] == pytest.approx(3.5)  # 3 and 4
    assert out["white"]["median_predicted_to_true_area"] == pytest.approx(0.5)
    assert out["all"]["images"] == 3 and "mixed" not in out
    assert out["red"]["mean_f1_lost_against_white"] == pytest.approx(2 * (0.9 - 0.3) / 3)


def test_batches_split_by_the_id_number():
    assert sa.batch_of("try_001", 100) == "up to 100" == sa.batch_of("try_100", 100)
    assert sa.batch_of("try_101", 100) == "after 100" == sa.batch_of("try_200", 100)
    assert sa.batch_of("try_050", 49) == "after 49"
