"""The ``eval`` subcommand: a model (or the learning-free baseline) on every source of a
manifest, as one table."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from glaredet.cli.common import (
    Subparsers,
    Usage,
    add_model_args,
    detector_from_args,
    refuse_existing,
)
from glaredet.errors import GlareDetError

__all__ = ["add_eval"]

# the problems of a source that eval refuses to score past (a label it cannot read)
FATAL = ("bad label", "bad video label")


def _model_name(args: argparse.Namespace) -> str:
    if args.baseline:
        return "baseline-v240"
    return Path(args.model).name if args.model else "default"


def _cmd_eval(args: argparse.Namespace) -> int:
    from glaredet.evaluate import BrightnessBaseline, contact_sheet, evaluate_source, markdown
    from glaredet.io import atomic_open, write_image, write_json
    from glaredet.sources import read_manifest, read_source

    if args.max_frames is not None and args.max_frames < 1:
        raise Usage(f"--max-frames must be >= 1, got {args.max_frames}")
    specs = [s for s in read_manifest(args.manifest) if s.role in ("eval", "both")]
    if args.sources:
        wanted = args.sources.split(",")
        unknown = sorted(set(wanted) - {s.name for s in specs})
        if unknown:
            raise Usage(f"--sources: no evaluated source named {unknown} in {args.manifest}")
        specs = [s for s in specs if s.name in wanted]
    name = _model_name(args)
    out = Path(args.out)
    targets = [out / f"{name}.json", out / f"{name}.md", out / f"{name}_worst.png"]
    refuse_existing(targets, args.force)
    detector: Any = BrightnessBaseline() if args.baseline else detector_from_args(args)
    progress = sys.stderr.isatty()
    rows, reports = [], []
    for spec in specs:
        report = read_source(spec)
        reports.append(report)
        if not report.usable:
            raise Usage(f"{spec.name}: no usable frame; run glaredet data check {args.manifest}")
        bad = [p for p in report.problems if p.kind in FATAL]
        if bad:  # a wrong label would bend the numbers: fix it first
            raise GlareDetError(
                f"{spec.name}: {bad[0].id}: {bad[0].kind}: {bad[0].message} "
                f"({len(bad)} such; see glaredet data check {args.manifest})"
            )
        rows.append(evaluate_source(detector, report, progress, args.max_frames))
    table = markdown(name, rows)
    sheet = contact_sheet(detector, rows, reports)  # everything computed before anything is written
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
    ev.set_defaults(func=_cmd_eval)
