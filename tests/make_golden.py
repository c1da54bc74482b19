"""Regenerate tests/data/golden_<name>.npz after retraining a shipped model.

Run: .venv/bin/python tests/make_golden.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from glaredet import GlareDetector
from glaredet.detector import PRETRAINED
from glaredet.synthetic import example_scene

if __name__ == "__main__":
    image, _ = example_scene(96, 72, seed=5)
    for name in PRETRAINED:
        prob = GlareDetector.from_pretrained(name).probability(image)
        out = Path(__file__).parent / "data" / f"golden_{name}.npz"
        np.savez_compressed(out, image=image, probability=prob)
        print(f"wrote {out}: image {image.shape}, probability {prob.shape}, max {prob.max():.4f}")
