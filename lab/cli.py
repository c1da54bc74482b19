"""The lab's command, ``python -m lab``: cross-validation, ablation, ensembles scored out
of fold, baselines, paired comparisons, the report, and a model's decision from a CV.

It imports :mod:`glaredet` (never the other way round) and shares its command helpers.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from glaredet.cli.common import Subparsers, Usage, command_parser, err, logger, run
from glaredet.errors import GlareDetError

__all__ = ["build_parser", "main"]

# set-decision's --rule: what each choice of the checks is, -> its name in lab.selection and
# in the stored CV files (whose "default" prefix predates the shipped models' names)
RULE_NAMES = {"f1-minus-alarms": "default", "alarm-budget": "budget"}


def _cmd_data_folds(args: argparse.Namespace) -> int:
    from glaredet.dataset import check_dataset, make_folds, save_folds

    report = check_dataset(args.dir)
    if not report.usable:
        err(f"{args.dir}: no usable image/mask pair")
        return 1
    folds = make_folds(report.usable, k=args.k, seed=args.seed)
    save_folds(args.out, folds, seed=args.seed, dataset=args.dataset_name, pairs=len(report.usable))
    print(f"wrote {args.out}: {args.k} folds over {len(report.usable)} pairs (seed {args.seed})")
    return 0


def _cmd_set_decision(args: argparse.Namespace) -> int:
    from glaredet.errors import ResultsError
    from glaredet.modelio import read_model_files, set_decision
    from lab.selection import decision_from_cv

    try:
        doc = json.loads(Path(args.from_cv).read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise Usage(
            f"{args.from_cv}: not JSON ({exc}); give an assembled results/<dir>/<combo>.json"
        ) from exc
    files = read_model_files(args.model)
    try:
        d = decision_from_cv(
            doc,
            files.decision,
            RULE_NAMES[args.rule],
            args.floor,
            args.checks,
            args.from_cv,
            args.grow,
        )
    except ResultsError as exc:
        raise Usage(str(exc)) from exc
    if args.p_min is not None:
        if not 0.0 <= args.p_min <= 1.0:
            raise Usage(f"--p-min must be in [0, 1], got {args.p_min}")
        d = replace(d, p_min=args.p_min)
    if args.white is not None:
        d = _with_white(d, args.white)
    path = set_decision(args.model, d)
    from glaredet.onnxexport import restamp_onnx

    onnx_note = (
        "its model.onnx now embeds it"
        if restamp_onnx(args.model)
        else f"now re-export the ONNX file: glaredet export {args.model} --force"
    )
    print(f"{path}: decision {d.to_dict()}; {onnx_note}")
    return 0


def _with_white(d: Any, spec: str) -> Any:
    """``d`` with its white-clipping check read as ``spec`` says: ``CHANNEL@LEVEL``."""
    channel, _, level = spec.partition("@")
    try:
        return replace(d, saturation_channel=channel, saturation_level=int(level))
    except ValueError as exc:
        raise Usage(f"--white {spec!r}: {exc}; give min@LEVEL or max@LEVEL, e.g. max@255") from exc


def _cmd_cv(args: argparse.Namespace) -> int:
    from lab.experiments import run_cv

    log = logger(args.log, echo=True)
    folds = [int(k) for k in args.folds.split(",")] if args.folds else None
    doc = run_cv(
        args.data,
        args.representations,
        args.recipe,
        args.folds_file,
        args.out,
        args.work,
        only_folds=folds,
        log=log,
        threads=args.threads,
        extra_sources=args.extra_sources,
        keep_dir=args.keep,
    )
    print_cv(doc, args.representations)
    return 0


def print_cv(doc: dict[str, Any] | None, combo: object) -> None:
    if doc is None:
        print(f"{combo}: some folds still to do; rerun to continue")
        return
    s = doc["summary"]["default"]
    print(
        f"{doc['combo']}: per-image F1 {s['f1']:.4f} ± {s['f1_std']:.4f}, precision "
        f"{s['precision']:.4f}, recall {s['recall']:.4f}, pooled F1 {s['pooled_f1']:.4f}"
    )


def _cmd_ablation(args: argparse.Namespace) -> int:
    from glaredet.dataset import find_samples
    from glaredet.training import prepare
    from lab.experiments import ALL_COMBOS, check_same_recipe, combo_name, recipe_doc, run_cv
    from lab.recipes import recipe

    log = logger(args.log, echo=True)
    combos = ALL_COMBOS
    if args.only:
        wanted = {combo_name(c) for c in args.only.split(";")}
        combos = tuple(c for c in ALL_COMBOS if combo_name(c) in wanted)
    model, _ = recipe(args.recipe)
    prepared = None
    for c in combos:
        done = Path(args.out) / f"{combo_name(c)}.json"
        if done.exists():
            check_same_recipe(done, recipe_doc(args.recipe, c))  # another recipe's: an error
            log(f"{combo_name(c)}: done, skipped")
            continue
        if prepared is None:
            samples = [s for s in find_samples(args.data) if s.complete]
            prepared = prepare(samples, model.input_size)
        doc = run_cv(
            args.data,
            c,
            args.recipe,
            args.folds_file,
            args.out,
            args.work,
            log=log,
            prepared=prepared,
            threads=args.threads,
            keep_dir=args.keep,
        )
        print_cv(doc, combo_name(c))
    return 0


def _cmd_cv_ensemble(args: argparse.Namespace) -> int:
    from lab.experiments import run_ensemble_cv

    members = []
    for m in args.members:
        recipe_name, sep, reps = m.partition(":")
        if not sep or not recipe_name or not reps:
            raise Usage(f"member {m!r}: expected RECIPE:REPRESENTATIONS, e.g. default:rgb,hsv")
        members.append((recipe_name, reps))
    doc = run_ensemble_cv(
        args.data,
        members,
        args.folds_file,
        args.out,
        args.work,
        name=args.name,
        log=logger(args.log, echo=True),
        keep_dir=args.keep,
    )
    print_cv(doc, doc["combo"])
    return 0


def _cmd_baseline(args: argparse.Namespace) -> int:
    from lab.experiments import BASELINES, run_baseline

    for name in args.names.split(",") if args.names else list(BASELINES):
        doc = run_baseline(args.data, name, args.folds_file, args.out)
        print_cv(doc, name)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from lab.compare import compare, markdown, seed_markdown, seed_spread

    if args.b_seeds and not args.seeds:
        raise GlareDetError("--b-seeds needs --seeds: the spread is measured on A's trainings")
    paired = markdown(compare(args.a, args.b, args.metric), args.a, args.b)
    if args.seeds:
        a, b = [args.a, *args.seeds], [args.b, *(args.b_seeds or [])]
        print(paired + "\n\n" + seed_markdown(seed_spread(a, b, args.metric), a, b))
    else:
        print(paired)
        print(
            "\n(The standard error counts the images' noise, not the training's: another seed "
            "of A's recipe can land as far off on a few folds. Give --seeds A2 [A3 ...], other "
            "trainings of A's recipe, to set B against their spread.)"
        )
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from lab.report import REPORTED_RESULTS, SHIPPED_CV_FILES, write_report

    sized: dict[str, str] = {}
    if args.by_size is None:  # the default: the shipped models' CV files that are here
        sized = {k: v for k, v in SHIPPED_CV_FILES.items() if Path(v).is_file()}
    for spec in args.by_size or []:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            raise Usage(f"--by-size takes NAME=FILE (e.g. fast=results/cv/x.json), got {spec!r}")
        sized[name] = path
    text = write_report(
        args.results or list(REPORTED_RESULTS),
        args.paper,
        args.out,
        args.figures,
        args.figures_from,
        by_size=sized,
    )
    print(text)
    return 0


def add_folds(sub: Subparsers) -> None:
    """``folds DIR``: k seeded folds over a dataset's usable pairs."""
    fo = sub.add_parser("folds", help="write k seeded folds over the usable pairs")
    fo.add_argument("dir")
    fo.add_argument("--k", type=int, default=8)
    fo.add_argument("--seed", type=int, default=0)
    fo.add_argument("--dataset-name", default="maesfahani/glaredetection@27d26f9")
    fo.add_argument("--out", default="results/folds.json")
    fo.set_defaults(func=_cmd_data_folds)


def add_set_decision(sub: Subparsers) -> None:
    """``set-decision MODEL --from-cv FILE``: a model's checks, as a CV chose them."""
    sd = sub.add_parser(
        "set-decision", help="give a model the decision checks chosen by cross-validation"
    )
    sd.add_argument("model", help="model directory")
    sd.add_argument("--from-cv", required=True, help="an assembled results/<dir>/<combo>.json")
    sd.add_argument(
        "--rule",
        choices=tuple(RULE_NAMES),
        default="f1-minus-alarms",
        help="the checks the CV chose for the best F1 minus the false-alarm rate "
        "(f1-minus-alarms, the default; stored in CV files under the prefix 'default') or "
        "for the best F1 within 5%% false alarms (alarm-budget; stored as 'budget_5pct')",
    )
    sd.add_argument(
        "--floor",
        choices=("own", "cv"),
        default="own",
        help="keep the model's probability floor p_min (tuned on its validation images; "
        "default) or take the one the CV chose on its out-of-fold images, with the checks "
        "the rule chose at that floor (cv)",
    )
    sd.add_argument(
        "--p-min",
        type=float,
        default=None,
        help="set the floor p_min to this value in [0, 1] instead (e.g. one a study chose)",
    )
    sd.add_argument(
        "--checks",
        choices=("all", "white"),
        default="all",
        help="the checks chosen from the whole grid (all; default) or from the gates that "
        "call a region washed out only where every channel clips (white; needs --floor cv)",
    )
    sd.add_argument(
        "--grow",
        action="store_true",
        help="also grow the found regions to the lower level the CV chose for a mean recall "
        "of at least decision.MIN_RECALL (grow_to; needs --floor cv): a mask that misses "
        "less glare, at some cost in precision, with the same frames flagged",
    )
    sd.add_argument(
        "--white",
        default=None,
        metavar="CHANNEL@LEVEL",
        help="then read the white-clipping check on this channel at this level (min@245: "
        "every channel clipped; max@254: a channel within a code value of full scale, as "
        "the shipped models read it, results/study_white_channel.json)",
    )
    sd.set_defaults(func=_cmd_set_decision)


def _cv_common(sp: argparse.ArgumentParser, out: str) -> None:
    sp.add_argument("--data", required=True, help="dataset folder")
    sp.add_argument("--recipe", default="ablation")
    sp.add_argument("--folds-file", default="results/folds.json")
    sp.add_argument("--out", default=out, help="results folder")
    sp.add_argument("--work", default="runs/cv", help="checkpoints of folds in progress")
    sp.add_argument(
        "--keep",
        default=None,
        metavar="DIR",
        help="also keep each finished fold's model (config and weights) in this committed "
        "folder, where a fresh checkout finds it (a CV longer than one session)",
    )
    sp.add_argument("--log", default=None, help="append progress lines to this file")
    sp.add_argument("--threads", type=int, default=None, help="torch CPU threads")


def add_cv(sub: Subparsers) -> None:
    """``cv``: the cross-validation of one combination (resumable)."""
    cv = sub.add_parser("cv", help="8-fold cross-validation of one combination")
    _cv_common(cv, "results/cv")
    cv.add_argument("--representations", default="rgb,photometric")
    cv.add_argument("--folds", default=None, help="only these folds, e.g. 0,1 (default all)")
    cv.add_argument(
        "--extra-sources",
        default=None,
        metavar="MANIFEST",
        help="a manifest whose other sources (boxes, glare-free frames) join every fold's "
        "training; folds and scoring stay the release's",
    )
    cv.set_defaults(func=_cmd_cv)


def add_ablation(sub: Subparsers) -> None:
    """``ablation``: the cross-validation of every combination (resumable)."""
    ab = sub.add_parser("ablation", help="cross-validate all 15 combinations (resumable)")
    _cv_common(ab, "results/cv")
    ab.add_argument("--only", default=None, help="only these combos, ';'-separated")
    ab.set_defaults(func=_cmd_ablation)


def add_cv_ensemble(sub: Subparsers) -> None:
    """``cv-ensemble``: an ensemble of cross-validated models, scored out of fold."""
    ce = sub.add_parser(
        "cv-ensemble", help="score an ensemble of cross-validated models (no training)"
    )
    ce.add_argument("--data", required=True, help="dataset folder")
    ce.add_argument(
        "--members",
        nargs="+",
        required=True,
        help="RECIPE:REPRESENTATIONS of each member, e.g. default:rgb,photometric default:rgb,hsv",
    )
    ce.add_argument("--folds-file", default="results/folds.json")
    ce.add_argument("--out", default="results/cv_ensemble", help="results folder")
    ce.add_argument(
        "--work", default="runs/cv", help="where `python -m lab cv` left the fold models"
    )
    ce.add_argument(
        "--keep", default=None, metavar="DIR", help="kept fold models (`lab cv --keep`)"
    )
    ce.add_argument("--name", default=None, help="result name (default: from the members)")
    ce.add_argument("--log", default=None, help="append progress lines to this file")
    ce.set_defaults(func=_cmd_cv_ensemble)


def add_baseline(sub: Subparsers) -> None:
    """``baseline``: the learning-free baselines under the CV protocol."""
    bl = sub.add_parser("baseline", help="learning-free baselines under the CV protocol")
    bl.add_argument("--data", required=True)
    bl.add_argument("--names", default=None, help="baseline-photometric-otsu,baseline-v240")
    bl.add_argument("--folds-file", default="results/folds.json")
    bl.add_argument("--out", default="results/cv")
    bl.set_defaults(func=_cmd_baseline)


def add_compare(sub: Subparsers) -> None:
    """``compare A B``: two CV results image by image."""
    cm = sub.add_parser(
        "compare", help="two CV results image by image: paired difference, wins, per fold"
    )
    cm.add_argument("a", help="CV file (results/<dir>/<combo>.json) or fold-records folder")
    cm.add_argument("b", help="the same kind as A; differences are B - A")
    cm.add_argument("--metric", default="f1", help="f1, precision, recall, iou or accuracy")
    cm.add_argument(
        "--seeds",
        nargs="+",
        metavar="RESULT",
        help="other trainings of A's recipe (other seeds, the same kind as A): also set B "
        "against A's mean over trainings, with a standard error from their spread",
    )
    cm.add_argument(
        "--b-seeds",
        nargs="+",
        metavar="RESULT",
        help="other trainings of B's recipe (with --seeds): B's mean over them all",
    )
    cm.set_defaults(func=_cmd_compare)


def add_report(sub: Subparsers) -> None:
    """``report``: tables and figures from the stored results."""
    rp = sub.add_parser("report", help="tables and figures from stored results")
    rp.add_argument(
        "results",
        nargs="*",
        help="results folders (default: the full cross-validations, "
        "glaredet.report.REPORTED_RESULTS)",
    )
    rp.add_argument("--paper", default="../shared/paper/table1.csv")
    rp.add_argument("--out", default="results/REPORT.md")
    rp.add_argument("--figures", default="results/figures")
    rp.add_argument(
        "--figures-from",
        default="results/cv_ablation",
        help="the results folder the figures show (one recipe for every combination)",
    )
    rp.add_argument(
        "--by-size",
        nargs="*",
        metavar="NAME=FILE",
        default=None,
        help="CV files whose per-image metrics are shown by the size of the glare "
        "(a table and by_size.png); default: the shipped models' (those under the current "
        "folder); none: --by-size alone",
    )
    rp.set_defaults(func=_cmd_report)


SUBCOMMANDS = (
    add_folds,
    add_cv,
    add_ablation,
    add_cv_ensemble,
    add_baseline,
    add_compare,
    add_report,
    add_set_decision,
)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every lab subcommand."""
    return command_parser(
        "python -m lab", "glaredet's research: CV, ablation, reports.", SUBCOMMANDS
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the lab's command; returns the exit code."""
    return run(build_parser(), argv)
