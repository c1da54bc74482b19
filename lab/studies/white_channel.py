"""Which channel should the white-clipping check read: every channel clipped (white), or
any channel at full scale?

The checks keep a region of the Otsu + floor mask only if some of its pixels are washed
out (``glaredet.decision``). Read on min(R, G, B) at 245, a low sun in compressed video,
yellow or orange at its core, has no washed-out pixel, and the frame is missed; read on
max(R, G, B) at 255 (a channel at the sensor's full scale), an orange sky can pass. This
study decides every frame under the model's own checks and under the same checks with
only the white-clipping rule changed (:data:`RULES`), nothing fitted:

- the frames of ``--sources`` of a manifest by ``--model`` (which never trained on them:
  the shipped models trained on the release alone), split by camera and, for the box
  source, by what its boxes hold (a sun, headlights only, nothing);
- with ``--release-folds``, the release out of fold: each image, and each of its
  glare-free crops (:func:`lab.glarefree.glare_free_crops`, the 173 that the CV counts),
  by the CV's fold model that never saw it, under the same decisions (the fold models'
  networks with ``--model``'s checks); and each image's pixel F1 under each, paired with
  the CV's own rule (``release_pixel_f1``).

Run: ``python -m lab.studies.white_channel --model default --release-folds
results/cv_models/default/rgb+photometric --out results/study_white_channel.json``
(about 3 minutes on 2 cores); ``--model fast --out results/study_white_channel_fast.json``
without fold models.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from glaredet.cli.common import model_location
from glaredet.decision import DecisionConfig
from glaredet.detector import GlareDetector
from glaredet.fitchecks import (
    decide_each,
    fit_frames,
    frame_flags,
    frame_rates,
    training_reports,
)
from glaredet.io import write_json
from lab.studies.fit_checks import camera_of, release_folds
from lab.studies.frame_rule import _kind

ROOT = Path(__file__).resolve().parents[2]

Rules = tuple[tuple[str, dict[str, Any]], ...]

# (name, the white-clipping fields changed) — every other field is the model's own
RULES: Rules = (
    ("own", {}),
    ("min@245", {"saturation_channel": "min", "saturation_level": 245}),
    ("min@235", {"saturation_channel": "min", "saturation_level": 235}),
    ("max@250", {"saturation_channel": "max", "saturation_level": 250}),
    ("max@254", {"saturation_channel": "max", "saturation_level": 254}),
    ("max@255", {"saturation_channel": "max", "saturation_level": 255}),
)
# the rule the paired F1 differences are taken against: the CV's own
REFERENCE = "min@245"


def decisions(own: DecisionConfig, rules: Rules = RULES) -> list[DecisionConfig]:
    """``own`` under each of ``rules``, in order."""
    return [replace(own, **fields) for _, fields in rules]


def frame_kinds(reports: Sequence[Any]) -> dict[tuple[str, str], str]:
    """``(source, frame id) -> camera:kind``: the camera (a frames source's sub-folder) and
    what the frame's labels hold (``sun``, ``headlights``, ``clear``)."""
    out = {}
    for rep in reports:
        for f in rep.frames:
            kind = _kind(f) if rep.kind != "frames" else "clear"
            out[(rep.name, f.id)] = f"{camera_of(rep.name, f.id, rep.kind)}:{kind}"
    return out


def release_flags(
    fold_models: Path, folds_file: Path, data: Path, candidates: list[DecisionConfig]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(images (199, k) bool, crops (n, k) bool, f1 (199, k) float)``: the release's
    images and glare-free crops (:func:`lab.studies.fit_checks.release_folds`), each decided
    under every candidate by the fold model that never saw it, and each image's pixel F1
    under it (the mask at the image's size against its drawn mask,
    :func:`glaredet.metrics.scores`)."""
    from glaredet.metrics import counts, scores

    images, crops, f1 = [], [], []
    for det, pairs, cut in release_folds(fold_models, folds_file, data):
        for image, truth in pairs:
            found = decide_each(det, image, candidates, (image.shape[1], image.shape[0]))
            images.append([r.has_glare for r in found])
            f1.append([scores(counts(r.mask, truth))["f1"] for r in found])
        crops.append(frame_flags(det, cut, candidates))
    return np.array(images, bool), np.concatenate(crops), np.array(f1)


def minus_key(reference: str) -> str:
    """The key of a rule's paired difference from ``reference``: ``minus_min245``."""
    return "minus_" + "".join(ch for ch in reference if ch.isalnum())


def paired_f1(f1: np.ndarray, rules: Rules = RULES, reference: str = REFERENCE) -> dict[str, Any]:
    """Per rule: the images' mean F1 (``f1 (n, len(rules))``), and its paired difference
    from the rule ``reference`` with the standard error of that mean."""
    ref = f1[:, [r for r, _ in rules].index(reference)]
    out = {}
    for j, (r, _) in enumerate(rules):
        d = f1[:, j] - ref
        out[r] = {
            "f1": round(float(f1[:, j].mean()), 4),
            minus_key(reference): round(float(d.mean()), 4),
            "se": round(float(d.std(ddof=1) / np.sqrt(len(d))), 4),
        }
    return out


def rates_by_group(
    flags: np.ndarray, glare: np.ndarray, groups: Sequence[str], rules: Rules = RULES
) -> dict[str, Any]:
    """Per group: its frame count and, per rule, ``frame_rates`` of its frames (``flags
    (n, len(rules))``)."""
    names = np.asarray(groups)
    out: dict[str, Any] = {}
    for g in dict.fromkeys(groups):
        at = names == g
        rates = {r: frame_rates(flags[at, j], glare[at]) for j, (r, _) in enumerate(rules)}
        out[g] = {"frames": int(at.sum()), "rules": rates}
    return out


def markdown(res: dict[str, Any]) -> str:
    """Frames flagged per group and rule (recall for glare groups, false alarms for clear);
    the rules are ``res["rules"]`` (default :data:`RULES`), in order."""
    rules = list(res.get("rules", dict(RULES)))
    reference = res.get("reference", REFERENCE)
    minus = minus_key(reference)
    lines = [
        "| group | frames | " + " | ".join(rules) + " |",
        "|---|---:|" + "---:|" * len(rules),
    ]
    for g, row in res["groups"].items():
        cells = []
        for r in rules:
            rate = row["rules"][r]
            v = rate["recall"] if rate["recall"] is not None else rate["false_alarms"]
            cells.append(f"{100 * v:.1f}%")
        lines.append(f"| {g} | {row['frames']} | " + " | ".join(cells) + " |")
    if "release_pixel_f1" in res:
        f1 = res["release_pixel_f1"]
        cells = [f"{f1[r]['f1']:.4f} ({f1[r][minus]:+.4f} ± {f1[r]['se']:.4f})" for r in rules]
        n = res.get("release_images", 199)
        head = f"| release: pixel F1 (against {reference}) | {n} | "
        lines.append(head + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    return run_study(argv, __doc__, RULES, REFERENCE, "study_white_channel.json")


def run_study(
    argv: Sequence[str] | None, doc: str | None, rules: Rules, reference: str, out: str
) -> int:
    """Every frame of ``--sources`` (and with ``--release-folds`` the release out of fold)
    decided under ``--model``'s checks changed by each of ``rules``; writes ``--out``
    (default ``results/<out>``) and prints the table."""
    args = _parser(doc, out).parse_args(argv)
    det = GlareDetector.load(model_location(args.model))
    res = _run(args, det, rules, reference)
    write_json(args.out, res)
    print(res["markdown"])
    print(f"wrote {args.out}")
    return 0


def _parser(doc: str | None, out: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=(doc or "").split("\n\n")[0])
    ap.add_argument("--manifest", default=str(ROOT / "data" / "shared.toml"))
    ap.add_argument("--model", default="default")
    ap.add_argument("--sources", default="headlights-sun,glare-free")
    ap.add_argument("--release-folds", default=None, help="the CV's kept fold models")
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "glare-dataset"))
    ap.add_argument("--folds-file", default=str(ROOT / "results" / "folds.json"))
    ap.add_argument("--out", default=str(ROOT / "results" / out))
    return ap


def _run(
    args: argparse.Namespace, det: GlareDetector, rules: Rules, reference: str
) -> dict[str, Any]:
    """The study's document: rates per group and rule, and the release's paired F1."""
    candidates = decisions(det.decision, rules)
    reports = training_reports(args.manifest, args.sources.split(","))
    bar = lambda frames, n: tqdm(frames, total=n, desc="frames", unit="frame")  # noqa: E731
    table = fit_frames(det, reports, candidates, progress=bar)
    kinds = frame_kinds(reports)
    flags, glare = table.flags, table.glare
    groups = [kinds[(s, i)] for s, i in table.ids]
    if args.release_folds:
        images, crops, f1 = release_flags(
            Path(args.release_folds), Path(args.folds_file), Path(args.data), candidates
        )
        flags = np.concatenate([flags, images, crops])
        glare = np.concatenate([glare, np.ones(len(images), bool), np.zeros(len(crops), bool)])
        groups += ["release:glare"] * len(images) + ["release crops:clear"] * len(crops)
    res = {
        "model": args.model,
        "own_checks": det.decision.to_dict(),
        "rules": dict(rules),
        "reference": reference,
        "release_folds": args.release_folds,
        "groups": rates_by_group(flags, glare, groups, rules),
    }
    if args.release_folds:
        res["release_images"] = len(images)
        res["release_pixel_f1"] = paired_f1(f1, rules, reference)
    res["markdown"] = markdown(res)
    return res


if __name__ == "__main__":
    raise SystemExit(main())
