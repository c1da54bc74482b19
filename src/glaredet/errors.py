"""The exception hierarchy of glaredet.

Every error the library raises on purpose derives from :class:`GlareDetError`, so a caller
can catch one class; each also derives from the built-in class that fits (ValueError,
OSError), so code that already catches those keeps working. Messages say what was
expected, what came, and what to do.
"""

from __future__ import annotations

__all__ = [
    "DatasetError",
    "GlareDetError",
    "ImageReadError",
    "InvalidImageError",
    "MissingExtraError",
    "ModelFileError",
    "ModelOutputError",
    "OutputPathError",
    "ResultsError",
    "UnknownNameError",
]


class GlareDetError(Exception):
    """Base class of every error raised on purpose by glaredet."""


class InvalidImageError(GlareDetError, ValueError):
    """An in-memory array is not a usable image (wrong shape, dtype or size)."""


class ImageReadError(GlareDetError, OSError):
    """A file could not be read as an image (missing, a directory, empty, corrupt, not an image)."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class UnknownNameError(GlareDetError, KeyError):
    """A name (representation, model, recipe, backend) is not one of the known ones."""

    def __init__(self, kind: str, name: str, valid: list[str] | tuple[str, ...]) -> None:
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


class DatasetError(GlareDetError, ValueError):
    """The dataset folder has no usable pairs or is not in the released layout."""


class ModelFileError(GlareDetError, OSError):
    """A model directory or file is missing, truncated, or does not match its config."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class ModelOutputError(GlareDetError, ValueError):
    """A model gave non-finite probabilities: glare is unknown for that input, never absent."""


class ResultsError(GlareDetError, ValueError):
    """A stored results file (an assembled cross-validation JSON) lacks what was asked of it."""


class OutputPathError(GlareDetError, OSError):
    """An output path cannot take the file asked of it (it is a directory)."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class MissingExtraError(GlareDetError, ImportError):
    """A feature whose optional dependencies are not installed (the message names the
    extra to install)."""

    def __init__(self, feature: str, extra: str) -> None:
        super().__init__(f"{feature} needs the {extra} extra: pip install 'glaredet[{extra}]'")
