"""The ``glaredet`` command: parse arguments, call the library, print.

Exit codes: 0 success, 1 a failure (bad input, bad model, no usable data), 2 usage error.
Every failure prints one line ``glaredet: error: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from glaredet.errors import GlareDetError

__all__ = ["main"]


class _Usage(Exception):
    """A usage error found after parsing (exit 2)."""


def _err(msg: str) -> None:
    print(f"glaredet: error: {msg}", file=sys.stderr)


def _refuse_existing(paths: Sequence[Path], force: bool) -> None:
    if force:
        return
    existing = [p for p in paths if p.exists()]
    if existing:
        raise _Usage(f"{existing[0]} exists; pass --force to replace it")


# ---------------------------------------------------------------- data check
def _cmd_data_check(args: argparse.Namespace) -> int:
    from glaredet.dataset import check_dataset

    report = check_dataset(args.dir, progress=not args.json and sys.stderr.isatty())
    if args.json:
        print(json.dumps(report.to_json(), indent=1))
    else:
        print(report.to_text())
    if not report.usable:
        _err(f"{args.dir}: no usable image/mask pair; see the problems above")
        return 1
    return 0


def _cmd_data_folds(args: argparse.Namespace) -> int:
    from glaredet.dataset import check_dataset, make_folds, save_folds

    report = check_dataset(args.dir)
    if not report.usable:
        _err(f"{args.dir}: no usable image/mask pair")
        return 1
    folds = make_folds(report.usable, k=args.k, seed=args.seed)
    save_folds(args.out, folds, seed=args.seed, dataset=args.dataset_name, pairs=len(report.usable))
    print(f"wrote {args.out}: {args.k} folds over {len(report.usable)} pairs (seed {args.seed})")
    return 0


# ---------------------------------------------------------------- represent
def _cmd_represent(args: argparse.Namespace) -> int:
    from glaredet.io import read_image, write_image
    from glaredet.visualize import representation_images, representation_panel

    image = read_image(args.image)
    out = Path(args.out)
    stem = Path(args.image).stem
    names = ["rgb", "hsv", "contrast", "photometric", "panel"]
    targets = {n: out / f"{stem}_{n}.png" for n in names}
    _refuse_existing(list(targets.values()), args.force)
    ims = representation_images(image, window=args.window, stride=args.stride)
    ims["panel"] = representation_panel(image, window=args.window)
    for n in names:
        write_image(targets[n], ims[n])
    print(f"wrote {len(names)} images to {out}/ ({stem}_panel.png shows all four side by side)")
    return 0


# ---------------------------------------------------------------- demo
def _detector(args: argparse.Namespace) -> Any:
    """The detector of ``--model`` (a shipped name or a directory/.onnx), ``--backend``,
    ``--threads``."""
    from glaredet.detector import PRETRAINED, GlareDetector

    model = args.model or "default"
    kw = {"backend": args.backend, "threads": args.threads}
    if model in PRETRAINED and not Path(model).exists():
        det = GlareDetector.from_pretrained(model, **kw)
    else:
        det = GlareDetector.load(model, **kw)
    if getattr(args, "white_level", None) is not None:
        try:
            det.decision = replace(det.decision, white_level=args.white_level)
        except ValueError as exc:
            raise _Usage(f"--white-level: {exc}") from exc
    return det


def _cmd_demo(args: argparse.Namespace) -> int:
    from glaredet.io import read_image, write_image
    from glaredet.synthetic import example_scene
    from glaredet.visualize import overlay, representation_panel

    out = Path(args.out)
    if args.image:
        image = read_image(args.image)
        stem = Path(args.image).stem
    else:
        image, _ = example_scene()
        stem = "example"
    detector = _detector(args)
    result = detector.detect(image)
    if not args.image:
        write_image(out / f"{stem}.png", image)
    write_image(out / f"{stem}_mask.png", result.mask.astype("uint8") * 255)
    write_image(out / f"{stem}_overlay.jpg", overlay(image, result.mask))
    write_image(out / f"{stem}_panel.png", representation_panel(image))
    verdict = "GLARE" if result.has_glare else "no glare"
    print(
        f"{stem}: {image.shape[1]}x{image.shape[0]}: {verdict}, "
        f"{result.glare_fraction:.1%} of the image in {len(result.regions)} region(s), "
        f"threshold {result.threshold:.2f}; wrote {out}/{stem}_mask.png, "
        f"{stem}_overlay.jpg, {stem}_panel.png"
    )
    return 0


# ---------------------------------------------------------------- detect
def _cmd_detect(args: argparse.Namespace) -> int:
    from glaredet.batch import plan_jobs, run_jobs
    from glaredet.io import atomic_open

    out = Path(args.out)
    jobs = plan_jobs(args.inputs, out, args.overlay)
    outputs = [p for j in jobs if j.error is None for p in (j.mask_out, j.overlay_out) if p]
    if args.jsonl and args.jsonl != "-":
        outputs.append(Path(args.jsonl))
    _refuse_existing(outputs, args.force)
    detector = _detector(args)
    flags = ("p_min", "min_area", "max_surround", "grow_to")
    overrides = {k: getattr(args, k) for k in flags if getattr(args, k) is not None}
    try:
        detector.decision = replace(detector.decision, **overrides)
    except ValueError as exc:
        names = ", ".join("--" + f.replace("_", "-") for f in overrides)
        raise _Usage(f"{exc} (given by {names})") from exc
    progress = sys.stderr.isatty() and len(jobs) > 1
    if args.jsonl == "-":
        ok, failed = run_jobs(jobs, detector, sys.stdout, progress, args.workers)
    elif args.jsonl:
        with atomic_open(args.jsonl, "w") as fh:
            ok, failed = run_jobs(jobs, detector, fh, progress, args.workers)
    else:
        ok, failed = run_jobs(jobs, detector, None, progress, args.workers)
    print(f"{ok} image(s) done, {failed} failed; outputs in {out}/", file=sys.stderr)
    return 1 if failed else 0


# ---------------------------------------------------------------- video
def _cmd_video(args: argparse.Namespace) -> int:
    from glaredet.smoothing import HysteresisConfig
    from glaredet.video import run_video

    if not (args.out or args.jsonl or args.feature_mask):
        raise _Usage("give at least one of --out, --jsonl, --feature-mask")
    _refuse_existing([Path(p) for p in (args.out, args.jsonl) if p], args.force)
    if args.feature_mask and Path(args.feature_mask).is_dir() and not args.force:
        if any(Path(args.feature_mask).glob("frame_*.png")):
            raise _Usage(f"{args.feature_mask} holds feature masks; pass --force to replace them")
    smoothing = HysteresisConfig(
        args.on_fraction, args.off_fraction, args.min_on_frames, args.min_off_frames
    )
    detector = _detector(args)
    s = run_video(
        detector,
        args.input,
        out=args.out,
        jsonl=args.jsonl,
        feature_dir=args.feature_mask,
        margin=args.margin,
        smoothing=smoothing,
        max_frames=args.max_frames,
        progress=sys.stderr.isatty(),
    )
    print(f"{args.input}: {s.to_text()}; wrote {', '.join(s.outputs)}", file=sys.stderr)
    return 130 if s.interrupted else 0


# ---------------------------------------------------------------- export
def _cmd_export(args: argparse.Namespace) -> int:
    from glaredet.io import read_image
    from glaredet.onnxexport import export_onnx

    out = Path(args.onnx) if args.onnx else Path(args.model) / "model.onnx"
    _refuse_existing([out], args.force)
    images = [read_image(p) for p in args.check_image]
    rep = export_onnx(args.model, out, images=images)
    print(
        f"wrote {rep.path} ({rep.bytes / 1e6:.1f} MB); onnxruntime matches torch on "
        f"{rep.checks} inputs, max abs difference {rep.max_abs_diff:.1e}"
    )
    return 0


def _cmd_ensemble(args: argparse.Namespace) -> int:
    from glaredet.ensemble import build_ensemble
    from glaredet.modelio import CONFIG_NAME, WEIGHTS_NAME

    out = Path(args.out)
    _refuse_existing([out / CONFIG_NAME, out / WEIGHTS_NAME], args.force)
    path = build_ensemble(args.models, out)
    print(
        f"ensemble of {len(args.models)} models written to {path}/; set its checks with "
        f"glaredet set-decision {path} --from-cv results/cv_ensemble/<name>.json, then "
        f"glaredet export {path} --force"
    )
    return 0


def _cmd_set_decision(args: argparse.Namespace) -> int:
    from glaredet.errors import ResultsError
    from glaredet.modelio import read_model_files, set_decision
    from glaredet.selection import decision_from_cv

    try:
        doc = json.loads(Path(args.from_cv).read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise _Usage(
            f"{args.from_cv}: not JSON ({exc}); give an assembled results/<dir>/<combo>.json"
        ) from exc
    files = read_model_files(args.model)
    try:
        d = decision_from_cv(
            doc, files.decision, args.rule, args.floor, args.checks, args.from_cv, args.grow
        )
    except ResultsError as exc:
        raise _Usage(str(exc)) from exc
    if args.p_min is not None:
        if not 0.0 <= args.p_min <= 1.0:
            raise _Usage(f"--p-min must be in [0, 1], got {args.p_min}")
        d = replace(d, p_min=args.p_min)
    path = set_decision(args.model, d)
    print(
        f"{path}: decision {d.to_dict()}; now re-export the ONNX file: "
        f"glaredet export {args.model} --force"
    )
    return 0


# ---------------------------------------------------------------- train
def _cmd_train(args: argparse.Namespace) -> int:
    from glaredet.dataset import dataset_version
    from glaredet.training import SHIPPED_DEFAULT_RECIPE, held_out_ids, recipe, train

    name = args.recipe or SHIPPED_DEFAULT_RECIPE
    model, tcfg = recipe(name, args.representations)
    val_ids = held_out_ids(args.val_like) if args.val_like else None
    if args.epochs is not None:
        tcfg = replace(tcfg, epochs=args.epochs)
    if args.threads is not None:
        tcfg = replace(tcfg, threads=args.threads)
    if args.seed is not None:
        tcfg = replace(tcfg, seed=args.seed)
    if args.drop_red_masks:
        tcfg = replace(tcfg, drop_red_masks=True)
    if args.train_share is not None:
        tcfg = replace(tcfg, train_share=args.train_share)
    log = _logger(args.log)
    log(f"train recipe={name} model={model.to_dict()} train={tcfg.to_dict()}")
    res = train(
        args.data,
        model,
        tcfg,
        args.out,
        resume=args.resume,
        progress=True,
        log=log,
        extra={"recipe_name": name, "dataset_version": dataset_version(args.data)},
        val_ids=val_ids,
        teacher_dirs=args.teacher,
    )
    judged = (
        f"best epoch {res.best_epoch}, validation F1 {res.best_val_f1:.4f}"
        if math.isfinite(res.best_val_f1)
        else f"no validation images: the last epoch, {res.best_epoch}"
    )
    print(f"model written to {res.out_dir}/ ({judged}, p_min {res.decision.p_min})")
    return 0


# ---------------------------------------------------------------- experiments
def _cmd_cv(args: argparse.Namespace) -> int:
    from glaredet.experiments import run_cv

    log = _logger(args.log, echo=True)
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
    )
    _print_cv(doc, args.representations)
    return 0


def _print_cv(doc: dict[str, Any] | None, combo: object) -> None:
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
    from glaredet.experiments import ALL_COMBOS, check_same_recipe, combo_name, recipe_doc, run_cv
    from glaredet.training import prepare, recipe

    log = _logger(args.log, echo=True)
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
        )
        _print_cv(doc, combo_name(c))
    return 0


def _cmd_cv_ensemble(args: argparse.Namespace) -> int:
    from glaredet.experiments import run_ensemble_cv

    members = []
    for m in args.members:
        recipe_name, sep, reps = m.partition(":")
        if not sep or not recipe_name or not reps:
            raise _Usage(f"member {m!r}: expected RECIPE:REPRESENTATIONS, e.g. default:rgb,hsv")
        members.append((recipe_name, reps))
    doc = run_ensemble_cv(
        args.data,
        members,
        args.folds_file,
        args.out,
        args.work,
        name=args.name,
        log=_logger(args.log, echo=True),
    )
    _print_cv(doc, doc["combo"])
    return 0


def _cmd_baseline(args: argparse.Namespace) -> int:
    from glaredet.experiments import BASELINES, run_baseline

    for name in args.names.split(",") if args.names else list(BASELINES):
        doc = run_baseline(args.data, name, args.folds_file, args.out)
        _print_cv(doc, name)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from glaredet.compare import compare, markdown, seed_markdown, seed_spread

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
    from glaredet.report import REPORTED_RESULTS, SHIPPED_CV_FILES, write_report

    sized: dict[str, str] = {}
    if args.by_size is None:  # the default: the shipped models' CV files that are here
        sized = {k: v for k, v in SHIPPED_CV_FILES.items() if Path(v).is_file()}
    for spec in args.by_size or []:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            raise _Usage(f"--by-size takes NAME=FILE (e.g. fast=results/cv/x.json), got {spec!r}")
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


def _logger(path: str | None, echo: bool = False) -> Callable[[str], None]:
    import time

    def log(msg: str) -> None:
        if path:
            with open(path, "a", encoding="utf-8") as fh:
                fh.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {msg}\n")
        if echo and not msg.startswith("{"):
            print(msg, file=sys.stderr)

    return log


def _model_args(sp: argparse.ArgumentParser) -> None:
    sp.add_argument(
        "--model",
        default=None,
        help="shipped model name (default, fast), model directory or .onnx file",
    )
    sp.add_argument(
        "--backend",
        default="auto",
        choices=["auto", "torch", "onnxruntime"],
        help="inference backend (auto: onnxruntime when installed)",
    )
    sp.add_argument("--threads", type=int, default=None, help="CPU threads for inference")
    sp.add_argument(
        "--white-level",
        type=int,
        default=None,
        help="the level the camera clips at, if below 255 (235 for limited-range video)",
    )


def build_parser() -> argparse.ArgumentParser:
    from glaredet import __version__

    p = argparse.ArgumentParser(prog="glaredet", description="Find glare in camera images.")
    p.add_argument("--version", action="version", version=f"glaredet {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="inspect the released dataset")
    dsub = data.add_subparsers(dest="data_command", required=True)
    chk = dsub.add_parser("check", help="report pairs, problems, sizes, glare fractions")
    chk.add_argument("dir", help="dataset folder (the clone of maesfahani/glaredetection)")
    chk.add_argument("--json", action="store_true", help="print the report as JSON")
    chk.set_defaults(func=_cmd_data_check)
    fo = dsub.add_parser("folds", help="write k seeded folds over the usable pairs")
    fo.add_argument("dir")
    fo.add_argument("--k", type=int, default=8)
    fo.add_argument("--seed", type=int, default=0)
    fo.add_argument("--dataset-name", default="maesfahani/glaredetection@27d26f9")
    fo.add_argument("--out", default="results/folds.json")
    fo.set_defaults(func=_cmd_data_folds)

    rep = sub.add_parser("represent", help="write the four representations and a panel")
    rep.add_argument("image")
    rep.add_argument("--out", required=True, help="output folder")
    rep.add_argument("--window", type=int, default=17, help="contrast window (odd)")
    rep.add_argument("--stride", type=int, default=1, help="contrast stride (1 = exact)")
    rep.add_argument("--force", action="store_true", help="replace existing outputs")
    rep.set_defaults(func=_cmd_represent)

    demo = sub.add_parser("demo", help="detect glare in the built-in example scene (or --image)")
    demo.add_argument("--image", default=None)
    _model_args(demo)
    demo.add_argument("--out", default="demo_out")
    demo.set_defaults(func=_cmd_demo)

    det = sub.add_parser("detect", help="detect glare in images, folders or globs")
    det.add_argument("inputs", nargs="+", help="image files, folders (recursive) or globs")
    det.add_argument("--out", required=True, help="output folder for <stem>_mask.png")
    det.add_argument("--overlay", action="store_true", help="also write <stem>_overlay.jpg")
    det.add_argument("--jsonl", default=None, help="one JSON object per input (- for stdout)")
    _model_args(det)
    det.add_argument(
        "--workers", type=int, default=2, help="threads decoding and writing images (0: none)"
    )
    det.add_argument("--p-min", type=float, default=None, help="override the probability floor")
    det.add_argument(
        "--min-area",
        type=float,
        default=None,
        help="override the minimum glare fraction for has_glare",
    )
    det.add_argument(
        "--max-surround",
        type=int,
        default=None,
        help="override the surround check: a region is glare only if its surround's median "
        "min(R,G,B) is below this (256: no check)",
    )
    det.add_argument(
        "--grow-to",
        type=float,
        default=None,
        help="grow the found regions into the connected pixels whose probability reaches "
        "this level (e.g. 0.3: masks that miss less glare; 1: no growth)",
    )
    det.add_argument("--force", action="store_true", help="replace existing outputs")
    det.set_defaults(func=_cmd_detect)

    vid = sub.add_parser("video", help="glare status of a video file or camera, frame by frame")
    vid.add_argument("input", help="video file, or a camera index (0, 1, ...)")
    vid.add_argument("--out", default=None, help="annotated video (.mp4, .avi, .mov, .mkv)")
    vid.add_argument("--jsonl", default=None, help="one JSON status line per frame")
    vid.add_argument("--feature-mask", default=None, help="folder for per-frame feature masks")
    vid.add_argument("--margin", type=int, default=8, help="feature-mask margin around glare (px)")
    vid.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    vid.add_argument("--on-fraction", type=float, default=None, help="default: model's min_area")
    vid.add_argument("--off-fraction", type=float, default=None, help="default: on-fraction/2")
    vid.add_argument("--min-on-frames", type=int, default=3)
    vid.add_argument("--min-off-frames", type=int, default=5)
    _model_args(vid)
    vid.add_argument("--force", action="store_true", help="replace existing outputs")
    vid.set_defaults(func=_cmd_video)

    ex = sub.add_parser("export", help="export a model to ONNX, checked against torch")
    ex.add_argument("model", help="model directory (config.json + model.safetensors)")
    ex.add_argument("--onnx", default=None, help="output file (default: MODEL/model.onnx)")
    ex.add_argument(
        "--check-image",
        action="append",
        default=[],
        help="also compare torch and onnxruntime on this image (repeatable)",
    )
    ex.add_argument("--force", action="store_true", help="replace an existing file")
    ex.set_defaults(func=_cmd_export)

    sd = sub.add_parser(
        "set-decision", help="give a model the decision checks chosen by cross-validation"
    )
    sd.add_argument("model", help="model directory")
    sd.add_argument("--from-cv", required=True, help="an assembled results/<dir>/<combo>.json")
    sd.add_argument(
        "--rule",
        choices=("default", "budget"),
        default="default",
        help="the checks the CV chose for the best F1 minus false alarms (default) or for the "
        "best F1 within 5%% false alarms (budget)",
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
    sd.set_defaults(func=_cmd_set_decision)

    en = sub.add_parser("ensemble", help="join trained models into one, probabilities averaged")
    en.add_argument(
        "models", nargs="+", help="model directories (same input_size, window and depth)"
    )
    en.add_argument("--out", required=True, help="model directory to write")
    en.add_argument("--force", action="store_true", help="replace an existing model")
    en.set_defaults(func=_cmd_ensemble)

    tr = sub.add_parser("train", help="train a model on the dataset")
    tr.add_argument("--data", required=True, help="dataset folder")
    tr.add_argument(
        "--representations",
        default=None,
        help="comma-separated subset of rgb,hsv,contrast,photometric (default: the recipe's)",
    )
    tr.add_argument(
        "--recipe",
        default=None,
        help="a named recipe of glaredet.training.RECIPES (an unknown name lists them; "
        "default: the shipped default model's, training.SHIPPED_DEFAULT_RECIPE)",
    )
    tr.add_argument("--out", required=True, help="model directory to write")
    tr.add_argument("--epochs", type=int, default=None)
    tr.add_argument("--seed", type=int, default=None)
    tr.add_argument("--threads", type=int, default=None)
    tr.add_argument("--resume", action="store_true", help="continue an interrupted run")
    tr.add_argument(
        "--drop-red-masks",
        action="store_true",
        help="leave out the images whose mask is drawn red (the release's core-only "
        "convention; glaredet.dataset.mask_style) from training and validation",
    )
    tr.add_argument(
        "--train-share",
        type=float,
        default=None,
        help="train (and validate) on this seeded share of the images, in (0, 1]: a point "
        "of a learning curve (TrainConfig.train_share; default: the recipe's, 1)",
    )
    tr.add_argument(
        "--val-like",
        default=None,
        metavar="MODEL_DIR",
        help="hold out the same validation images as this trained model (an ensemble of "
        "the two keeps a common held-out set)",
    )
    tr.add_argument(
        "--teacher",
        action="append",
        default=None,
        metavar="MODEL_DIR",
        help="a trained model whose maps the recipe distils (repeat, one per recipe of the "
        "recipe's teachers; trained on the same images, e.g. by glaredet train --recipe NAME)",
    )
    tr.add_argument("--log", default=None, help="append progress lines to this file")
    tr.set_defaults(func=_cmd_train)

    def _cv_common(sp: argparse.ArgumentParser, out: str) -> None:
        sp.add_argument("--data", required=True, help="dataset folder")
        sp.add_argument("--recipe", default="ablation")
        sp.add_argument("--folds-file", default="results/folds.json")
        sp.add_argument("--out", default=out, help="results folder")
        sp.add_argument("--work", default="runs/cv", help="checkpoints of folds in progress")
        sp.add_argument("--log", default=None, help="append progress lines to this file")
        sp.add_argument("--threads", type=int, default=None, help="torch CPU threads")

    cv = sub.add_parser("cv", help="8-fold cross-validation of one combination")
    _cv_common(cv, "results/cv")
    cv.add_argument("--representations", default="rgb,photometric")
    cv.add_argument("--folds", default=None, help="only these folds, e.g. 0,1 (default all)")
    cv.set_defaults(func=_cmd_cv)

    ab = sub.add_parser("ablation", help="cross-validate all 15 combinations (resumable)")
    _cv_common(ab, "results/cv")
    ab.add_argument("--only", default=None, help="only these combos, ';'-separated")
    ab.set_defaults(func=_cmd_ablation)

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
    ce.add_argument("--work", default="runs/cv", help="where `glaredet cv` left the fold models")
    ce.add_argument("--name", default=None, help="result name (default: from the members)")
    ce.add_argument("--log", default=None, help="append progress lines to this file")
    ce.set_defaults(func=_cmd_cv_ensemble)

    bl = sub.add_parser("baseline", help="learning-free baselines under the CV protocol")
    bl.add_argument("--data", required=True)
    bl.add_argument("--names", default=None, help="baseline-photometric-otsu,baseline-v240")
    bl.add_argument("--folds-file", default="results/folds.json")
    bl.add_argument("--out", default="results/cv")
    bl.set_defaults(func=_cmd_baseline)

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
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (also used as the console script)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except _Usage as exc:
        _err(str(exc))
        return 2
    except (GlareDetError, ValueError) as exc:
        _err(str(exc))
        return 1
    except OSError as exc:
        _err(f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "))
        return 1
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except Exception as exc:  # a bug: still one line, with what to report
        _err(f"unexpected {type(exc).__name__}: {exc} (please report this with the command)")
        return 1


if __name__ == "__main__":
    sys.exit(main())
