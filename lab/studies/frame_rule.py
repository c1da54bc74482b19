"""Which frame decision tells a sun from a bright clear frame on a camera it never saw?

The shipped default decides a frame by hand-set checks (``glaredet.decision``): a region
of the Otsu + floor mask is kept when some of its pixels are clipped white (min(R, G, B)
>= 245) and its surround is not, and the frame has glare when the kept regions cover 1%.
On the other cameras the white level alone trades sun frames for clear ones
(``lab.studies.gate``): a low sun in compressed video has no white pixel, and an
over-exposed clear frame has plenty. This study asks whether other evidence, read on the
same map and frame, separates them better, judged on cameras that the rule was not
fitted on.

It runs the network once per frame and keeps the map and the frame at network scale
(``--work``; the release's images by the kept fold models that did not train on them,
``lab cv --keep``; every other source by ``--model``, which never saw them). Each frame's
regions are described by :func:`region_features`; a rule is fitted on every camera group
but one and judged on the one left out (:func:`group_of`: the release, headlights-sun, and
the glare-free frames by camera), for:

- ``checks``: the model's own hand-set checks (the shipped decision; nothing fitted);
- ``white``: the same checks with the white level chosen on the other groups;
- ``score:SET``: a logistic score of a region's features and its frame's, on each
  feature set of :data:`FEATURE_SETS`, its threshold chosen on the other groups; the
  frame has glare when some region's score reaches it.

Every labelled box counts as glare here (headlights too), as in the shared manifest.

A rule is fitted to maximise the mean over the other groups of (recall - false alarms)
for a group with both kinds of frame, recall for a group of glare frames only and
(1 - false alarms) for a clear group: each camera counts once, however many frames it has.

Run: ``python -m lab.studies.frame_rule --model default --keep results/cv_models/default
--work runs/frame_rule --out results/study_frame_rule.json`` (the network pass takes a
few minutes on 2 cores, once; then seconds).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from glaredet.dataset import load_folds
from glaredet.decision import (
    DecisionConfig,
    cut,
    decide,
    threshold_for,
    washed_out_map,
    with_frame_rule,
)
from glaredet.detector import GlareDetector
from glaredet.framescore import logistic_regression
from glaredet.io import read_image, write_json
from glaredet.preprocess import resize_long_side
from glaredet.sources.manifest import read_manifest, usable_source

ROOT = Path(__file__).resolve().parents[2]

# a frame's kind: what its labels say it holds
KINDS = ("release", "sun", "headlights", "clear")


def group_of(source: str, frame_id: str) -> str:
    """The camera group a frame is judged with: the source, and for the glare-free frames
    the camera (the Udacity folders are one car's cameras, one drive in two of them)."""
    if source != "glare-free":
        return source
    folder = frame_id.split("/", 1)[0]
    return "udacity" if folder.startswith("udacity") else folder


@dataclass
class Frame:
    """One frame at network scale: ``prob (h, w) float32``, ``image (h, w, 3) uint8``."""

    source: str
    id: str
    group: str
    kind: str
    prob: np.ndarray
    image: np.ndarray

    @property
    def glare(self) -> bool:
        return self.kind != "clear"


def _kind(frame: Any) -> str:
    if frame.source == "release" or frame.mask is not None:
        return "release"
    classes = {b.cls for b in frame.boxes if b.glare}
    if "sun" in classes:
        return "sun"
    if classes:
        return "headlights"
    return "clear" if frame.glare is False or not frame.boxes else "headlights"


def _pass(det: GlareDetector, path: Path) -> tuple[np.ndarray, np.ndarray]:
    small = resize_long_side(read_image(path), det.config.input_size)
    return det.probability(small), small


def network_pass(
    manifest: Path, model: str, keep: Path | None, folds_file: Path, work: Path
) -> list[Frame]:
    """Every frame of the manifest's image sources at network scale, cached under
    ``work`` (one ``.npz`` per source). The release is predicted out of fold by the kept
    fold models found under ``keep/<combo>/fold_k`` (its other images left out; only the
    folds with a kept model). A cache is rebuilt when the models it was made by change."""
    from tqdm import tqdm

    from glaredet.cli.common import model_location

    work.mkdir(parents=True, exist_ok=True)
    frames: list[Frame] = []
    folds = load_folds(folds_file)
    for spec in read_manifest(manifest):
        if spec.kind == "video":
            continue  # the glare-free video is the udacity_P1 drive again
        report = usable_source(spec, manifest)
        cached = work / f"{spec.name}.npz"
        meta = work / f"{spec.name}.json"
        fold_dirs = sorted(keep.glob("*/fold_*")) if keep is not None else []
        used = [str(d) for d in fold_dirs] if spec.kind == "release" else [model]
        if cached.exists() and meta.exists():
            doc = json.loads(meta.read_text())
            if doc.get("models") == used:
                frames += _load(cached, doc)
                continue
        todo: list[tuple[Any, GlareDetector]] = []
        if spec.kind == "release":
            for fold_dir in fold_dirs:
                det = GlareDetector.load(fold_dir)
                k = int(fold_dir.name.split("_")[1])
                test = set(folds[k])
                todo += [(f, det) for f in report.frames if f.id in test]
        else:
            det = GlareDetector.load(model_location(model))
            todo = [(f, det) for f in report.frames]
        rows: list[dict[str, str]] = []
        arrays: dict[str, Any] = {}
        for i, (f, det) in enumerate(tqdm(todo, desc=spec.name, unit="frame")):
            prob, small = _pass(det, f.path)
            arrays[f"p{i}"], arrays[f"i{i}"] = prob.astype(np.float16), small
            rows.append({"id": f.id, "group": group_of(spec.name, f.id), "kind": _kind(f)})
        if not rows:
            continue
        meta.unlink(missing_ok=True)  # a cache without its record is made again
        np.savez_compressed(cached, **arrays)
        doc = {"source": spec.name, "models": used, "frames": rows}
        meta.write_text(json.dumps(doc))
        frames += _load(cached, doc)
    return frames


def _load(path: Path, doc: dict[str, Any]) -> list[Frame]:
    with np.load(path) as z:
        return [
            Frame(doc["source"], r["id"], r["group"], r["kind"],
                  z[f"p{i}"].astype(np.float32), z[f"i{i}"])
            for i, r in enumerate(doc["frames"])
        ]  # fmt: skip


# ----------------------------------------------------------------- features

FEATURES = (
    "peak",  # the region's highest probability
    "mass",  # sqrt of the region's share of the frame
    "white",  # the region's highest min(R, G, B) / 255
    "value",  # the region's highest max(R, G, B) / 255
    "rel_luma",  # the region's highest luma over the frame's 99.5th percentile luma
    "standout",  # (the region's highest luma - its ring's median luma) / 255
    "ring_white",  # the ring's median min(R, G, B) / 255
    "bright_frame",  # sqrt of the frame's share of pixels with luma >= 230
    "contrast",  # the frame's luma standard deviation / 128, at most 1
)

# the features each score is fitted on: all of them, and the map's and the region's pixels
# alone (fewer weights to carry to a camera that the rule never saw)
FEATURE_SETS = {
    "all": FEATURES,
    "map+pixel": ("peak", "mass", "white", "value"),
}

# px at network scale: the ring a region's features read is the region dilated by this
# elliptical radius (the surround check of glaredet.decision reads a square ring 2-6 px out)
RING = 5


def _luma(image: np.ndarray) -> np.ndarray:
    return np.asarray(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), np.float32)


def region_features(frame: Frame, decision: DecisionConfig) -> np.ndarray:
    """``-> (R, len(FEATURES)) float64``: one row per connected region of the Otsu +
    floor mask of ``frame`` under ``decision``'s floor (no region: one row of the frame's
    features with the region's zero)."""
    p, image = frame.prob, frame.image
    t, t_otsu = threshold_for(p, decision)
    mask = cut(p, t, t_otsu, "otsu+floor")
    luma = _luma(image)
    low = washed_out_map(image, "min").astype(np.float32)
    high = washed_out_map(image, "max").astype(np.float32)
    top = float(np.percentile(luma, 99.5)) + 1.0
    frame_part = [math.sqrt(float((luma >= 230).mean())), min(1.0, float(luma.std()) / 128)]
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.array([[0.0] * (len(FEATURES) - 2) + frame_part])
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * RING + 1, 2 * RING + 1))
    rows = []
    for k in range(1, n):
        r = labels == k
        ring = cv2.dilate(r.astype(np.uint8), kernel).astype(bool) & ~mask
        ring_luma = float(np.median(luma[ring])) if ring.any() else float(luma[r].min())
        ring_white = float(np.median(low[ring])) if ring.any() else float(low[r].min())
        peak_luma = float(luma[r].max())
        rows.append([
            float(p[r].max()),
            math.sqrt(float(r.mean())),
            float(low[r].max()) / 255,
            float(high[r].max()) / 255,
            min(1.5, (peak_luma + 1.0) / top),
            (peak_luma - ring_luma) / 255,
            ring_white / 255,
            *frame_part,
        ])  # fmt: skip
    return np.array(rows)


# ----------------------------------------------------------------- rules


def group_merit(flags: np.ndarray, labels: np.ndarray, groups: np.ndarray) -> float:
    """The mean over groups of (recall - false alarms), recall alone for a group of
    glare frames, (1 - false alarms) for a clear group."""
    out = []
    for g in np.unique(groups):
        f, y = flags[groups == g], labels[groups == g]
        parts = []
        if y.any():
            parts.append(float(f[y].mean()))
        if (~y).any():
            parts.append(1.0 - float(f[~y].mean()))
        out.append(sum(parts) - (len(parts) - 1))
    return float(np.mean(out))


def checks_flags(frames: Sequence[Frame], decision: DecisionConfig) -> np.ndarray:
    """``has_glare`` of each frame under the hand-set checks of ``decision``."""
    d = with_frame_rule(decision, "checks")
    return np.array(
        [decide(f.prob, d, with_regions=False, image=f.image).has_glare for f in frames]
    )


WHITE_LEVELS = (200, 210, 220, 225, 230, 235, 240, 245, 250)


def white_flags(frames: Sequence[Frame], decision: DecisionConfig) -> dict[int, np.ndarray]:
    """``{level: flags}``: ``has_glare`` of each frame under the checks at each white level
    of :data:`WHITE_LEVELS` (the level to use is chosen per held-out group)."""
    return {lv: checks_flags(frames, replace(decision, saturation_level=lv)) for lv in WHITE_LEVELS}


@dataclass
class Score:
    """A fitted region score: standardised features, weights, threshold."""

    mean: np.ndarray
    std: np.ndarray
    w: np.ndarray
    threshold: float

    def frame_scores(self, feats: Sequence[np.ndarray]) -> np.ndarray:
        """The highest region score of each frame."""
        return np.array([float(self._score(f).max()) for f in feats])

    def _score(self, f: np.ndarray) -> np.ndarray:
        z = np.c_[(f - self.mean) / self.std, np.ones(len(f))] @ self.w
        return 1 / (1 + np.exp(-np.clip(z, -30, 30)))


def fit_score(
    feats: Sequence[np.ndarray],
    labels: np.ndarray,
    groups: np.ndarray,
    l2: float = 1.0,
    rounds: int = 3,
) -> Score:
    """A region score fitted on frame labels (multiple instances: a glare frame's
    strongest region should score high, every region of a clear frame low). Each round
    fits a logistic regression on the strongest region of each glare frame (by the last
    round's score; first by peak x mass) and on all regions of each clear frame, every
    group weighted the same; the threshold maximises :func:`group_merit`. The first two
    features of ``feats`` are the region's peak and mass."""
    stacked = np.vstack(feats)
    mean, std = stacked.mean(0), stacked.std(0) + 1e-6
    pick = [int(np.argmax(f[:, 0] * f[:, 1])) for f in feats]
    score = Score(mean, std, np.zeros(stacked.shape[1] + 1), 0.5)
    names, counts = np.unique(groups, return_counts=True)
    size = dict(zip(names.tolist(), counts.tolist(), strict=True))
    for _ in range(rounds):
        xs, ys, ws = [], [], []
        for f, y, g, i in zip(feats, labels, groups, pick, strict=True):
            share = 1.0 / size[g]
            rows = f[i : i + 1] if y else f
            xs.append(rows)
            ys += [float(y)] * len(rows)
            ws += [share / len(rows)] * len(rows)
        x = np.c_[(np.vstack(xs) - mean) / std, np.ones(sum(len(r) for r in xs))]
        score = Score(
            mean,
            std,
            logistic_regression(x, np.array(ys), l2, steps=100, weight=np.array(ws) * len(feats)),
            0.5,
        )
        pick = [int(np.argmax(score._score(f))) for f in feats]
    s = score.frame_scores(feats)
    cuts = np.unique(np.r_[s, 0.5])
    best = max(cuts, key=lambda c: group_merit(s >= c, labels, groups))
    score.threshold = float(best)
    return score


# ----------------------------------------------------------------- the study


def tally(flags: np.ndarray, frames: Sequence[Frame]) -> dict[str, Any]:
    """Per kind of frame: how many, and the share flagged."""
    out: dict[str, Any] = {}
    for kind in KINDS:
        sel = np.array([f.kind == kind for f in frames])
        if sel.any():
            out[kind] = {"frames": int(sel.sum()), "flagged": round(float(flags[sel].mean()), 4)}
    return out


def leave_group_out(frames: Sequence[Frame], decision: DecisionConfig) -> dict[str, Any]:
    """Each rule fitted on all groups but one and judged on the one left out."""
    from tqdm import tqdm

    labels = np.array([f.glare for f in frames])
    groups = np.array([f.group for f in frames])
    feats = [region_features(f, decision) for f in tqdm(frames, desc="features", unit="frame")]
    own = checks_flags(frames, decision)
    by_level = white_flags(frames, decision)
    parts = {
        name: [f[:, [FEATURES.index(n) for n in names]] for f in feats]
        for name, names in FEATURE_SETS.items()
    }
    out: dict[str, Any] = {}
    for g in sorted(set(groups)):
        held = groups == g
        train = ~held
        frames_held = [f for f, h in zip(frames, held, strict=True) if h]
        level = max(
            WHITE_LEVELS,
            key=lambda lv: group_merit(by_level[lv][train], labels[train], groups[train]),
        )
        out[g] = {
            "checks": tally(own[held], frames_held),
            "white": {"level": level, **tally(by_level[level][held], frames_held)},
        }
        for name, names in FEATURE_SETS.items():
            part = parts[name]
            score = fit_score(
                [f for f, t in zip(part, train, strict=True) if t], labels[train], groups[train]
            )
            held_part = [f for f, h in zip(part, held, strict=True) if h]
            out[g][f"score:{name}"] = {
                "threshold": round(score.threshold, 4),
                "weights": dict(zip(names, np.round(score.w[:-1], 3).tolist(), strict=True)),
                **tally(score.frame_scores(held_part) >= score.threshold, frames_held),
            }
    return out


def markdown(res: dict[str, Any]) -> str:
    """The share of each held-out group's frames flagged, per kind, by each rule."""
    scores = [f"score:{name}" for name in FEATURE_SETS]
    lines = [
        "| held-out group | kind | frames | checks | white (level) | " + " | ".join(scores) + " |",
        "|---|---|---:|---:|---:|" + "---:|" * len(scores),
    ]
    for g, r in res.items():
        for kind, c in r["checks"].items():
            cells = " | ".join(f"{r[s][kind]['flagged']:.1%}" for s in scores)
            lines.append(
                f"| {g} | {kind} | {c['frames']} | {c['flagged']:.1%} | "
                f"{r['white'][kind]['flagged']:.1%} ({r['white']['level']}) | {cells} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.studies.frame_rule", description=__doc__)
    ap.add_argument("--manifest", type=Path, default=ROOT / "data" / "shared.toml")
    ap.add_argument("--model", default="default", help="the model of every source but the release")
    ap.add_argument("--keep", type=Path, help="the kept fold models of the release (RECIPE folder)")
    ap.add_argument("--folds-file", type=Path, default=ROOT / "results" / "folds.json")
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "frame_rule")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    from glaredet.cli.common import model_location

    frames = network_pass(args.manifest, args.model, args.keep, args.folds_file, args.work)
    decision = GlareDetector.load(model_location(args.model)).decision
    res = leave_group_out(frames, decision)
    print(markdown(res))
    if args.out:
        groups = sorted({f.group for f in frames})
        doc = {"study": "frame_rule", "model": args.model, "groups": groups, "held_out": res}
        write_json(args.out, doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
