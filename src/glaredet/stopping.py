"""A clean stop on SIGINT (Ctrl-C) and SIGTERM (what systemd, Docker and Kubernetes send).

Inside :func:`graceful`, the first such signal only asks for a stop
(:func:`requested` then returns its number); a run checks it between inputs or frames,
finishes the one in progress, publishes its complete outputs (the JSONL up to the last
finished input, a playable video) and exits ``128 + signal`` (130, 143). A second signal
stops at once, as an unhandled Ctrl-C would. Outside :func:`graceful` (a library user's
own program) nothing is installed and :func:`requested` is always None.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["exit_code", "graceful", "requested", "run_status"]

_asked: list[int] = []


def requested() -> int | None:
    """The number of the signal that asked for a stop, or None."""
    return _asked[0] if _asked else None


def exit_code(signum: int) -> int:
    """The shell's exit status of a process stopped by ``signum``: 128 + its number."""
    return 128 + int(signum)


def run_status(stopped: int | None, interrupted: bool, otherwise: int = 0) -> int:
    """The exit status of a run that finishes on a stop: :func:`exit_code` of the signal
    that asked for it (``stopped``, from :func:`requested`), 130 when Ctrl-C cut it short
    (``interrupted``), else ``otherwise``."""
    if stopped is not None:
        return exit_code(stopped)
    return 130 if interrupted else otherwise


def _ask(signum: int, frame: FrameType | None) -> None:
    if _asked:  # the second signal: stop now
        raise KeyboardInterrupt
    _asked.append(signum)


@contextmanager
def graceful() -> Iterator[None]:
    """Turn SIGINT and SIGTERM into a stop request for the duration of the block (in the
    main thread only; elsewhere signals keep their handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    kept = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    _asked.clear()
    for s in kept:
        signal.signal(s, _ask)
    try:
        yield
    finally:
        for s, handler in kept.items():
            signal.signal(s, handler)
        _asked.clear()
