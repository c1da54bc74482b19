"""Do checks fitted to a camera's own frames (``glaredet fit-checks``) decide its other
frames better than the model's own checks?

Every frame of the chosen sources is decided once under each candidate of
:func:`glaredet.fitchecks.candidate_checks` (the network runs once per frame). A camera is
a source, or a sub-folder of a frames source (the glare-free source holds six cameras).
For ``--repeats`` random halvings of each camera's groups (consecutive and flipped frames
stay together; a camera of fewer than ``MIN_GROUPS`` groups, frame by frame), the checks
are chosen by :func:`glaredet.fitchecks.choose` on one half and judged on the other half,
and the other way round. Two fits are judged per camera:

- ``fitted``: on the halves of every camera together (a manifest of every source, as
  ``glaredet fit-checks`` takes it);
- ``fitted_here``: on the half of this camera and the halves of the cameras with glare
  frames (a camera without glare frames needs some to fit on: another camera's suns);
  judged on this camera's other half.

And ``left_out``: each camera judged whole by the checks fitted on every other camera's
frames (a camera the fit never saw, as a shipped decision meets a new one); ``whole``: in
sample, each camera's frames under the model's own checks and each of the fitted ones.

``--release-folds DIR`` adds the release out of fold (each image by the CV's fold model
that never saw it) as two more cameras: its images (all glare) and its glare-free crops.

Run: ``python -m lab.studies.fit_checks --model default --sources headlights-sun,glare-free
--release-folds results/cv_models/default/rgb+photometric`` (about 5 minutes, most of it
deciding 1,134 frames and crops 151 times). Writes
``results/study_fit_checks.json``.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from glaredet.cli.common import model_location
from glaredet.detector import GlareDetector
from glaredet.fitchecks import (
    FrameTable,
    candidate_checks,
    choose,
    describe_checks,
    fit_frames,
    frame_flags,
    frame_rates,
    training_reports,
)
from glaredet.io import write_json

ROOT = Path(__file__).resolve().parents[2]
# a camera of fewer groups is halved frame by frame (its frames are then more alike across
# the halves than another camera's groups are)
MIN_GROUPS = 4


def halves(groups: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``(n,) bool``: the frames whose group falls in a random half of the groups."""
    names = np.unique(groups)
    first = rng.permutation(names)[: len(names) // 2]
    return np.isin(groups, first)


def _mean(rows: Sequence[Mapping[str, float | None]]) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for k in rows[0]:
        vals = [float(v) for r in rows if (v := r[k]) is not None]
        out[k] = round(float(np.mean(vals)), 4) if vals else None
    return out


def judged(
    flags: np.ndarray,
    glare: np.ndarray,
    camera: np.ndarray,
    groups: np.ndarray,
    repeats: int,
    seed: int = 0,
) -> dict[str, Any]:
    """Per camera (``cameras``), the mean over ``repeats`` halvings (both ways) of the
    held-out half's rates under the model's own checks (column 0 of ``flags``), the
    ``fitted`` checks and the ``fitted_here`` ones (module docstring); and how often each
    column was the ``fitted`` one (``fitted_columns``)."""
    rng = np.random.default_rng(seed)
    names = list(dict.fromkeys(camera.tolist()))
    with_glare = np.isin(camera, [c for c in names if glare[camera == c].any()])
    picked: dict[int, int] = {}
    got: dict[str, dict[str, list[dict[str, float | None]]]] = {
        c: {"own": [], "fitted": [], "fitted_here": []} for c in names
    }
    for _ in range(repeats):
        part = np.zeros(len(glare), bool)
        for c in names:
            at = camera == c
            units = groups[at] if len(set(groups[at])) >= MIN_GROUPS else np.flatnonzero(at)
            part[at] = halves(units, rng)
        for tune in (part, ~part):
            if glare[tune].all() or not glare[tune].any():
                continue  # a half of one kind: nothing to fit on
            pooled = choose(flags[tune], glare[tune])
            picked[pooled] = picked.get(pooled, 0) + 1
            for c in names:
                here = tune & ((camera == c) | with_glare)
                test = ~tune & (camera == c)
                seen = tune & (camera == c)
                if not test.any() or not seen.any() or glare[here].all() or not glare[here].any():
                    continue  # this way round, nothing of the camera to fit on or to judge
                cols = {"own": 0, "fitted": pooled, "fitted_here": choose(flags[here], glare[here])}
                for name, col in cols.items():
                    got[c][name].append(frame_rates(flags[test, col], glare[test]))
    out: dict[str, Any] = {
        c: {k: _mean(v) for k, v in by.items()} for c, by in got.items() if by["own"]
    }
    return {"cameras": out, "fitted_columns": dict(sorted(picked.items()))}


def left_out(flags: np.ndarray, glare: np.ndarray, camera: np.ndarray) -> dict[str, Any]:
    """Per camera, its rates under the model's own checks (column 0) and under the checks
    fitted on every other camera's frames (``fitted_elsewhere``: a camera the fit never
    saw, as a shipped decision meets a new one), with the checks chosen; a camera whose
    others hold one kind of frame only is left out."""
    out: dict[str, Any] = {}
    for c in dict.fromkeys(camera.tolist()):
        here, rest = camera == c, camera != c
        if glare[rest].all() or not glare[rest].any():
            continue
        col = choose(flags[rest], glare[rest])
        out[c] = {
            "own": frame_rates(flags[here, 0], glare[here]),
            "fitted_elsewhere": frame_rates(flags[here, col], glare[here]),
            "column": col,
        }
    return out


def whole(
    flags: np.ndarray,
    glare: np.ndarray,
    camera: np.ndarray,
    columns: Mapping[int, Any],
    candidates: Sequence[Any],
) -> dict[str, Any]:
    """In sample: per camera, its rates on all its frames under each of ``columns`` (the
    model's own checks and the ones the halvings' fits chose), by their description."""
    out: dict[str, Any] = {}
    for c in dict.fromkeys(camera.tolist()):
        at = camera == c
        out[c] = {
            describe_checks(candidates[k]): frame_rates(flags[at, k], glare[at]) for k in columns
        }
    return out


def camera_of(source: str, frame_id: str, kind: str) -> str:
    """A frame's camera: its source, or for a frames source its sub-folder."""
    folder, sep, _ = frame_id.partition("/")
    return f"{source}/{folder}" if kind == "frames" and sep else source


def _table(path: str | None, det: Any, reports: Sequence[Any], candidates: list[Any]) -> FrameTable:
    """The frames decided under every candidate: read from ``path`` when it exists, else
    computed (and written there, when given)."""
    if path and Path(path).is_file():
        z = np.load(path)
        ids = [(str(s), str(i)) for s, i in z["ids"]]
        return FrameTable(z["flags"], z["glare"], ids, [])
    bar = lambda frames, n: tqdm(frames, total=n, desc="frames", unit="frame")  # noqa: E731
    table = fit_frames(det, reports, candidates, progress=bar)
    if path:
        np.savez_compressed(path, flags=table.flags, glare=table.glare, ids=np.asarray(table.ids))
    return table


def release_folds(
    fold_models: Path, folds_file: Path, data: Path
) -> Iterator[tuple[GlareDetector, list[tuple[np.ndarray, np.ndarray]], list[np.ndarray]]]:
    """Per fold of ``folds_file``: the CV's fold model (``fold_models/fold_k``), the
    ``(image, mask)`` pairs it never saw, and their glare-free crops
    (:func:`lab.glarefree.glare_free_crops`, the 173 that the CV counts in all)."""
    import json

    from lab.glarefree import glare_free_crops, held_out_pairs

    folds = json.loads(folds_file.read_text(encoding="utf-8"))["folds"]
    for k, ids in enumerate(tqdm(folds, desc="release folds", unit="fold")):
        pairs = held_out_pairs(data, ids)
        crops = [c for im, m in pairs for c in glare_free_crops(im, m)]
        yield GlareDetector.load(fold_models / f"fold_{k}"), pairs, crops


def release_out_of_fold(
    fold_models: Path, folds_file: Path, data: Path, candidates: list[Any]
) -> tuple[np.ndarray, np.ndarray]:
    """The release's images and their glare-free crops (:func:`release_folds`), each
    decided under every candidate by the fold model that never saw it: ``(images (199, k),
    crops (n, k)) bool``."""
    images, crops = [], []
    for det, pairs, cut in release_folds(fold_models, folds_file, data):
        images.append(frame_flags(det, [im for im, _ in pairs], candidates))
        crops.append(frame_flags(det, cut, candidates))
    return np.concatenate(images), np.concatenate(crops)


def with_release(table: FrameTable, images: np.ndarray, crops: np.ndarray) -> FrameTable:
    """``table`` with the release's images (glare) and crops (clear) as two more cameras."""
    ids = table.ids + [("release", f"image{i}") for i in range(len(images))]
    ids += [("release crops", f"crop{i}") for i in range(len(crops))]
    glare = np.concatenate([table.glare, np.ones(len(images), bool), np.zeros(len(crops), bool)])
    return FrameTable(np.concatenate([table.flags, images, crops]), glare, ids, table.skipped)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--manifest", default=str(ROOT / "data" / "shared.toml"))
    ap.add_argument("--model", default="default")
    ap.add_argument("--sources", default="headlights-sun,glare-free")
    ap.add_argument(
        "--release-folds",
        default=None,
        metavar="DIR",
        help="also the release out of fold, by the fold models DIR/fold_k of the model's CV "
        "(results/cv_models/default/rgb+photometric): its images and its glare-free crops "
        "as two more cameras",
    )
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "glare-dataset"))
    ap.add_argument("--folds-file", default=str(ROOT / "results" / "folds.json"))
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--out", default=str(ROOT / "results" / "study_fit_checks.json"))
    ap.add_argument(
        "--table",
        default=None,
        help="an .npz to keep the frames' decisions in, and to read them from when it exists "
        "(another --repeats without deciding every frame again)",
    )
    args = ap.parse_args(argv)
    det = GlareDetector.load(model_location(args.model))
    reports = training_reports(args.manifest, args.sources.split(","))
    candidates = candidate_checks(det.decision)
    table = _table(args.table, det, reports, candidates)
    group_of = {(r.name, i): str(g) for r in reports for i, g in r.groups.items()}
    kind = {r.name: r.kind for r in reports}
    if args.release_folds:
        made = release_out_of_fold(
            Path(args.release_folds), Path(args.folds_file), Path(args.data), candidates
        )
        table = with_release(table, *made)
    groups = np.asarray([f"{s}/{group_of.get((s, i), i)}" for s, i in table.ids])
    camera = np.asarray([camera_of(s, i, kind.get(s, "")) for s, i in table.ids])
    doc = {
        "model": args.model,
        "sources": args.sources.split(","),
        "release_folds": args.release_folds,
        "candidates": len(candidates),
        "repeats": args.repeats,
        "frames": {c: int((camera == c).sum()) for c in dict.fromkeys(camera.tolist())},
        "held_out": judged(table.flags, table.glare, camera, groups, args.repeats),
    }
    columns = doc["held_out"].pop("fitted_columns")
    doc["fitted_checks"] = {describe_checks(candidates[col]): n for col, n in columns.items()}
    doc["whole"] = whole(table.flags, table.glare, camera, {0: "own", **columns}, candidates)
    doc["held_out"] = doc["held_out"]["cameras"]
    doc["left_out"] = left_out(table.flags, table.glare, camera)
    for row in doc["left_out"].values():
        row["checks"] = describe_checks(candidates[row.pop("column")])
    write_json(Path(args.out), doc)
    print(doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
