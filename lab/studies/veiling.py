"""Veiling glare on held-out glare-free frames: found (recall) and the clear frames
flagged (false alarms), per model.

Each frame of a glare-free source is scored as it is (a flag is a false alarm) and with
the veiling glare of a sun just outside the view (``glaredet.synthetic.veiling_glare``,
seeded by the frame's index, so every model sees the same veils): a frame with veiling
glare found is one whose ``has_glare`` is true; the veil's wash-out pixels covered by the
mask are its pixel recall. The models should not have trained on the source (e.g. a
``glaredet eval --leave-source-out`` work folder's ``without-<source>``). A model with a
learned frame score is scored with it and, as ``"<model> (checks)"``, with the checks.

Run: ``python -m lab.studies.veiling --model default --model runs/.../without-glare-free``
(a minute per model). Writes ``results/study_veiling.json``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from glaredet.cli.common import model_location
from glaredet.decision import with_frame_rule
from glaredet.detector import GlareDetector
from glaredet.io import read_image, write_json
from glaredet.sources.manifest import read_manifest, read_source
from glaredet.synthetic import veiling_glare

ROOT = Path(__file__).resolve().parents[2]


def load(model: str) -> GlareDetector:
    """A shipped model by name, or a model folder (as ``glaredet --model`` resolves it)."""
    return GlareDetector.load(model_location(model))


def source_frames(manifest: Path, sources: Sequence[str]) -> list[Path]:
    """The image files of the named ``sources`` of ``manifest``."""
    specs = {s.name: s for s in read_manifest(manifest)}
    missing = [n for n in sources if n not in specs]
    if missing:
        raise SystemExit(f"{manifest}: no source named {missing[0]!r}")
    return [f.path for n in sources for f in read_source(specs[n]).frames]


def score(det: GlareDetector, paths: Sequence[Path], seed: int) -> dict[str, Any]:
    """False alarms on the frames as they are, recall with veiling glare added."""
    flagged = found = 0
    covered: list[float] = []
    for i, path in enumerate(tqdm(paths, desc="frames", unit="frame", leave=False)):
        image = read_image(path)
        flagged += det.detect(image, with_regions=False).has_glare
        veiled, veil = veiling_glare(image, np.random.default_rng([seed, i]))
        r = det.detect(veiled, with_regions=False)
        found += r.has_glare
        if veil.any():
            covered.append(float(np.count_nonzero(r.mask & veil) / np.count_nonzero(veil)))
    n = len(paths)
    return {
        "frames": n,
        "clear_flagged": round(flagged / n, 4),
        "veiled_found": round(found / n, 4),
        "veil_pixels_covered": round(float(np.mean(covered)), 4) if covered else None,
    }


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", action="append", required=True, help="a shipped name or folder")
    ap.add_argument("--data", default=str(ROOT / "data" / "shared.toml"), help="a manifest")
    ap.add_argument(
        "--source", action="append", help="a glare-free source (repeat; default: glare-free)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "results" / "study_veiling.json"))
    args = ap.parse_args(argv)
    sources = args.source or ["glare-free"]
    paths = source_frames(Path(args.data), sources)
    res: dict[str, Any] = {"sources": sources, "seed": args.seed, "models": {}}
    for model in args.model:
        det = load(model)
        res["models"][model] = row = score(det, paths, args.seed)
        print(f"{model}: {row}")
        if det.decision.frame_score is not None:  # and decided by the checks instead
            det.decision = with_frame_rule(det.decision, "checks")
            res["models"][f"{model} (checks)"] = row = score(det, paths, args.seed)
            print(f"{model} (checks): {row}")
    write_json(args.out, res)
    return res


if __name__ == "__main__":
    main()
