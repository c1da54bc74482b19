"""Shared fixtures: the real dataset (skipped with a reason when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

DATASET = Path(__file__).resolve().parents[2] / "shared" / "data" / "glare-dataset"


@pytest.fixture(scope="session")
def dataset_dir() -> Path:
    if not (DATASET / "RGB").is_dir():
        pytest.skip(f"real dataset not found at {DATASET} (clone maesfahani/glaredetection there)")
    return DATASET
