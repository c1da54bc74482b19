"""Subcommands on still images: ``data check``, ``represent``, ``demo``, ``detect``."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from glaredet.cli.common import (
    Subparsers,
    Usage,
    add_model_args,
    detector_from_args,
    err,
    refuse_existing,
)

__all__ = ["add_data", "add_demo", "add_detect", "add_represent"]


def _cmd_data_check(args: argparse.Namespace) -> int:
    from glaredet.dataset import check_dataset
    from glaredet.sources.manifest import is_manifest

    if is_manifest(args.dir):
        return _check_manifest(args)
    report = check_dataset(args.dir, progress=not args.json and sys.stderr.isatty())
    if args.json:
        print(json.dumps(report.to_json(), indent=1))
    else:
        print(report.to_text())
    if not report.usable:
        err(f"{args.dir}: no usable image/mask pair; see the problems above")
        return 1
    return 0


def _check_manifest(args: argparse.Namespace) -> int:
    from glaredet.sources import check_manifest

    reports = check_manifest(args.dir)
    if args.json:
        print(json.dumps([r.to_json() for r in reports], indent=1))
    else:
        print("\n".join(r.to_text() for r in reports))
    unusable = [r.name for r in reports if not r.usable]
    if unusable:
        err(f"{args.dir}: source(s) with no usable frame: {', '.join(unusable)}")
        return 1
    return 0


def _cmd_represent(args: argparse.Namespace) -> int:
    from glaredet.io import read_image, write_image
    from glaredet.visualize import representation_images, representation_panel

    image = read_image(args.image)
    out = Path(args.out)
    stem = Path(args.image).stem
    names = ["rgb", "hsv", "contrast", "photometric", "panel"]
    targets = {n: out / f"{stem}_{n}.png" for n in names}
    refuse_existing(list(targets.values()), args.force)
    ims = representation_images(image, window=args.window, stride=args.stride)
    ims["panel"] = representation_panel(image, window=args.window)
    for n in names:
        write_image(targets[n], ims[n])
    print(f"wrote {len(names)} images to {out}/ ({stem}_panel.png shows all four side by side)")
    return 0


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
    detector = detector_from_args(args)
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


def _cmd_detect(args: argparse.Namespace) -> int:
    from functools import partial

    from glaredet.batch import check_outputs, plan_jobs, run_jobs
    from glaredet.io import atomic_open, output_lock
    from glaredet.stopping import exit_code, graceful, requested

    if args.max_pixels is not None and args.max_pixels < 1:
        raise Usage(f"--max-pixels must be >= 1, got {args.max_pixels}")
    out = Path(args.out)
    jobs = plan_jobs(args.inputs, out, args.overlay)
    jsonl = [Path(args.jsonl)] if args.jsonl and args.jsonl != "-" else []
    check_outputs(jobs, jsonl)
    outputs = [p for j in jobs if j.error is None for p in (j.mask_out, j.overlay_out) if p]
    refuse_existing(outputs + jsonl, args.force)
    detector = detector_from_args(args)
    flags = ("p_min", "min_area", "max_surround", "grow_to")
    overrides = {k: getattr(args, k) for k in flags if getattr(args, k) is not None}
    try:
        detector.decision = replace(detector.decision, **overrides)
    except ValueError as exc:
        names = ", ".join("--" + f.replace("_", "-") for f in overrides)
        raise Usage(f"{exc} (given by {names})") from exc
    progress = sys.stderr.isatty() and len(jobs) > 1
    run = partial(run_jobs, progress=progress, workers=args.workers, max_pixels=args.max_pixels)
    with output_lock(out), graceful():
        refuse_existing(outputs + jsonl, args.force)  # again, now that no other run can write
        if args.jsonl == "-":
            ok, failed = run(jobs, detector, sys.stdout)
        elif args.jsonl:
            with atomic_open(args.jsonl, "w") as fh:
                ok, failed = run(jobs, detector, fh)
        else:
            ok, failed = run(jobs, detector, None)
        stopped = requested()
    print(f"{ok} image(s) done, {failed} failed; outputs in {out}/", file=sys.stderr)
    if stopped is not None:
        left = len(jobs) - ok - failed
        print(f"stopped by signal {stopped}; {left} input(s) not started", file=sys.stderr)
        return exit_code(stopped)
    return 1 if failed else 0


def add_data(sub: Subparsers) -> None:
    """``glaredet data check DIR|MANIFEST.toml``: what a dataset holds, and its problems."""
    data = sub.add_parser("data", help="inspect a dataset or a manifest of sources")
    dsub = data.add_subparsers(dest="data_command", required=True)
    chk = dsub.add_parser("check", help="report pairs, problems, sizes, glare fractions")
    chk.add_argument(
        "dir",
        help="the release's folder (maesfahani/glaredetection), or a manifest (.toml) "
        "listing sources of every kind (glaredet.sources.manifest)",
    )
    chk.add_argument("--json", action="store_true", help="print the report as JSON")
    chk.set_defaults(func=_cmd_data_check)


def add_represent(sub: Subparsers) -> None:
    """``glaredet represent IMAGE``: the four representations and a panel."""
    rep = sub.add_parser("represent", help="write the four representations and a panel")
    rep.add_argument("image")
    rep.add_argument("--out", required=True, help="output folder")
    rep.add_argument("--window", type=int, default=17, help="contrast window (odd)")
    rep.add_argument("--stride", type=int, default=1, help="contrast stride (1 = exact)")
    rep.add_argument("--force", action="store_true", help="replace existing outputs")
    rep.set_defaults(func=_cmd_represent)


def add_demo(sub: Subparsers) -> None:
    """``glaredet demo``: the built-in example scene (or ``--image``), every output."""
    demo = sub.add_parser("demo", help="detect glare in the built-in example scene (or --image)")
    demo.add_argument("--image", default=None)
    add_model_args(demo)
    demo.add_argument("--out", default="demo_out")
    demo.set_defaults(func=_cmd_demo)


def add_detect(sub: Subparsers) -> None:
    """``glaredet detect INPUTS --out DIR``: masks (and overlays) of many images."""
    det = sub.add_parser("detect", help="detect glare in images, folders or globs")
    det.add_argument("inputs", nargs="+", help="image files, folders (recursive) or globs")
    det.add_argument("--out", required=True, help="output folder for <stem>_mask.png")
    det.add_argument("--overlay", action="store_true", help="also write <stem>_overlay.jpg")
    det.add_argument("--jsonl", default=None, help="one JSON object per input (- for stdout)")
    add_model_args(det)
    det.add_argument(
        "--workers", type=int, default=2, help="threads decoding and writing images (0: none)"
    )
    det.add_argument(
        "--max-pixels",
        type=int,
        default=None,
        help="refuse an image over this many pixels, from its header, before decoding it "
        "(default 100,000,000: glaredet.io.MAX_PIXELS)",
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
