"""Can a student decide its frames as its teacher does? Its checks fitted to the teacher's
frame decisions, no label read, judged by the labels on each camera left out.

A distilled student copies its teacher's maps, not its teacher's decision: the floor and
the checks its own CV chose on the release (``lab set-decision --floor cv``) are one pick
among many that the release's images barely tell apart, and on other cameras they decide
differently from the teacher's (docs/RESULTS.md, Speed: the nine-block student flags 5 of
the RC car's 36 clear frames, its teacher 1). Issue 51 asks that a student learn from its
teacher's frame decisions as well as its maps, on every shared source. This study does
that for the decision alone, with no training: every frame of ``--sources`` (and, with the
fold models, the release's images and glare-free crops out of fold) is decided by the
teacher under its own decision and by the student under each candidate: its own decision
first, then :func:`glaredet.fitchecks.candidate_checks` at each floor of :data:`FLOORS`.
The target of a fit is the teacher's flag, never the label (:func:`glaredet.fitchecks.
choose` with the teacher's flags in place of the labels: the candidate that agrees best
with the teacher, balanced over the frames it flags and the ones it does not).

Judged by the labels, per camera (a source, or a sub-folder of a frames source):

- ``teacher`` and ``own``: the teacher's decision, and the student's own;
- ``copied_elsewhere``: the student's checks fitted to the teacher on every *other*
  camera's frames (the camera itself never seen by the fit: a new camera);
- ``labels_elsewhere``: fitted on the same frames to their labels instead (as
  ``lab.studies.fit_checks``'s ``left_out``, with the floor among the candidates);
- ``copied_everywhere``: fitted to the teacher on every camera's frames (in sample for
  the frames, never for the labels): the one decision a student would ship with.

``sources`` pools the cameras of each source as ``glaredet eval`` scores it (each camera's
frames decided by its own left-out fit). Run: ``python -m lab.studies.student_checks
--student runs/student-rgb8-s2-b9-232-release-cv-checks --student-folds
runs/cv/student-rgb8-s2-b9-232-release/rgb --teacher-folds
results/cv_models/default/rgb+photometric`` (about 20 minutes on 2 cores). Writes
``results/study_student_checks.json``.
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
    candidate_checks,
    choose,
    describe_checks,
    fit_frames,
    frame_rates,
    training_reports,
)
from glaredet.io import write_json
from lab.studies.fit_checks import camera_of, release_out_of_fold, with_release

ROOT = Path(__file__).resolve().parents[2]

# the floors the student's candidates are tried at (its own decision's floor stays column 0)
FLOORS = (0.3, 0.4, 0.5, 0.6, 0.7)
JUDGED = ("teacher", "own", "copied_elsewhere", "labels_elsewhere", "copied_everywhere")


def student_candidates(
    own: DecisionConfig, floors: Sequence[float] = FLOORS
) -> list[DecisionConfig]:
    """``own`` first, then :func:`candidate_checks` of ``own`` at each of ``floors``
    (``p_min``), every other field as ``own`` has it."""
    out = [own]
    for f in floors:
        out += candidate_checks(replace(own, p_min=float(f)))
    return out


def columns_by_camera(
    flags: np.ndarray, teacher: np.ndarray, glare: np.ndarray, camera: np.ndarray
) -> dict[str, dict[str, int]]:
    """Per camera, the student's column under each fit: ``copied_elsewhere`` and
    ``labels_elsewhere`` chosen on the other cameras' frames (to ``teacher`` ``(n,) bool``
    and to ``glare`` ``(n,) bool``), ``copied_everywhere`` on all of them; ``own`` is 0.
    ``flags`` is ``(n frames, k candidates) bool``. A fit whose target is one kind only on
    its frames keeps the student's own decision (column 0)."""

    def fit(rows: np.ndarray, target: np.ndarray) -> int:
        t = target[rows]
        return 0 if t.all() or not t.any() else choose(flags[rows], t)

    everywhere = fit(np.ones(len(camera), bool), teacher)
    out = {}
    for c in dict.fromkeys(camera.tolist()):
        rest = camera != c
        out[c] = {
            "own": 0,
            "copied_elsewhere": fit(rest, teacher),
            "labels_elsewhere": fit(rest, glare),
            "copied_everywhere": everywhere,
        }
    return out


def judge(
    flags: np.ndarray,
    teacher: np.ndarray,
    glare: np.ndarray,
    camera: np.ndarray,
    source: np.ndarray,
) -> dict[str, Any]:
    """The labels' rates (:func:`frame_rates`) of every way in :data:`JUDGED`, per camera
    and per source (a source's frames each decided by its camera's fit), with each
    camera's columns."""
    cols = columns_by_camera(flags, teacher, glare, camera)
    decided = {k: np.zeros(len(glare), bool) for k in JUDGED}
    decided["teacher"] = teacher.copy()
    for c, by in cols.items():
        at = camera == c
        for k, col in by.items():
            decided[k][at] = flags[at, col]
    per_camera = {
        c: {k: frame_rates(decided[k][camera == c], glare[camera == c]) for k in JUDGED}
        for c in cols
    }
    per_source = {
        s: {k: frame_rates(decided[k][source == s], glare[source == s]) for k in JUDGED}
        for s in dict.fromkeys(source.tolist())
    }
    return {"cameras": per_camera, "sources": per_source, "columns": cols}


def _source_of(camera: str) -> str:
    return camera.split("/", 1)[0]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--student", required=True, help="the student's model folder (all images)")
    ap.add_argument("--teacher", default="default")
    ap.add_argument("--manifest", default=str(ROOT / "data" / "shared.toml"))
    ap.add_argument("--sources", default="headlights-sun,glare-free")
    ap.add_argument("--student-folds", default=None, metavar="DIR")
    ap.add_argument("--teacher-folds", default=None, metavar="DIR")
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "glare-dataset"))
    ap.add_argument("--folds-file", default=str(ROOT / "results" / "folds.json"))
    ap.add_argument("--out", default=str(ROOT / "results" / "study_student_checks.json"))
    args = ap.parse_args(argv)
    if bool(args.student_folds) != bool(args.teacher_folds):
        ap.error("--student-folds and --teacher-folds go together (the release out of fold)")
    student = GlareDetector.load(model_location(args.student))
    teacher = GlareDetector.load(model_location(args.teacher))
    reports = training_reports(args.manifest, args.sources.split(","))
    candidates = student_candidates(student.decision)

    def bar(frames: Any, n: int) -> Any:
        return tqdm(frames, total=n, desc="frames", unit="frame")

    s_table = fit_frames(student, reports, candidates, progress=bar)
    t_table = fit_frames(teacher, reports, [teacher.decision], progress=bar)
    if s_table.ids != t_table.ids:
        raise RuntimeError("the student's and the teacher's frames differ; a frame failed to read?")
    if args.student_folds:
        paths = Path(args.folds_file), Path(args.data)
        s_table = with_release(
            s_table, *release_out_of_fold(Path(args.student_folds), *paths, candidates)
        )
        t_table = with_release(
            t_table, *release_out_of_fold(Path(args.teacher_folds), *paths, [teacher.decision])
        )
    kind = {r.name: r.kind for r in reports}
    camera = np.asarray([camera_of(s, i, kind.get(s, "")) for s, i in s_table.ids])
    source = np.asarray([_source_of(c) for c in camera])
    res = judge(s_table.flags, t_table.flags[:, 0], s_table.glare, camera, source)
    res["checks"] = {
        c: {k: describe_checks(candidates[col]) + f", floor {candidates[col].p_min:g}"
            for k, col in by.items()}
        for c, by in res.pop("columns").items()
    }  # fmt: skip
    doc = {
        "student": args.student,
        "teacher": args.teacher,
        "sources": args.sources.split(","),
        "release_folds": [args.student_folds, args.teacher_folds],
        "candidates": len(candidates),
        "floors": list(FLOORS),
        "frames": {c: int((camera == c).sum()) for c in dict.fromkeys(camera.tolist())},
        "skipped": s_table.skipped,
        **res,
    }
    write_json(Path(args.out), doc)
    print(markdown(doc))
    return 0


def markdown(doc: dict[str, Any]) -> str:
    """Frames decided right per source, then per camera, each way of :data:`JUDGED`."""

    def pct(r: dict[str, Any]) -> str:
        return f"{100 * r['accuracy']:.1f}%"

    head = "| frames of | " + " | ".join(JUDGED) + " |\n|---|" + "---:|" * len(JUDGED)
    rows = [f"| {name} | " + " | ".join(pct(v[k]) for k in JUDGED) + " |"
            for part in ("sources", "cameras") for name, v in doc[part].items()]  # fmt: skip
    return "\n".join([head, *rows])


if __name__ == "__main__":
    raise SystemExit(main())
