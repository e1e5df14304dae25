"""The ``CalibrationError`` family: each names the view and the cause and says what to do."""

from __future__ import annotations


class CalibrationError(ValueError):
    """Base class of every error raised by :mod:`calibration`.

    Attributes
    ----------
    view : int or None
        0-based index of the offending view, where one view is to blame.
    """

    def __init__(self, message: str, view: int | None = None):
        super().__init__(message)
        self.view = view


class InvalidInputError(CalibrationError):
    """Arrays of the wrong shape, mismatched lengths, NaN or inf, points outside the image."""


class TooFewViewsError(CalibrationError):
    """Fewer views than the chosen model needs."""


class DegenerateViewError(CalibrationError):
    """A view with fewer than 4 points, collinear points, or a board seen edge-on."""


class DegenerateConfigurationError(CalibrationError):
    """The views together cannot determine the intrinsics (e.g. all boards parallel to the
    image plane, which makes eq. (12) singular)."""


class ConvergenceError(CalibrationError):
    """The refinement did not converge to a usable optimum."""
