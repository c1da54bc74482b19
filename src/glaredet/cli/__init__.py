"""The ``glaredet`` command: parse arguments, call the library, print.

Each subcommand registers itself with one small function (``add_<name>``) in the module of
its concern; :mod:`glaredet.cli.common` holds what they share and the error handling.
Exit codes: 0 success, 1 a failure (bad input, bad model, no usable data), 2 usage error.
Every failure prints one line ``glaredet: error: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from glaredet.cli.bag import add_bag
from glaredet.cli.common import command_parser, run
from glaredet.cli.evaluation import add_eval
from glaredet.cli.fleet import add_fleet, add_fleet_summary
from glaredet.cli.images import add_data, add_demo, add_detect, add_represent
from glaredet.cli.models import add_ensemble, add_export, add_fit_checks, add_train
from glaredet.cli.serve import add_serve
from glaredet.cli.video import add_video

__all__ = ["build_parser", "main"]

SUBCOMMANDS = (
    add_data,
    add_represent,
    add_demo,
    add_detect,
    add_video,
    add_bag,
    add_fleet,
    add_fleet_summary,
    add_serve,
    add_eval,
    add_export,
    add_ensemble,
    add_train,
    add_fit_checks,
)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every product subcommand."""
    from glaredet import __version__

    return command_parser(
        "glaredet", "Find glare in camera images.", SUBCOMMANDS, f"glaredet {__version__}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (also used as the console script)."""
    return run(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
