"""Lab test helpers: the tiny recipe's cross-validation."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def run_tiny_cv(root: Path, data: Path, train: Any, out: Path | None = None, **kw: Any) -> Any:
    """The tiny recipe's CV of RGB over ``root/folds.json``, its training config replaced
    by ``train``: results in ``out/results``, fold models in ``out/work`` (``out``: by
    default ``root``)."""
    import lab.experiments as ex

    out = root if out is None else out
    return ex.run_cv(
        data,
        "rgb",
        "tiny",
        root / "folds.json",
        out / "results",
        out / "work",
        progress=False,
        train_override=train,
        **kw,
    )
