"""The ``video`` subcommand: a video file or camera, frame by frame."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from glaredet.cli.common import (
    Subparsers,
    Usage,
    add_model_args,
    detector_from_args,
    refuse_existing,
)

__all__ = ["MAX_MARGIN", "add_video"]

# the widest feature-mask margin (px): a wider one would cover any frame many times over
MAX_MARGIN = 1000


def _refuse_shared_paths(args: argparse.Namespace) -> None:
    """Refuse outputs that are one path, or the input, before any frame is read."""
    named = [("--out", args.out), ("--jsonl", args.jsonl), ("--feature-mask", args.feature_mask)]
    given = [(flag, Path(p).resolve()) for flag, p in named if p]
    source = Path(args.input)
    if source.exists():
        given.append(("the input", source.resolve()))
    for i, (flag, path) in enumerate(given):
        for other, q in given[:i]:
            if path == q:
                raise Usage(f"{flag} and {other} are one path ({path}); give each its own")


def _cmd_video(args: argparse.Namespace) -> int:
    from contextlib import ExitStack

    from glaredet.io import output_lock
    from glaredet.smoothing import HysteresisConfig
    from glaredet.stopping import graceful, requested, run_status
    from glaredet.video import run_video

    if not (args.out or args.jsonl or args.feature_mask):
        raise Usage("give at least one of --out, --jsonl, --feature-mask")
    if args.max_frames is not None and args.max_frames < 1:
        raise Usage(f"--max-frames must be >= 1, got {args.max_frames}")
    if not 0 <= args.margin <= MAX_MARGIN:
        raise Usage(f"--margin must be in 0..{MAX_MARGIN} px, got {args.margin}")
    _refuse_shared_paths(args)
    refuse_existing([Path(p) for p in (args.out, args.jsonl) if p], args.force)
    if args.feature_mask and Path(args.feature_mask).is_dir() and not args.force:
        if any(Path(args.feature_mask).glob("frame_*.png")):
            raise Usage(f"{args.feature_mask} holds feature masks; pass --force to replace them")
    smoothing = HysteresisConfig(
        args.on_fraction, args.off_fraction, args.min_on_frames, args.min_off_frames
    )
    detector = detector_from_args(args)
    outputs = [Path(p) for p in (args.out, args.jsonl, args.feature_mask) if p]
    with ExitStack() as stack:
        for p in outputs:
            stack.enter_context(output_lock(p))
        refuse_existing([Path(p) for p in (args.out, args.jsonl) if p], args.force)  # again
        stack.enter_context(graceful())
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
        stopped = requested()
    print(f"{args.input}: {s.to_text()}; wrote {', '.join(s.outputs)}", file=sys.stderr)
    return run_status(stopped, s.interrupted)


def add_video(sub: Subparsers) -> None:
    """``glaredet video INPUT``: status, annotated video and feature masks per frame."""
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
    add_model_args(vid)
    vid.add_argument("--force", action="store_true", help="replace existing outputs")
    vid.set_defaults(func=_cmd_video)
