"""Image input and atomic output.

:func:`read_image` turns any file Pillow (or, as a fallback, OpenCV) can read into an
``(H, W, 3) uint8`` RGB array:

- EXIF orientation is applied, so the array is upright as a viewer shows it;
- grayscale is replicated to three channels; palette images are expanded;
- 16-bit and 32-bit integer images are scaled to 8 bits by the smallest bit depth of 8,
  10, 12, 14 or 16 that holds their maximum (``v / 257`` for data that uses 16 bits):
  cameras store 10-, 12- and 14-bit data right-aligned in 16-bit files, and read as
  16-bit such an image would be almost black, its clipped highlights at 16/255;
  float images are taken as [0, 1] when their maximum is <= 1, else as 0..255;
- an alpha channel is composited **over black**: transparent pixels become dark, so they
  are never mistaken for glare;
- paths may contain any Unicode characters.

Every failure raises :class:`~glaredet.errors.ImageReadError` naming the file.
Outputs are written atomically: to a temporary file in the target folder, then renamed.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import shutil
import tempfile
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from glaredet.errors import ImageReadError, InvalidImageError, OutputPathError

__all__ = [
    "IMAGE_EXTENSIONS",
    "MAX_PIXELS",
    "atomic_open",
    "decode_image",
    "encode_image",
    "output_lock",
    "read_image",
    "to_rgb8",
    "usual_permissions",
    "write_image",
    "write_json",
]

IMAGE_EXTENSIONS = frozenset(
    {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".gif", ".ppm", ".pgm", ".pnm"}
)

# the bit depths an integer image's maximum is matched against (see to_rgb8)
BIT_DEPTHS = (8, 10, 12, 14, 16)

# Camera images can be large (5184x3456 is in the dataset); Pillow's bomb check stays at
# ~200 MP, and read_image refuses more than MAX_PIXELS from the header (--max-pixels).
Image.MAX_IMAGE_PIXELS = 200_000_000
MAX_PIXELS = 100_000_000


def to_rgb8(array: np.ndarray) -> np.ndarray:
    """Convert a grayscale, RGB or RGBA array of any common dtype to ``(H, W, 3) uint8`` RGB.

    Accepts ``(H, W)``, ``(H, W, 1)``, ``(H, W, 3)`` or ``(H, W, 4)`` (alpha composited over
    black) of dtype bool, uint8, uint16, other integers (scaled by the smallest bit depth
    of 8, 10, 12, 14 or 16 that holds their maximum) or float (``[0, 1]`` if max <= 1,
    else 0..255).

    >>> to_rgb8(np.full((2, 2), 65535, np.uint16))[0, 0].tolist()
    [255, 255, 255]
    >>> to_rgb8(np.array([[4095, 2048]], np.uint16))[0, :, 0].tolist()  # 12-bit data
    [255, 128]
    """
    a = np.asarray(array)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise InvalidImageError(
            f"expected an image array (H, W), (H, W, 1), (H, W, 3) or (H, W, 4), got {a.shape}"
        )
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise InvalidImageError(f"image is empty: shape {a.shape}")
    if a.dtype == np.uint8 and a.shape[2] == 3:
        return np.ascontiguousarray(a)  # no copy of what is already in the right form
    out = np.empty((a.shape[0], a.shape[1], 3), np.uint8)
    scale = _value_scale(a)
    for y in range(0, a.shape[0], _ROWS):  # a few rows at a time: bounded extra memory
        out[y : y + _ROWS] = _rgb8_rows(a[y : y + _ROWS], scale)
    return out


# rows converted at a time by to_rgb8 (its float copies then hold at most this many rows)
_ROWS = 256


def _value_scale(a: np.ndarray) -> float:
    """What a value of ``a`` is divided by to reach [0, 1] (see :func:`to_rgb8`): 255 for
    uint8, 1 for bool, the bit depth's top for other integers, 1 or 255 for floats (by
    their finite maximum)."""
    if a.dtype == np.uint8:
        return 255.0
    if a.dtype == np.bool_:
        return 1.0
    if np.issubdtype(a.dtype, np.integer):
        top = float(a.max()) if a.size else 0.0
        bits = next((b for b in BIT_DEPTHS if top <= 2**b - 1), BIT_DEPTHS[-1])
        return float(2**bits - 1)
    if np.issubdtype(a.dtype, np.floating):
        finite = a[np.isfinite(a)] if not np.isfinite(a).all() else a
        top = float(finite.max()) if finite.size else 0.0
        return 1.0 if top <= 1.0 else 255.0
    raise InvalidImageError(f"unsupported image dtype {a.dtype}")


def _rgb8_rows(a: np.ndarray, scale: float) -> np.ndarray:
    """Rows ``(h, W, C)`` of any dtype -> ``(h, W, 3) uint8`` RGB: divided by ``scale``
    and clipped to [0, 1] (NaN as 0, +inf as the top), alpha composited over black."""
    f = a.astype(np.float32)
    if np.issubdtype(a.dtype, np.floating):
        f = np.nan_to_num(f, nan=0.0, posinf=scale, neginf=0.0)
    f /= np.float32(scale)
    np.clip(f, 0.0, 1.0, out=f)
    if f.shape[2] == 4:
        f = f[..., :3] * f[..., 3:4]
    elif f.shape[2] == 1:
        f = np.repeat(f, 3, axis=2)
    return np.rint(f * 255.0).astype(np.uint8)


def read_image(path: str | os.PathLike[str], max_pixels: int | None = None) -> np.ndarray:
    """Read an image file into ``(H, W, 3) uint8`` RGB (see the module docs for the rules).

    ``max_pixels`` (default :data:`MAX_PIXELS`): a larger image is refused from its header,
    before it is decoded. Memory is about 7-8 bytes per pixel while decoding (Pillow's
    buffer and the array), the 3 bytes per pixel of the result after.

    Raises:
        ImageReadError: missing file, a directory, an empty file, a corrupt or truncated
            image, a file that is not an image, or one over ``max_pixels`` or too large
            for the memory left; the message names the file.
    """
    limit = MAX_PIXELS if max_pixels is None else max_pixels
    p = Path(path)
    if not p.exists():
        raise ImageReadError(p, "no such file; check the path")
    if p.is_dir():
        raise ImageReadError(p, "is a directory, not an image file")
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise ImageReadError(p, f"cannot read: {exc.strerror or exc}") from exc
    if size == 0:
        raise ImageReadError(p, "empty file (0 bytes); not an image")
    try:
        data = p.read_bytes()
        return _decode(p, data, limit)
    except MemoryError as exc:
        raise ImageReadError(p, "too large to decode in the memory left") from exc
    except ImageReadError:
        raise
    except OSError as exc:
        raise ImageReadError(p, f"cannot read: {exc.strerror or exc}") from exc


def decode_image(data: bytes, name: str = "<bytes>", max_pixels: int | None = None) -> np.ndarray:
    """Decode an encoded image held in memory (a JPEG or PNG from a message, an upload)
    into ``(H, W, 3) uint8`` RGB, by the rules of :func:`read_image`.

    Raises:
        ImageReadError: empty, corrupt, not an image, or over ``max_pixels``; the message
            starts with ``name``.
    """
    if not data:
        raise ImageReadError(name, "empty (0 bytes); not an image")
    try:
        return _decode(Path(name), bytes(data), MAX_PIXELS if max_pixels is None else max_pixels)
    except MemoryError as exc:
        raise ImageReadError(name, "too large to decode in the memory left") from exc


def _decode(p: Path, data: bytes, limit: int) -> np.ndarray:
    """Pillow, else OpenCV (formats Pillow lacks), within ``limit`` pixels."""
    try:
        return _decode_pillow(p, data, limit)
    except ImageReadError:
        raise
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        pillow_error = exc
    fallback = _decode_opencv(data)
    if fallback is not None:
        h, w = fallback.shape[:2]
        if h * w > limit:
            raise ImageReadError(p, _too_large(w, h, limit))
        return fallback
    if isinstance(pillow_error, UnidentifiedImageError):
        raise ImageReadError(p, "not an image file (unknown or unsupported format)")
    raise ImageReadError(p, f"corrupt or truncated image ({pillow_error})")


def _too_large(w: int, h: int, limit: int) -> str:
    return (
        f"{w}x{h} = {w * h:,} pixels, over the limit of {limit:,}; "
        "downscale it or raise the limit (--max-pixels)"
    )


def _decode_pillow(p: Path, data: bytes, limit: int) -> np.ndarray:
    import io as _io

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Pillow's notes on odd tags: not ours
        warnings.simplefilter("error", Image.DecompressionBombWarning)
        try:
            with Image.open(_io.BytesIO(data)) as opened:
                w, h = opened.size  # the header only: nothing decoded yet
                if w * h > limit:
                    raise ImageReadError(p, _too_large(w, h, limit))
                opened.load()
                arr = _pil_to_array(_upright(opened))
        except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
            raise ImageReadError(p, f"image too large to decode safely ({exc})") from exc
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ImageReadError(p, f"image has zero size {arr.shape[1]}x{arr.shape[0]}")
    return to_rgb8(arr)


def _upright(im: Image.Image) -> Image.Image:
    """``im`` turned as its EXIF orientation says; ``im`` itself (no copy: 4 bytes per
    pixel saved) when it says nothing or "upright"."""
    if im.getexif().get(0x0112, 1) in (0, 1):
        return im
    return ImageOps.exif_transpose(im) or im


def _pil_to_array(im: Image.Image) -> np.ndarray:
    mode = im.mode
    if mode in ("I;16", "I;16B", "I;16L", "I;16N"):
        return np.asarray(im, dtype=np.uint16)
    if mode in ("I", "F"):
        return np.asarray(im)
    if mode == "1":
        return np.asarray(im.convert("L"))
    if mode == "P":
        im = im.convert("RGBA") if "transparency" in im.info else im.convert("RGB")
        mode = im.mode
    if mode in ("LA", "La", "PA"):
        return np.asarray(im.convert("RGBA"))
    if mode == "RGBa":
        return np.asarray(im.convert("RGBA"))
    if mode in ("RGBA", "RGB", "L"):
        return np.asarray(im)
    return np.asarray(im.convert("RGB"))


_CV_LOCK = threading.Lock()
_CV_TEMP: list[str] = []


def _opencv_temp_dir() -> str:
    """A folder of this process's own for the files OpenCV's decoders write (and leave
    behind when they refuse an image); removed at exit."""
    if not _CV_TEMP:
        d = tempfile.mkdtemp(prefix="glaredet-opencv-")
        atexit.register(shutil.rmtree, d, True)
        _CV_TEMP.append(d)
    return _CV_TEMP[0]


def _decode_opencv(data: bytes) -> np.ndarray | None:
    """OpenCV's decoding of ``data`` (one at a time: its temporary files go to a folder of
    our own, emptied after each), or None. OpenCV refuses images over
    ``OPENCV_IO_MAX_IMAGE_PIXELS``, which ``import glaredet`` sets to :data:`MAX_PIXELS`
    unless the environment or an earlier ``import cv2`` did."""
    buf = np.frombuffer(data, np.uint8)
    with _CV_LOCK:
        folder = _opencv_temp_dir()
        os.environ["OPENCV_TEMP_PATH"] = folder
        try:
            arr = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
        except cv2.error:
            arr = None
        finally:
            for left in Path(folder).glob("__opencv_temp*"):
                left.unlink(missing_ok=True)
    if arr is None or arr.size == 0:
        return None
    if arr.ndim == 3 and arr.shape[2] == 3:
        arr = arr[..., ::-1]
    elif arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[..., [2, 1, 0, 3]]
    try:
        return to_rgb8(arr)
    except InvalidImageError:
        return None


def usual_permissions(path: str | os.PathLike[str]) -> None:
    """Give a file made by :func:`tempfile.mkstemp` (mode 0600) the permissions a plain
    ``open`` would give it under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success rename it to ``path``.

    On any exception the temporary file is removed and ``path`` is untouched, so a reader
    never sees a partial output. A ``path`` that is a directory raises
    :class:`~glaredet.errors.OutputPathError` before anything is written.
    """
    target = Path(path)
    if target.is_dir():
        raise OutputPathError(target, "is a directory; give the path of the file to write")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    usual_permissions(tmp)  # mkstemp makes 0600
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def output_lock(path: str | os.PathLike[str]) -> Iterator[None]:
    """Hold an exclusive lock on an output (a file, or a folder a run writes into) for the
    block: a second run writing to it at the same time is refused, so the two cannot both
    pass the no-overwrite check and replace each other's files. The lock is a file beside
    ``path`` (``.<name>.glaredet-lock``), removed at the end; without ``fcntl`` (Windows)
    nothing is locked.

    Raises:
        OutputPathError: another process holds the lock.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX
        yield
        return
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    lock = target.parent / f".{target.name}.glaredet-lock"
    fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            raise OutputPathError(
                target, "another glaredet run is writing there now; wait for it or use another"
            ) from exc
        try:
            yield
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(lock)
    finally:
        os.close(fd)


def write_json(path: str | os.PathLike[str], doc: Any) -> None:
    """Write ``doc`` as indented JSON with a final newline, atomically (:func:`atomic_open`)."""
    with atomic_open(path, "w") as fh:
        json.dump(doc, fh, indent=1, allow_nan=False)
        fh.write("\n")


def encode_image(image: np.ndarray, ext: str = ".png", quality: int = 92) -> bytes:
    """An ``(H, W)`` or ``(H, W, 3)`` uint8 RGB array encoded as ``ext`` (``.png``,
    ``.jpg`` at ``quality``, anything OpenCV writes): the bytes of a file, a message, a
    response."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        raise InvalidImageError(f"encode_image expects uint8, got {arr.dtype}")
    if arr.ndim == 3:
        arr = arr[..., ::-1]  # RGB -> BGR for OpenCV
    ext = ext.lower()
    params: list[int] = []
    if ext in (".jpg", ".jpeg"):
        params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    ok, enc = cv2.imencode(ext, np.ascontiguousarray(arr), params)
    if not ok:
        raise OSError(f"could not encode image as {ext}")
    return bytes(enc.tobytes())


def write_image(path: str | os.PathLike[str], image: np.ndarray, quality: int = 92) -> None:
    """Write an ``(H, W)`` or ``(H, W, 3)`` uint8 RGB array atomically (format from suffix)."""
    target = Path(path)
    ext = target.suffix.lower() or ".png"
    try:
        data = encode_image(image, ext, quality)
    except InvalidImageError:
        raise InvalidImageError(
            f"write_image expects uint8, got {np.asarray(image).dtype}"
        ) from None
    except OSError:
        raise OSError(f"{target}: could not encode image as {ext}") from None
    with atomic_open(target, "wb") as fh:
        fh.write(data)
