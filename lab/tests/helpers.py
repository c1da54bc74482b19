"""Lab test helpers: the tiny recipe's cross-validation."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def run_tiny_cv(root: Path, data: Path, train: Any, **kw: Any) -> Any:
    """The tiny recipe's CV of RGB over ``root/folds.json``, its training config replaced
    by ``train``: results in ``root/results``, fold models in ``root/work``."""
    import lab.experiments as ex

    return ex.run_cv(
        data,
        "rgb",
        "tiny",
        root / "folds.json",
        root / "results",
        root / "work",
        progress=False,
        train_override=train,
        **kw,
    )
