"""Fixtures shared by tests/ and lab/tests/: the real dataset (skipped, with why, when absent)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

# the optional extras' modules are not collected (as doctests) where the extra is absent
collect_ignore_glob = [
    f"src/glaredet/{module}/*"
    for module, needs in (("rosbag", "rosbags"), ("serve", "fastapi"))
    if importlib.util.find_spec(needs) is None
]

DATASET = Path(__file__).resolve().parents[1] / "shared" / "data" / "glare-dataset"


@pytest.fixture(scope="session")
def dataset_dir() -> Path:
    if not (DATASET / "RGB").is_dir():
        pytest.skip(f"real dataset not found at {DATASET} (clone maesfahani/glaredetection there)")
    return DATASET


@pytest.fixture(scope="session")
def real_report(dataset_dir):
    """The dataset report, computed once per test session (it reads every mask)."""
    from glaredet.dataset import check_dataset

    return check_dataset(dataset_dir)
