"""The ``serve`` subcommand: the detector over HTTP, with a page to try it."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

from glaredet.cli.common import Subparsers, Usage, model_location

__all__ = ["add_serve"]


def _cmd_serve(args: argparse.Namespace) -> int:
    try:
        import uvicorn
    except ImportError:
        from glaredet.errors import MissingExtraError

        raise MissingExtraError("glaredet serve", "serve") from None
    from glaredet.serve import Limits, create_app
    from glaredet.serve.app import ENVIRONMENT

    names = args.model or ["default", "fast"]
    for n in names:
        if not model_location(n).exists():
            raise Usage(f"--model {n}: no such model folder or file")
    if args.max_mb <= 0 or args.slots < 1:
        raise Usage("--max-mb must be > 0 and --slots >= 1")
    if args.workers < 1:
        raise Usage(f"--workers must be >= 1, got {args.workers}")
    limits = Limits(max_bytes=int(args.max_mb * 1024 * 1024), slots=args.slots)
    models = {n: str(model_location(n)) for n in names}
    where = f"http://{args.host}:{args.port}/"
    print(f"glaredet serve: {where} (models: {', '.join(names)}; {args.workers} worker(s))",
          file=sys.stderr)  # fmt: skip
    if args.workers == 1:
        app = create_app(models, names[0], limits, threads=args.threads)
        uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
        return 0
    # each worker process loads the models once, from the settings in its environment
    settings = {"models": models, "default": names[0], "threads": args.threads,
                "limits": dataclasses.asdict(limits)}  # fmt: skip
    os.environ[ENVIRONMENT] = json.dumps(settings)
    uvicorn.run("glaredet.serve.app:from_environment", factory=True, workers=args.workers,
                host=args.host, port=args.port, log_level="warning")  # fmt: skip
    return 0


def add_serve(sub: Subparsers) -> None:
    """``glaredet serve [--model M ...] [--host H] [--port P]``."""
    p = sub.add_parser(
        "serve",
        help="an HTTP service (POST /v1/detect) and a page to try it (the serve extra)",
        description="Serves POST /v1/detect, POST /v1/video, GET /v1/models, GET /healthz and "
        "a page at /. Needs the serve extra (pip install 'glaredet[serve]').",
    )
    p.add_argument("--model", action="append", default=None,
                   help="a model to serve (repeatable; the first is the default; "
                   "default: default and fast)")  # fmt: skip
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=1, help="server processes, each with the models")
    p.add_argument("--slots", type=int, default=4, help="requests at a time a worker; more: 503")
    p.add_argument("--max-mb", type=float, default=25.0, help="largest upload, MB")
    p.add_argument("--threads", type=int, default=None, help="inference threads a model")
    p.set_defaults(func=_cmd_serve)
