"""The ``eval`` subcommand: a model (or the learning-free baseline) on every source of a
manifest, as one table."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from glaredet.cli.common import (
    Subparsers,
    Usage,
    add_model_args,
    apply_frame_rule,
    detector_from_args,
    logger,
    model_location,
    refuse_existing,
)

__all__ = ["add_eval"]


def _cv_name(fold_model: Path) -> str:
    """The cross-validation a fold model belongs to, by its folders: ``CV/fold_k`` ->
    ``CV``, and ``RECIPE/COMBO/fold_k`` (the lab's, COMBO e.g. ``rgb+photometric``) ->
    ``RECIPE``, so that two recipes' folds do not share a name."""
    from glaredet.representations import NAMES

    parent = fold_model.resolve().parent
    if parent.name and set(parent.name.split("+")) <= set(NAMES):
        return parent.parent.name
    return parent.name


def _model_name(args: argparse.Namespace) -> str:
    if args.baseline:
        return "baseline-v240"
    if args.leave_source_out:
        name = f"{Path(args.recipe).stem if args.recipe else 'default'}-leave-source-out"
    elif args.fold_models:
        name = f"{_cv_name(Path(args.fold_models[0]))}-out-of-fold"
    else:
        name = Path(args.model).name if args.model else "default"
    return (
        name
        + ("-no-score" if args.no_frame_score else "")
        + ("-score-checks" if args.score_checks else "")
    )


def _chosen_specs(args: argparse.Namespace) -> list[Any]:
    """The judged sources of the manifest (role eval or both), only ``--sources`` if given."""
    from glaredet.sources import read_manifest

    specs = [s for s in read_manifest(args.manifest) if s.role in ("eval", "both")]
    if args.sources:
        wanted = args.sources.split(",")
        unknown = sorted(set(wanted) - {s.name for s in specs})
        if unknown:
            raise Usage(f"--sources: no evaluated source named {unknown} in {args.manifest}")
        specs = [s for s in specs if s.name in wanted]
    return specs


def _held_out_detectors(
    args: argparse.Namespace, names: list[str]
) -> tuple[dict[str, Any], dict[str, str]]:
    """Per source name, the detector of a model that never saw it (trained as needed), and
    that model's folder name."""
    from glaredet.detector import GlareDetector
    from glaredet.training import SHIPPED_DEFAULT_RECIPE, recipe
    from glaredet.training.leaveout import ensure_trained, plan

    if not args.work:
        raise Usage("--leave-source-out needs --work DIR (where its models are trained)")
    model, tcfg = recipe(args.recipe or SHIPPED_DEFAULT_RECIPE)
    if args.epochs is not None:
        tcfg = replace(tcfg, epochs=args.epochs)
    if args.threads is not None:
        tcfg = replace(tcfg, threads=args.threads)
    log = logger(args.log)
    out: dict[str, Any] = {}
    by: dict[str, str] = {}
    loaded: dict[Path, Any] = {}
    for held in plan(args.manifest, args.work):
        if held.source not in names:
            continue
        d = ensure_trained(
            args.manifest,
            held,
            model,
            tcfg,
            args.recipe or "default",
            log=log,
            teacher_work=args.teacher_work or (),
            init=model_location(args.init) if args.init else None,
        )
        if d not in loaded:
            loaded[d] = GlareDetector.load(d, backend="torch", threads=args.threads)
        out[held.source], by[held.source] = loaded[d], d.name
    return out, by


def _out_of_fold(args: argparse.Namespace) -> Any:
    """The fold models of ``--fold-models``, each with the frames it saw."""
    from glaredet.detector import GlareDetector
    from glaredet.evaluate import OutOfFold

    models = []
    for d in args.fold_models:
        det = GlareDetector.load(d, backend=args.backend, threads=args.threads)
        seen = det.info.get("trained_on")
        if not isinstance(seen, list):
            raise Usage(
                f"{d}: its config.json does not list the frames it trained on (trained_on); "
                "out-of-fold scoring needs models trained by this version of glaredet"
            )
        models.append((det, frozenset([*seen, *det.info.get("val_ids", [])])))
    return OutOfFold(models)


def _models_of(detectors: Any) -> list[Any]:
    """The models behind ``detectors`` (a fold set's members)."""
    from glaredet.evaluate import OutOfFold

    out = []
    for d in detectors:
        out += [m for m, _ in d.models] if isinstance(d, OutOfFold) else [d]
    return out


def _cmd_eval(args: argparse.Namespace) -> int:
    from glaredet.evaluate import BrightnessBaseline, contact_sheet, evaluate_source, markdown
    from glaredet.io import atomic_open, write_image, write_json
    from glaredet.sources import usable_source

    if args.max_frames is not None and args.max_frames < 1:
        raise Usage(f"--max-frames must be >= 1, got {args.max_frames}")
    if (args.no_frame_score or args.score_checks) and args.baseline:
        raise Usage("--no-frame-score and --score-checks apply to a model, not to --baseline")
    chosen = [args.leave_source_out, bool(args.fold_models), args.baseline, bool(args.model)]
    if sum(chosen) > 1:
        raise Usage("give one of --model, --baseline, --fold-models and --leave-source-out")
    if args.init and not args.leave_source_out:
        raise Usage("--init starts the held-out models: it needs --leave-source-out")
    specs = _chosen_specs(args)
    name = _model_name(args)
    out = Path(args.out)
    targets = [out / f"{name}.json", out / f"{name}.md", out / f"{name}_worst.png"]
    refuse_existing(targets, args.force)
    reports = [usable_source(spec, args.manifest) for spec in specs]  # all checked first
    detectors: dict[str, Any]
    scored_by: dict[str, str] = {}
    if args.leave_source_out:
        detectors, scored_by = _held_out_detectors(args, [s.name for s in specs])
    elif args.fold_models:
        folds = _out_of_fold(args)
        detectors = {s.name: folds for s in specs}
        scored_by = {s.name: "its fold's model" for s in specs}
    else:
        one = BrightnessBaseline() if args.baseline else detector_from_args(args)
        detectors = {s.name: one for s in specs}
    if args.leave_source_out or args.fold_models:  # (--model's: by detector_from_args)
        apply_frame_rule(_models_of(detectors.values()), args)
    progress = sys.stderr.isatty()
    rows = []
    for report in reports:
        row = evaluate_source(detectors[report.name], report, progress, args.max_frames)
        row.scored_by = scored_by.get(report.name)
        rows.append(row)
    table = markdown(name, rows)
    sheet = contact_sheet(detectors, rows, reports)  # all computed before anything is written
    doc = {"model": name, "manifest": str(args.manifest), "sources": [r.to_json() for r in rows]}
    write_json(targets[0], doc)
    write_image(targets[2], sheet)
    with atomic_open(targets[1], "w") as fh:
        fh.write(table + f"\nWorst frames: `{targets[2].name}`.\n")
    print(table, end="")
    print(f"wrote {targets[0]}, {targets[1].name}, {targets[2].name}", file=sys.stderr)
    return 0


def add_eval(sub: Subparsers) -> None:
    """``glaredet eval MANIFEST --out DIR``: one table of a model over a manifest's sources."""
    ev = sub.add_parser("eval", help="score a model on every source of a dataset manifest")
    ev.add_argument("manifest", help="a manifest (.toml) of sources (glaredet.sources)")
    ev.add_argument("--out", required=True, help="folder for <model>.json, .md, _worst.png")
    add_model_args(ev)
    ev.add_argument(
        "--baseline", action="store_true", help="score the V >= 240 baseline instead of a model"
    )
    ev.add_argument("--sources", default=None, help="only these sources, comma-separated")
    ev.add_argument(
        "--max-frames", type=int, default=None, help="at most this many frames per source"
    )
    ev.add_argument("--force", action="store_true", help="replace existing outputs")
    ev.add_argument(
        "--fold-models",
        nargs="+",
        default=None,
        metavar="MODEL_DIR",
        help="the fold models of a cross-validation: each frame scored out of fold, by the "
        "first of them that never trained or validated on it",
    )
    lso = ev.add_argument_group("leave-source-out (what a new camera looks like)")
    lso.add_argument(
        "--leave-source-out",
        action="store_true",
        help="score each source with a model trained on the manifest's other sources "
        "(trained under --work as needed, reused when finished; glaredet.training.leaveout)",
    )
    lso.add_argument("--recipe", default=None, help="the recipe those models are trained with")
    lso.add_argument("--work", default=None, help="folder for the held-out models")
    lso.add_argument(
        "--teacher-work",
        action="append",
        default=None,
        metavar="WORK",
        help="for a recipe that distils: a teacher's --work folder (one per teacher); each "
        "held-out model learns from the teacher's model that left out the same sources",
    )
    lso.add_argument(
        "--init",
        default=None,
        metavar="MODEL",
        help="start each held-out model from this model (a name or folder; a recipe that "
        "fine-tunes needs it); refused for a source it trained on",
    )
    lso.add_argument("--epochs", type=int, default=None, help="override the recipe's epochs")
    lso.add_argument("--log", default=None, help="append training progress to this file")
    ev.set_defaults(func=_cmd_eval)
