"""The ``fleet`` and ``fleet-summary`` subcommands: glare over many files on Ray Data."""

from __future__ import annotations

import argparse
import json
import sys

from glaredet.cli.common import Subparsers, Usage, model_location

__all__ = ["add_fleet", "add_fleet_summary"]


def _cmd_fleet(args: argparse.Namespace) -> int:
    from glaredet.fleet import detect_dataset
    from glaredet.stopping import graceful, requested, run_status

    for flag in ("stride", "actors", "threads", "cpus", "batch_size"):
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise Usage(f"--{flag.replace('_', '-')} must be >= 1, got {value}")
    if not model_location(args.model).exists():
        raise Usage(f"--model {args.model}: no such model folder or file")
    with graceful():
        s = detect_dataset(
            args.inputs,
            args.out,
            model=args.model,
            backend=args.backend,
            stride=args.stride,
            masks=args.masks,
            address=args.address,
            actors=args.actors,
            threads=args.threads,
            cpus=args.cpus,
            batch_size=args.batch_size,
            max_pixels=args.max_pixels,
            progress=sys.stderr.isatty(),
        )
        stopped = requested()
    print(f"{args.out}: {s.to_text()}", file=sys.stderr)
    return run_status(stopped, s.interrupted)


def _cmd_summary(args: argparse.Namespace) -> int:
    from glaredet.fleet.summary import plot_glare, read_table, summarize

    table = read_table(args.table)
    rows = summarize(table)
    if args.json:
        print(json.dumps([r.to_dict() for r in rows], allow_nan=False, indent=1))
    else:
        for r in rows:
            print(r.to_text())
    if args.plot:
        n = plot_glare(table, args.plot)
        print(f"wrote {args.plot} ({n} video(s) or topic(s))" if n else
              "no video or log in the table: no plot written", file=sys.stderr)  # fmt: skip
    return 0


def add_fleet(sub: Subparsers) -> None:
    """``glaredet fleet INPUT... --out OUT.parquet``."""
    p = sub.add_parser(
        "fleet",
        help="glare in every frame of many images, videos and robot logs, on Ray Data",
        description="Writes a folder of Parquet parts, one row per frame (path, frame, "
        "has_glare, score, glare_fraction, regions, model, error ...); a rerun skips the "
        "inputs already done. Needs the fleet extra (pip install 'glaredet[fleet]').",
    )
    p.add_argument("inputs", nargs="+", help="files, folders, globs, or .csv/.parquet listings")
    p.add_argument("--out", required=True, help="output folder of Parquet parts (OUT.parquet)")
    p.add_argument("--model", default="default", help="default, fast, a model folder or .onnx")
    p.add_argument("--backend", default="auto", choices=["auto", "onnxruntime", "torch"])
    p.add_argument("--stride", type=int, default=1, help="every N-th frame of videos and logs")
    p.add_argument("--masks", default=None, help="folder for each frame's mask PNG")
    p.add_argument("--address", default=None, help="a Ray cluster ('auto'); default: this machine")
    p.add_argument(
        "--actors", type=int, default=None, help="detecting actors (default: one a core)"
    )
    p.add_argument(
        "--threads", type=int, default=None, help="threads an actor (default: cores/actors)"
    )
    p.add_argument("--cpus", type=int, default=None, help="CPUs of a local Ray (default: all)")
    p.add_argument("--batch-size", type=int, default=8, help="frames per detection batch")
    p.add_argument(
        "--max-pixels", type=int, default=None, help="refuse larger images (default 100 MP)"
    )
    p.set_defaults(func=_cmd_fleet)


def add_fleet_summary(sub: Subparsers) -> None:
    """``glaredet fleet-summary OUT.parquet``."""
    p = sub.add_parser("fleet-summary", help="per video, log topic or folder: frames, glare, runs")
    p.add_argument("table", help="the --out of glaredet fleet")
    p.add_argument("--plot", default=None, help="PNG of each video's glare over time")
    p.add_argument("--json", action="store_true", help="print JSON instead of lines")
    p.set_defaults(func=_cmd_summary)
