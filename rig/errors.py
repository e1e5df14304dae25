"""The errors of :mod:`rig`: one base, :class:`RigError`, under which every error that the
application reports to its user falls.

Each message names the file, frame, key or parameter at fault and says what to do; ``rig``'s
command line prints it as one line and exits 2.  Anything that is not a :class:`RigError`
(or a :class:`calibration.CalibrationError` / :class:`guidance.GuidanceError`) is a bug: the
command line shows its traceback and exits 1.

The subclasses that were ``ValueError`` subclasses before stay so, for callers that catch
``ValueError``.
"""

from __future__ import annotations

import math
import os

__all__ = [
    "RigError", "CliError", "BoardSpecError", "CorrespondenceFileError", "DemoConfigError",
    "StageError", "RigFileError", "SequenceError", "MissingFileError", "VideoDecodeError",
    "ImageSizeError", "BoardNotFoundError", "TooFewPairsError", "PixelPairsFileError",
    "DegenerateRigError", "RigCalibrationError", "quote", "RigFileNotFoundError",
    "OutputPathError", "OutputDirectoryMissingError", "Terminated", "SceneError",
]

#: At most this many characters of a user's value are quoted in an error line.
QUOTE_LIMIT = 80


def quote(value, limit: int = QUOTE_LIMIT) -> str:
    """``repr(value)`` cut to ``limit`` characters (with its length), for one-line errors.

    A malformed value can be megabytes long (a whole file on one line, ``--views
    1-99999999`` expanded); an error line quotes its beginning and says how long it was.
    """
    text = repr(value)
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… ({len(text)} characters)"


def format_number(x) -> str:
    """``x`` compactly for a message: integers below 10¹⁵ exactly, larger ones and floats
    beyond 10⁶ or below 10⁻⁴ with 3 significant digits (``1e+300``, not 301 digits), other
    floats as ``:g``; text that is no number is cut to about 24 characters."""
    if isinstance(x, int) and not isinstance(x, bool):
        if abs(x) < 10**15:
            return str(x)
        digits = str(abs(x)) if abs(x) < 10**4000 else None
        if digits is None:
            return f"{'-' if x < 0 else ''}a number of over 4000 digits"
        return f"{'-' if x < 0 else ''}{digits[0]}.{digits[1:3]}e+{len(digits) - 1:02d}"
    if isinstance(x, str):
        return x if len(x) <= 24 else f"{x[:12]}…{x[-6:]} ({len(x)} characters)"
    try:
        v = float(x)
    except (TypeError, ValueError, OverflowError):
        return format_number(str(x))
    if math.isfinite(v) and v != 0 and not 1e-4 <= abs(v) < 1e6:
        return f"{v:.3g}"
    return f"{v:g}"


class RigError(Exception):
    """Base of every error the application reports in one line."""


class CliError(RigError):
    """A command-line usage error (an option, or a combination of options)."""


class BoardSpecError(RigError, ValueError):
    """A board spec string or TOML file that cannot be understood."""


class PixelPairsFileError(RigError, ValueError):
    """A CSV of pixel pairs (``rig triangulate --points``) that cannot be used; names
    ``file:line``."""


class DegenerateRigError(RigError, ValueError):
    """A calibrated rig that cannot serve (e.g. a baseline too short to resolve depth); says
    what to check in the input."""


class RigCalibrationError(RigError, ValueError):
    """The calibration of a rig from its sequences failed; names the cause and the frames
    most likely to blame.

    Attributes
    ----------
    frames : list of int
        The suspect frames (indices into the sequences), worst first.
    """

    def __init__(self, message: str, frames=()):
        super().__init__(message)
        self.frames = list(frames)


class CorrespondenceFileError(RigError, ValueError):
    """A correspondence file that cannot be used; the message names the file and the key."""


class DemoConfigError(RigError, ValueError):
    """A missing or invalid value of the demo configuration; names the file and key."""


class StageError(RigError, RuntimeError):
    """A pipeline stage failed; names the stage.  Files of earlier stages are kept."""

    def __init__(self, stage: str, cause: BaseException):
        super().__init__(f"stage '{stage}' failed: {type(cause).__name__}: {cause}")
        self.stage = stage
        self.cause = cause


class RigFileError(RigError, ValueError):
    """A rig file that cannot be read or written: names the file, the key and what to do.

    Attributes
    ----------
    path : str
        The offending file.
    key : str or None
        The missing or invalid key, where one is to blame.
    """

    def __init__(self, message: str, path: str | os.PathLike, key: str | None = None):
        super().__init__(message)
        self.path = str(path)
        self.key = key


class RigFileNotFoundError(RigFileError, FileNotFoundError):
    """A rig file that does not exist or is not a file (named)."""


class OutputPathError(RigError, OSError):
    """An output path that cannot be written: names the path and says what to do.

    Raised before any work is done, so that a run never fails after its computation for a
    reason known at its start.
    """


class OutputDirectoryMissingError(OutputPathError, FileNotFoundError):
    """The directory of an output file does not exist."""


class SceneError(RigError, RuntimeError):
    """A synthetic scene that cannot be made with the options given (e.g. a board too large
    to be seen by both cameras); says which option to change."""


class Terminated(BaseException):
    """SIGTERM, turned into an exception so that ``finally``/``except BaseException``
    clean-ups (temporary files) run; see :func:`rig.io.atomic.sigterm_raises`.

    A ``BaseException`` (like ``KeyboardInterrupt``) so that ``except Exception`` does not
    swallow it.
    """


class SequenceError(RigError, ValueError):
    """Base class of the errors of recorded sequences (:mod:`rig.detection`)."""


class MissingFileError(SequenceError):
    """A file or folder that does not exist, or that cannot be read (named)."""


class VideoDecodeError(SequenceError):
    """A video frame that cannot be decoded (file and frame index named)."""


class ImageSizeError(SequenceError):
    """Images of different sizes within one camera's sequence."""


class BoardNotFoundError(SequenceError):
    """No frame of either camera had the board; the message says what was seen instead."""


class TooFewPairsError(SequenceError):
    """Fewer usable pairs than needed (the message summarizes the rejections)."""
