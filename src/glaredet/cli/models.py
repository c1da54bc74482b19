"""Subcommands that make model files: ``train``, ``ensemble``, ``export``, ``fit-checks``."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from glaredet.cli.common import Subparsers, Usage, logger, model_location, refuse_existing

__all__ = ["add_ensemble", "add_export", "add_fit_checks", "add_train"]


def _cmd_export(args: argparse.Namespace) -> int:
    from glaredet.io import read_image
    from glaredet.onnxexport import export_onnx

    out = Path(args.onnx) if args.onnx else Path(args.model) / "model.onnx"
    refuse_existing([out], args.force)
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
    refuse_existing([out / CONFIG_NAME, out / WEIGHTS_NAME], args.force)
    path = build_ensemble(args.models, out)
    print(
        f"ensemble of {len(args.models)} models written to {path}/; set its checks with "
        f"python -m lab set-decision {path} --from-cv results/cv_ensemble/<name>.json, then "
        f"glaredet export {path} --force"
    )
    return 0


def _recipe_of(model_dir: Path) -> tuple[Any, Any]:
    """``(ModelConfig, TrainConfig)`` a trained model was made with (its config.json)."""
    from glaredet.modelio import read_model_files
    from glaredet.training import TrainConfig

    files = read_model_files(model_dir)
    recorded = files.training.get("recipe")
    if not isinstance(recorded, dict):
        raise Usage(f"{model_dir}: its config.json records no recipe; give --recipe")
    return files.model, TrainConfig.from_dict(recorded)


def _cmd_train(args: argparse.Namespace) -> int:
    from glaredet.dataset import dataset_version
    from glaredet.sources.manifest import is_manifest
    from glaredet.training import SHIPPED_DEFAULT_RECIPE, held_out_ids, recipe, train

    init = model_location(args.init) if args.init else None
    if init is not None and not args.recipe:
        name, (model, tcfg) = f"fine-tune of {args.init}", _recipe_of(init)
    else:
        name = args.recipe or SHIPPED_DEFAULT_RECIPE
        model, tcfg = recipe(name, args.representations)
    val_ids = held_out_ids(args.val_like) if args.val_like else None
    if args.epochs is not None:
        tcfg = replace(tcfg, epochs=args.epochs)
    if args.threads is not None:
        tcfg = replace(tcfg, threads=args.threads)
    if args.seed is not None:
        tcfg = replace(tcfg, seed=args.seed)
    if args.blend is not None:
        if init is None:
            raise Usage("--blend mixes the fine-tuned weights with the init's: it needs --init")
        try:
            tcfg = replace(tcfg, blend=args.blend)
        except ValueError as e:
            raise Usage(f"--blend: {e}") from None
    if args.drop_red_masks:
        tcfg = replace(tcfg, drop_red_masks=True)
    if args.train_share is not None:
        tcfg = replace(tcfg, train_share=args.train_share)
    log = logger(args.log)
    log(f"train recipe={name} model={model.to_dict()} train={tcfg.to_dict()}")
    leave_out = [n for n in (args.leave_out or "").split(",") if n]
    extra = {"recipe_name": name}
    if not is_manifest(args.data):
        extra["dataset_version"] = dataset_version(args.data)
    res = train(
        args.data,
        model,
        tcfg,
        args.out,
        resume=args.resume,
        progress=True,
        log=log,
        extra=extra,
        val_ids=val_ids,
        teacher_dirs=[model_location(t) for t in args.teacher] if args.teacher else None,
        leave_out=leave_out,
        init=init,
    )
    judged = (
        f"best epoch {res.best_epoch}, validation F1 {res.best_val_f1:.4f}"
        if math.isfinite(res.best_val_f1)
        else f"no validation images: the last epoch, {res.best_epoch}"
    )
    print(f"model written to {res.out_dir}/ ({judged}, p_min {res.decision.p_min})")
    return 0


def add_export(sub: Subparsers) -> None:
    """``glaredet export MODEL``: the ONNX file of a model, checked against torch."""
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


def add_ensemble(sub: Subparsers) -> None:
    """``glaredet ensemble MODELS --out DIR``: one model averaging several."""
    en = sub.add_parser("ensemble", help="join trained models into one, probabilities averaged")
    en.add_argument(
        "models", nargs="+", help="model directories (same input_size, window and depth)"
    )
    en.add_argument("--out", required=True, help="model directory to write")
    en.add_argument("--force", action="store_true", help="replace an existing model")
    en.set_defaults(func=_cmd_ensemble)


def add_train(sub: Subparsers) -> None:
    """``glaredet train --data DIR --out DIR``: train or fine-tune one model."""
    tr = sub.add_parser("train", help="train a model on the dataset")
    tr.add_argument(
        "--data",
        required=True,
        help="a dataset folder (the release's layout) or a manifest (.toml) of sources: "
        "masks, YOLO boxes and glare-free frames train together (glaredet.training.frames)",
    )
    tr.add_argument(
        "--leave-out",
        default=None,
        metavar="NAMES",
        help="with a manifest: leave these sources out of training (comma-separated)",
    )
    tr.add_argument(
        "--representations",
        default=None,
        help="comma-separated subset of rgb,hsv,contrast,photometric (default: the recipe's)",
    )
    tr.add_argument(
        "--recipe",
        default=None,
        help="a shipped recipe (default, fast, paper, tiny) or the path of a recipe JSON "
        "file (glaredet.training.recipes; default: the shipped default model's)",
    )
    tr.add_argument("--out", required=True, help="model directory to write")
    tr.add_argument(
        "--init",
        default=None,
        metavar="MODEL",
        help="fine-tune: start from this model's weights (a shipped name such as default, "
        "or a model directory) with its recipe unless --recipe is given",
    )
    tr.add_argument("--epochs", type=int, default=None)
    tr.add_argument("--seed", type=int, default=None)
    tr.add_argument(
        "--blend",
        type=float,
        default=None,
        metavar="SHARE",
        help="with --init: save SHARE of the fine-tuned weights blended with the rest of "
        "the init's (0.5 kept the default's masks of the release, docs/RESULTS.md)",
    )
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
        metavar="MODEL",
        help="a trained model whose maps the recipe distils: a shipped name (default) or a "
        "model folder, of any input size (repeat, one per recipe of the recipe's teachers; "
        "trained on the same images, e.g. by glaredet train --recipe NAME)",
    )
    tr.add_argument("--log", default=None, help="append progress lines to this file")
    tr.set_defaults(func=_cmd_train)


def _cmd_fit_checks(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from glaredet.cli.common import detector_from_args
    from glaredet.fitchecks import fit_checks, training_reports, write_fitted

    out = Path(args.out)
    refuse_existing([out], args.force)
    location = model_location(args.model or "default")
    if not location.is_dir():
        what = "a file" if location.exists() else "not found"
        raise Usage(f"--model {location}: {what}; give a model directory or a shipped name")
    names = args.sources.split(",") if args.sources else None
    reports = training_reports(args.manifest, names)
    det = detector_from_args(args)
    bar = lambda frames, n: tqdm(frames, total=n, desc="frames", unit="frame")  # noqa: E731
    res = fit_checks(det, reports, progress=bar)
    for bad, why in res.skipped:
        print(f"skipped {bad}: {why}")
    print(res.markdown())
    path, current = write_fitted(location, res, out)
    print(f"fitted checks: {res.describe()}; model written to {path}/")
    if not current:
        print(
            f"note: {path}/model.onnx still embeds the old decision (the export extra is not "
            f"installed); the folder loads as fitted; run glaredet export {path} --force"
        )
    return 0


def add_fit_checks(sub: Subparsers) -> None:
    """``glaredet fit-checks MANIFEST --model M --out DIR``: the frame checks fitted to a
    camera's own labelled frames, no training."""
    from glaredet.cli.common import add_model_args

    fc = sub.add_parser(
        "fit-checks",
        help="fit a model's frame checks (white clipping, surround, minimum area) to your "
        "camera's labelled frames, without training",
    )
    fc.add_argument(
        "manifest",
        help="a manifest (.toml) of your camera's sources: frames with glare (boxes or "
        "masks) and frames without; its training sources (role train or both) are used",
    )
    add_model_args(fc)
    fc.add_argument("--sources", default=None, help="only these sources (comma-separated)")
    fc.add_argument("--out", required=True, help="model directory to write (a copy)")
    fc.add_argument("--force", action="store_true", help="replace an existing directory")
    fc.set_defaults(func=_cmd_fit_checks)
