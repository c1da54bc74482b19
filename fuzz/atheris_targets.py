"""Coverage-guided fuzzing (atheris) of the two contracts of ``tests/test_fuzz.py``.

    python fuzz/atheris_targets.py image  -max_total_time=300   # read_image + detect
    python fuzz/atheris_targets.py config -max_total_time=300   # the model-config loader

``make fuzz`` installs atheris (the ``fuzz`` extra) and runs both. A crash leaves a
``crash-*`` file with the input; add it to ``tests/test_fuzz.py`` as a regression test.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path


def main() -> None:
    import atheris

    with atheris.instrument_imports():
        from tests.test_fuzz import SEEDS, config_contract, image_contract

    target = sys.argv.pop(1) if len(sys.argv) > 1 else "image"
    if target == "image":
        from tests.test_fuzz import tiny_detector

        detector = tiny_detector(Path(tempfile.mkdtemp()))
        path = Path(tempfile.mkdtemp()) / "input.png"

        def one(data: bytes) -> None:
            image_contract(data, detector, path)

        seeds = Path(tempfile.mkdtemp())
        for i, seed in enumerate(SEEDS):
            (seeds / f"seed{i}").write_bytes(seed)
        sys.argv.append(str(seeds))
    elif target == "config":
        from tests.test_fuzz import _config_doc

        seeds = Path(tempfile.mkdtemp())
        (seeds / "config.json").write_text(json.dumps(_config_doc()))
        sys.argv.append(str(seeds))

        def one(data: bytes) -> None:
            try:
                doc = json.loads(data.decode("utf-8", "replace"))
            except (ValueError, RecursionError):
                return
            config_contract(doc)

    else:
        raise SystemExit(f"unknown target {target!r}: image or config")
    atheris.Setup(sys.argv, one)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
