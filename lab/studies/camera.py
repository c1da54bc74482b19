"""Other cameras' rendering of the released scenes, out of fold: how much F1 each recipe
keeps.

The detector is judged on footage from other cameras, whose exposure, tone curve, white
balance and compression differ from the release's. Each test image is rendered as
another camera might have recorded it (:data:`CAMERAS`: dimmed, squeezed into video's
limited range, with tinted highlights, compressed, blurred, noisy; the mask unchanged) and
predicted by the model of its fold; the maps are scored as the headline ``cv_floor`` rule
scores them: Otsu + floor alone, each fold at the floor chosen on the other folds (the CV
file's ``gate.cv_floor_p_min_nested_per_fold``), per image at the mask's native
resolution. The rendering "as released" therefore reproduces the CV file's ``cv_floor``
F1 exactly (checked: a mismatch stops the study). The shipped rule's white-clipping
checks are left out: they read clipping as ``white_level`` (``bench_camera_range.py``
shows what setting it fixes), and this asks what the networks themselves keep.

Each recipe after the first is paired image by image against the first, under each
camera, and by how much less F1 it loses to the camera (its drop minus the first's drop,
per image), with standard errors over the images (not over trainings: one training per
recipe).

Needs the fold models that ``python -m lab cv --work DIR`` leaves under
``DIR/<recipe>/<combo>/fold_<k>`` (not committed) and the dataset. Run:
``python -m lab.studies.camera --work runs/cv_default
results/cv_default_r256_sc/rgb+photometric.json
results/cv_default_r256_cj2/rgb+photometric.json``
(the first CV file is the reference; about half a minute a camera and recipe on two
threads). Writes ``results/study_camera.json`` (``--out``) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from glaredet.dataset import find_samples, load_folds
from glaredet.errors import GlareDetError, ResultsError
from glaredet.io import write_json
from glaredet.synthetic import blur, jpeg, limited_range, noise, tinted_highlights
from lab import selection
from lab.experiments import fold_dir
from lab.studies.common import paired

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "glare-dataset"


def dimmed(image: np.ndarray, gain: float = 0.8) -> np.ndarray:
    """``image (h, w, 3) uint8`` recorded with ``gain`` times the exposure: a clipped white
    lands at 204 (a darker exposure or a camera whose highlights roll off below 255)."""
    return np.asarray(np.rint(image.astype(np.float32) * gain), np.uint8)


# (row name, camera rendering (h, w, 3) uint8 -> (h, w, 3) uint8)
CAMERAS: tuple[tuple[str, Callable[[np.ndarray], np.ndarray]], ...] = (
    ("as released", lambda x: x),
    ("dimmed to 0.8x (white at 204)", dimmed),
    ("limited range 16-235", limited_range),
    ("tinted highlights (255, 242, 230)", tinted_highlights),
    ("JPEG quality 20", jpeg),
    ("blur, sigma 1.5 px", blur),
    ("noise, sigma 6", noise),
)


def floors_of(doc: dict[str, Any]) -> dict[int, float]:
    """The floor of each fold chosen on the other folds, from a CV file's ``gate``."""
    try:
        per_fold = doc["gate"][selection.FLOOR_NESTED_KEY]
    except KeyError as e:
        raise ResultsError(
            f"{doc.get('recipe_name', '?')}: no out-of-fold floors in the CV file ({e}); "
            "give an assembled CV file of all eight folds"
        ) from None
    return {int(k): float(v) for k, v in per_fold.items()}


def scored(items: Sequence[selection.OutOfFold], floors: dict[int, float]) -> dict[str, Any]:
    """Per-image F1, precision and recall ``(n,)`` of Otsu + each fold's out-of-fold floor,
    the images in ``items``' order."""
    at = [replace(it, base=replace(it.base, p_min=floors[it.fold])) for it in items]
    recs = selection.evaluate(at, selection.FLOOR_ONLY)[0]
    return {m: np.array([r[m] for r in recs]) for m in ("f1", "precision", "recall")}


def main(
    cv_files: Sequence[Path],
    work: Path,
    data: Path,
    folds_file: Path,
    cameras: Sequence[tuple[str, Callable[[np.ndarray], np.ndarray]]] = CAMERAS,
    progress: bool = True,
) -> dict[str, Any]:
    """Score every recipe of ``cv_files`` under every camera of ``cameras`` (the first must
    be the release as it is). Returns the JSON document: per recipe and camera the mean
    F1, precision and recall, and the pairings against the first recipe."""
    from tqdm import tqdm

    docs = [json.loads(Path(f).read_text()) for f in cv_files]
    names = [d["recipe_name"] for d in docs]
    if len(set(names)) != len(names):
        raise ValueError(f"each recipe once: {names}")
    floors = [floors_of(d) for d in docs]
    folds = load_folds(folds_file)
    samples = {s.id: s for s in find_samples(data) if s.complete}
    dirs = [
        [fold_dir(work, d["recipe_name"], d["combo"], k) for k in range(len(folds))] for d in docs
    ]
    per: dict[str, dict[str, dict[str, np.ndarray]]] = {n: {} for n in names}
    for row, camera in tqdm(cameras, desc="cameras", disable=not progress):
        outs = selection.collect_members(
            samples, folds, dirs, progress=False, camera=camera, crops=False
        )
        for name, items, fl in zip(names, outs, floors, strict=True):
            per[name][row] = scored(items, fl)
    released = cameras[0][0]
    for name, doc in zip(names, docs, strict=True):
        want = doc["summary"]["cv_floor"]["f1"]
        got = float(per[name][released]["f1"].mean())
        if abs(got - want) > 1e-6:
            raise ResultsError(
                f"{name}: F1 {got:.6f} as released, but its CV file says {want:.6f}; the fold "
                f"models under {work} are not the ones that made it (retrain with python -m lab cv)"
            )
    ref = names[0]
    out: dict[str, Any] = {"reference": ref, "cv_files": [str(f) for f in cv_files], "recipes": {}}
    for name in names:
        rows: dict[str, Any] = {}
        for row, _ in cameras:
            v = per[name][row]
            r: dict[str, Any] = {m: round(float(v[m].mean()), 4) for m in v}
            r["drop"] = round(float((v["f1"] - per[name][released]["f1"]).mean()), 4)
            if name != ref:
                r["minus_reference"] = paired(v["f1"], per[ref][row]["f1"])
                own = v["f1"] - per[name][released]["f1"]
                theirs = per[ref][row]["f1"] - per[ref][released]["f1"]
                r["drop_minus_reference"] = paired(own, theirs)
            rows[row] = r
        out["recipes"][name] = rows
    return out


def table(res: dict[str, Any]) -> str:
    """Markdown: one row per camera, one column per recipe (F1, its drop), and for each
    recipe after the first its difference to the first and the difference of the drops."""
    names = list(res["recipes"])
    ref = res["reference"]
    others = [n for n in names if n != ref]
    head = ["camera", *(f"`{n}` F1 (drop)" for n in names)]
    for n in others:
        head += [f"`{n}` minus `{ref}` (se)", f"its drop minus `{ref}`'s (se)"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for row in res["recipes"][ref]:
        cells = [row]
        for n in names:
            v = res["recipes"][n][row]
            cells.append(f"{v['f1']:.4f} ({v['drop']:+.4f})")
        for n in others:
            v = res["recipes"][n][row]
            m, d = v["minus_reference"], v["drop_minus_reference"]
            cells.append(f"{m['minus_reference']:+.4f} ({m['standard_error']:.4f})")
            cells.append(f"{d['minus_reference']:+.4f} ({d['standard_error']:.4f})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cli(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "cv_files", nargs="+", type=Path, help="assembled CV files; the first is the reference"
    )
    ap.add_argument("--work", type=Path, default=Path("runs/cv_default"))
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--folds-file", type=Path, default=ROOT / "results" / "folds.json")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "study_camera.json")
    a = ap.parse_args(argv)
    try:
        res = main(a.cv_files, a.work, a.data, a.folds_file)
    except (GlareDetError, OSError, ValueError) as e:
        print(f"study_camera: error: {e}", file=sys.stderr)
        return 1
    print(table(res))
    write_json(a.out, res)
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(cli())
