"""``glaredet serve``: an HTTP service and a web page (the ``serve`` extra: FastAPI +
uvicorn). :func:`create_app` makes the app; see :mod:`glaredet.serve.app` for the routes."""

from __future__ import annotations

from glaredet.serve.app import Limits, create_app

__all__ = ["Limits", "create_app"]
