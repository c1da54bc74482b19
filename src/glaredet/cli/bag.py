"""The ``bag`` subcommand: robot logs (ROS 1 / ROS 2 bags, MCAP) in, glare topics out."""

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
from glaredet.cli.video import MAX_MARGIN

__all__ = ["add_bag"]


def _list_topics(path: str) -> int:
    from glaredet.rosbag import image_topics

    topics = image_topics(path)
    if not topics:
        print(f"{path}: no image topic (sensor_msgs/Image or CompressedImage)", file=sys.stderr)
        return 1
    for topic, (msgtype, count) in topics.items():
        print(f"{topic}\t{msgtype}\t{count} message(s)")
    return 0


def _cmd_bag(args: argparse.Namespace) -> int:
    from contextlib import ExitStack

    from glaredet.io import output_lock
    from glaredet.smoothing import HysteresisConfig
    from glaredet.stopping import graceful, requested, run_status

    if not args.topic:
        if args.out:
            raise Usage(
                "give the image topic(s) to read with --topic (run without --out to list them)"
            )
        return _list_topics(args.input)
    if not args.out:
        raise Usage("give the output log with --out (.mcap, .bag, or a folder for a ROS 2 bag)")
    if args.feature_margin is not None and not 0 <= args.feature_margin <= MAX_MARGIN:
        raise Usage(f"--feature-margin must be in 0..{MAX_MARGIN} px, got {args.feature_margin}")
    out = Path(args.out)
    if out.resolve() == Path(args.input).resolve():
        raise Usage(f"--out is the input ({out}); give the output its own path")
    refuse_existing([out], args.force)
    from glaredet.rosbag import run_bag

    smoothing = HysteresisConfig(
        args.on_fraction, args.off_fraction, args.min_on_frames, args.min_off_frames
    )
    detector = detector_from_args(args)
    with ExitStack() as stack:
        stack.enter_context(output_lock(out))
        refuse_existing([out], args.force)  # again, now that no other run can start it
        stack.enter_context(graceful())
        s = run_bag(
            detector,
            args.input,
            out,
            list(dict.fromkeys(args.topic)),
            smoothing=smoothing,
            feature_margin=args.feature_margin,
            copy_input=args.copy_input,
            progress=sys.stderr.isatty(),
        )
        stopped = requested()
    for p in s.problems[: args.max_problems]:
        print(f"{args.input}: skipped {p.to_text()}", file=sys.stderr)
    if len(s.problems) > args.max_problems:
        print(
            f"{args.input}: ... {len(s.problems) - args.max_problems} more skipped", file=sys.stderr
        )
    print(s.to_text(), file=sys.stderr)
    print(
        f"wrote {out} ({s.written} message(s))" if s.written else "wrote nothing", file=sys.stderr
    )
    return run_status(stopped, s.interrupted, otherwise=0 if s.written else 1)


def add_bag(sub: Subparsers) -> None:
    """``glaredet bag INPUT --topic T --out OUT``: glare topics for a robot log."""
    p = sub.add_parser(
        "bag",
        help="glare status and masks for the camera topics of a ROS 1/2 bag or MCAP file",
        description="Reads a ROS 1 bag, a ROS 2 bag folder (sqlite3 or MCAP) or an .mcap/.db3 "
        "file; writes, per camera message and with its stamp, TOPIC/glare/status (JSON "
        "std_msgs/String), TOPIC/glare/mask (mono8) and, with --feature-margin, "
        "TOPIC/glare/features. Without --topic, lists the image topics.",
    )
    p.add_argument("input", help="a .bag, a ROS 2 bag folder, or an .mcap/.db3 file")
    p.add_argument("--topic", action="append", default=[], help="an image topic (repeatable)")
    p.add_argument("--out", default=None, help="output log: .mcap, .bag, or a folder (ROS 2 bag)")
    p.add_argument("--copy-input", action="store_true", help="copy the input topics into --out")
    p.add_argument(
        "--feature-margin",
        type=int,
        default=None,
        help="also write TOPIC/glare/features with this margin around glare (px)",
    )
    p.add_argument("--on-fraction", type=float, default=None, help="default: model's min_area")
    p.add_argument("--off-fraction", type=float, default=None, help="default: on-fraction/2")
    p.add_argument("--min-on-frames", type=int, default=3)
    p.add_argument("--min-off-frames", type=int, default=5)
    p.add_argument("--max-problems", type=int, default=20, help="unreadable messages to list")
    add_model_args(p)
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.set_defaults(func=_cmd_bag)
