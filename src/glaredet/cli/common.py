"""What every subcommand shares: usage errors, one-line messages, model options, logs.

Exit codes: 0 success, 1 a failure (bad input, bad model, no usable data), 2 usage error,
130 interrupted. Every failure prints one line ``PROG: error: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from glaredet.errors import GlareDetError

__all__ = [
    "Subparsers",
    "Usage",
    "add_model_args",
    "apply_frame_rule",
    "command_parser",
    "detector_from_args",
    "err",
    "frame_rule",
    "logger",
    "model_location",
    "refuse_existing",
    "run",
]

Subparsers = argparse._SubParsersAction  # the object add_subparsers() returns


class Usage(Exception):
    """A usage error found after parsing (exit 2)."""


def err(msg: str, prog: str = "glaredet") -> None:
    """Print ``PROG: error: MSG`` on stderr."""
    print(f"{prog}: error: {msg}", file=sys.stderr)


def refuse_existing(paths: Sequence[Path], force: bool) -> None:
    """Raise :class:`Usage` if any of ``paths`` exists and ``force`` is not set."""
    if force:
        return
    existing = [p for p in paths if p.exists()]
    if existing:
        raise Usage(f"{existing[0]} exists; pass --force to replace it")


def model_location(name: str) -> Path:
    """Where the model named on the command line is: a shipped model's folder by its name
    (``default``, ``fast``; a path of that name wins), else the directory or file given."""
    from glaredet.detector import PRETRAINED, pretrained_dir

    if name in PRETRAINED and not Path(name).exists():
        return Path(pretrained_dir(name))
    return Path(name)


def detector_from_args(args: argparse.Namespace) -> Any:
    """The detector of ``--model`` (a shipped name or a directory/.onnx), ``--backend``,
    ``--threads``."""
    from glaredet.detector import GlareDetector

    location = model_location(args.model or "default")
    det = GlareDetector.load(location, backend=args.backend, threads=args.threads)
    if getattr(args, "white_level", None) is not None:
        try:
            det.decision = replace(det.decision, white_level=args.white_level)
        except ValueError as exc:
            raise Usage(f"--white-level: {exc}") from exc
    apply_frame_rule([det], args)
    return det


def frame_rule(args: argparse.Namespace) -> str:
    """The frame rule ``--no-frame-score`` / ``--score-checks`` ask for
    (:func:`glaredet.decision.with_frame_rule`); ``"model"`` without either."""
    if getattr(args, "no_frame_score", False):
        return "checks"
    return "score+checks" if getattr(args, "score_checks", False) else "model"


def apply_frame_rule(detectors: Sequence[Any], args: argparse.Namespace) -> None:
    """Set each detector's decision to the frame rule of ``args`` (:func:`frame_rule`)."""
    from glaredet.decision import with_frame_rule

    rule = frame_rule(args)
    for det in detectors:
        try:
            det.decision = with_frame_rule(det.decision, rule)
        except ValueError as exc:
            raise Usage(f"--score-checks: {exc}") from exc


def add_model_args(sp: argparse.ArgumentParser) -> None:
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
    rule = sp.add_mutually_exclusive_group()
    rule.add_argument(
        "--no-frame-score",
        action="store_true",
        help="decide each frame by the hand-set checks even where the model has a learned "
        "frame score (eval writes <model>-no-score: what the score adds over them)",
    )
    rule.add_argument(
        "--score-checks",
        action="store_true",
        help="decide each frame by the learned frame score and the hand-set checks together: "
        "fewer false alarms on a new camera, a few more misses (eval writes "
        "<model>-score-checks)",
    )


def logger(path: str | None, echo: bool = False) -> Callable[[str], None]:
    import time

    def log(msg: str) -> None:
        if path:
            with open(path, "a", encoding="utf-8") as fh:
                fh.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {msg}\n")
        if echo and not msg.startswith("{"):
            print(msg, file=sys.stderr)

    return log


def command_parser(
    prog: str,
    description: str,
    subcommands: Sequence[Callable[[Subparsers], None]],
    version: str | None = None,
) -> argparse.ArgumentParser:
    """A command's parser: each of ``subcommands`` registers one subcommand."""
    p = argparse.ArgumentParser(prog=prog, description=description)
    if version is not None:
        p.add_argument("--version", action="version", version=version)
    sub = p.add_subparsers(dest="command", required=True)
    for add in subcommands:
        add(sub)
    return p


def run(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse ``argv``, call the chosen subcommand's ``func`` and turn every failure into
    one line on stderr and an exit code."""
    args = parser.parse_args(argv)
    prog = parser.prog
    try:
        return int(args.func(args))
    except Usage as exc:
        err(str(exc), prog)
        return 2
    except (GlareDetError, ValueError) as exc:
        err(str(exc), prog)
        return 1
    except OSError as exc:
        err(f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "), prog)
        return 1
    except KeyboardInterrupt:
        err("interrupted", prog)
        return 130
    except Exception as exc:  # a bug: still one line, with what to report
        err(f"unexpected {type(exc).__name__}: {exc} (please report this with the command)", prog)
        return 1
