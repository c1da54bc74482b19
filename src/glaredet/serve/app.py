"""``glaredet serve``: the detector over HTTP, and a page to try it (FastAPI).

Routes:

- ``POST /v1/detect[?model=NAME][&mask=png|&overlay=jpg]``: an image (the raw body, or a
  multipart form's ``file``) -> JSON ``width``, ``height``, ``has_glare``, ``score``
  (models with a frame score), ``glare_fraction``, ``threshold``, ``regions``, ``model``
  (name and version), ``latency_ms``; ``mask=png`` returns the mask PNG instead,
  ``overlay=jpg`` the overlay JPEG.
- ``POST /v1/video[?model=NAME]``: a short video -> per frame the smoothed status of
  ``GlareDetector.stream`` (``frames``: ``frame``, ``time_s``, ``has_glare``,
  ``raw_has_glare``, ``glare_fraction``), at most ``max_frames`` frames.
- ``GET /healthz``, ``GET /v1/models`` (each loaded model's config and version),
  ``GET /`` (the page).

Limits, each a JSON ``{"error": ...}`` with the CLI's one-line message: a body over
``max_bytes`` -> 413 (refused from its Content-Length before it is read, and counted
while it is read); an image over ``max_pixels`` -> 413 (from its header); bytes that are
not an image -> 415; an unknown model -> 404; all of the ``slots`` busy -> 503 at once,
never a queue without bound. Models are loaded once, when the app is made.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from glaredet import __version__
from glaredet.errors import ImageReadError, MissingExtraError
from glaredet.io import encode_image
from glaredet.modelio import model_version

try:
    from fastapi import FastAPI, Request
    from fastapi.responses import HTMLResponse, JSONResponse, Response
except ImportError:  # pragma: no cover - only without the extra
    raise MissingExtraError("glaredet serve", "serve") from None

__all__ = ["ENVIRONMENT", "Limits", "create_app", "from_environment"]

# the settings a worker process of ``glaredet serve --workers N`` makes its app from
ENVIRONMENT = "GLAREDET_SERVE"

PAGE = Path(__file__).with_name("page.html")


@dataclass(frozen=True)
class Limits:
    """What one request may ask: ``max_bytes`` of body, ``max_pixels`` of image,
    ``max_frames`` of video; ``slots`` requests at a time (more: 503)."""

    max_bytes: int = 25 * 1024 * 1024
    max_pixels: int = 50_000_000
    max_frames: int = 600
    slots: int = 4


class _Refused(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


class _Models:
    """The loaded detectors by name; each used by one request at a time."""

    def __init__(self, models: Mapping[str, str | os.PathLike[str]], threads: int | None) -> None:
        from glaredet.cli.common import model_location
        from glaredet.detector import GlareDetector

        self.detectors: dict[str, Any] = {}
        self.info: dict[str, dict[str, Any]] = {}
        self.locks: dict[str, threading.Lock] = {}
        for name, where in models.items():
            path = model_location(str(where))
            det = GlareDetector.load(path, threads=threads)
            self.detectors[name] = det
            self.locks[name] = threading.Lock()
            self.info[name] = {
                "name": name,
                "version": model_version(path),
                "backend": det.backend_name,
                "model": det.config.to_dict(),
                "decision": det.decision.to_dict(),
            }

    def get(self, name: str) -> tuple[Any, threading.Lock, dict[str, Any]]:
        if name not in self.detectors:
            have = ", ".join(self.detectors)
            raise _Refused(404, f"no model {name!r} here (models: {have})")
        return self.detectors[name], self.locks[name], self.info[name]


async def _body(request: Request, limit: int) -> bytes:
    """The image's bytes: the multipart form's ``file`` or the raw body, within ``limit``."""
    length = request.headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > limit:
        raise _Refused(413, f"the upload is {int(length):,} bytes, over the limit of {limit:,}")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise _Refused(413, f"the upload is over the limit of {limit:,} bytes")
        chunks.append(chunk)
    data = b"".join(chunks)
    if request.headers.get("content-type", "").startswith("multipart/form-data"):
        return await _form_file(data, request.headers["content-type"])
    return data


async def _form_file(data: bytes, content_type: str) -> bytes:
    from starlette.datastructures import Headers, UploadFile
    from starlette.formparsers import MultiPartParser

    async def stream() -> Any:
        yield data

    form = await MultiPartParser(Headers({"content-type": content_type}), stream()).parse()
    item = form.get("file")
    if not isinstance(item, UploadFile):
        raise _Refused(422, "a multipart upload needs its image in the field 'file'")
    return await item.read()


def _decode(data: bytes, max_pixels: int) -> np.ndarray:
    from glaredet.io import decode_image

    try:
        return decode_image(data, "the upload", max_pixels)
    except ImageReadError as exc:
        status = 413 if "over the limit" in exc.reason or "too large" in exc.reason else 415
        raise _Refused(status, f"the upload: {exc.reason}") from None


def create_app(
    models: Mapping[str, str | os.PathLike[str]] | None = None,
    default: str | None = None,
    limits: Limits | None = None,
    threads: int | None = None,
) -> FastAPI:
    """The app: ``models`` name -> shipped name, folder or ``.onnx`` (default: the shipped
    ``default`` and ``fast``), ``default`` the one a request gets without ``?model``."""
    from glaredet.detector import PRETRAINED

    models = dict(models or {n: n for n in PRETRAINED})
    default = default or next(iter(models))
    limits = limits or Limits()
    loaded = _Models(models, threads)
    slots = threading.BoundedSemaphore(limits.slots)
    app = FastAPI(title="glaredet", version=__version__)
    app.state.slots = slots
    app.state.models = loaded

    @app.exception_handler(_Refused)
    async def refused(request: Request, exc: _Refused) -> JSONResponse:
        return JSONResponse({"error": exc.message}, status_code=exc.status)

    async def guarded(fn: Any, *args: Any) -> Any:
        if not slots.acquire(blocking=False):
            raise _Refused(503, "busy: every slot is taken; retry shortly")
        try:
            return await asyncio.to_thread(fn, *args)
        finally:
            slots.release()

    @app.get("/healthz")
    async def healthz() -> dict[str, Any]:
        return {"status": "ok", "models": list(loaded.detectors)}

    @app.get("/v1/models")
    async def list_models() -> dict[str, Any]:
        return {"default": default, "models": list(loaded.info.values())}

    @app.get("/", response_class=HTMLResponse)
    async def page() -> str:
        return PAGE.read_text(encoding="utf-8")

    @app.post("/v1/detect")
    async def detect(request: Request, model: str | None = None, mask: str | None = None,
                     overlay: str | None = None) -> Response:  # fmt: skip
        if mask not in (None, "png") or overlay not in (None, "jpg"):
            raise _Refused(422, "give mask=png or overlay=jpg (or neither, for JSON)")
        det, lock, info = loaded.get(model or default)
        data = await _body(request, limits.max_bytes)
        return await guarded(_detect, det, lock, info, data, mask, overlay, limits.max_pixels)

    @app.post("/v1/video")
    async def video(request: Request, model: str | None = None) -> Response:
        det, lock, info = loaded.get(model or default)
        data = await _body(request, limits.max_bytes)
        return await guarded(_video, det, lock, info, data, limits.max_frames)

    return app


def from_environment() -> FastAPI:
    """The app of one worker process of ``glaredet serve --workers N`` (uvicorn starts each
    with this factory), from the JSON in :data:`ENVIRONMENT`: ``models``, ``default``,
    ``limits`` and ``threads`` as :func:`create_app` takes them."""
    import json

    cfg = json.loads(os.environ[ENVIRONMENT])
    return create_app(cfg["models"], cfg["default"], Limits(**cfg["limits"]), cfg["threads"])


def _detect(det: Any, lock: threading.Lock, info: dict[str, Any], data: bytes,
            mask: str | None, overlay: str | None, max_pixels: int) -> Response:  # fmt: skip
    image = _decode(data, max_pixels)
    t0 = time.perf_counter()
    with lock:
        r = det.detect(image)
    latency = (time.perf_counter() - t0) * 1000
    if mask == "png":
        return Response(
            encode_image(np.where(r.mask, 255, 0).astype(np.uint8)), media_type="image/png"
        )
    if overlay == "jpg":
        from glaredet.visualize import overlay as tint

        return Response(encode_image(tint(image, r.mask), ".jpg", 90), media_type="image/jpeg")
    doc = r.to_dict() | {
        "model": {"name": info["name"], "version": info["version"]},
        "latency_ms": round(latency, 2),
    }
    return JSONResponse(doc)


def _video(det: Any, lock: threading.Lock, info: dict[str, Any], data: bytes,
           max_frames: int) -> Response:  # fmt: skip
    from glaredet.video import FrameReader, VideoError, open_source

    with tempfile.TemporaryDirectory(prefix="glaredet-serve-") as tmp:
        path = Path(tmp) / "upload.video"
        path.write_bytes(data)
        try:
            cap = open_source(str(path))
        except VideoError:
            raise _Refused(415, "the upload: not a video OpenCV can read") from None
        reader = FrameReader(cap)
        frames = []
        try:
            with lock:
                for r in det.stream(itertools.islice(reader, max_frames), fps=reader.fps):
                    frames.append({k: v for k, v in r.to_dict().items() if k != "regions"})
        finally:
            cap.release()
    if not frames:
        raise _Refused(415, "the upload: no frame of it could be read")
    doc = {
        "fps": reader.fps,
        "frames": frames,
        "model": {"name": info["name"], "version": info["version"]},
    }
    return JSONResponse(doc)
