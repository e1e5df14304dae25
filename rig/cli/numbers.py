"""Numbers on the command line: argparse ``type=`` functions that refuse what no run can use.

Each returns a function of the option's text that gives the value or raises
``argparse.ArgumentTypeError``, which :class:`OptionParser` prints as one line naming the
option (``rig demo: error: --seed must be ≥ 0, got -1``) and exits 2, before any file or
folder is made.

Refused everywhere: NaN and ±inf, values outside the option's range (so that ``--sigma
1e200`` cannot overflow a covariance), and digits grouped with underscores (``1_000``:
Python's ``int`` and ``float`` read it as 1000, a typo of ``1,000`` or ``1.000`` as often as
not).  Numbers in messages are written by :func:`format_number` (``1e+200``, not 201 digits).
"""

from __future__ import annotations

import argparse
import math
import re

from rig.errors import format_number

__all__ = ["SEED_MAX", "OptionParser", "distance_or_infinity", "finite_float", "image_size",
           "integer_or", "number_text", "seed_int", "whole_number"]

#: Seeds are 0 … 2³² − 1, as ``numpy.random.default_rng`` and OpenCV's RNG both take.
SEED_MAX = 2**32 - 1
#: An integer option's text longer than this is refused before it is converted (Python's
#: ``int`` of a 5,000-digit string is itself an error, of another kind).
_MAX_DIGITS = 40
# ASCII digits only: Python's int() and float() also read other scripts' digits ("١٢")
_FLOAT = re.compile(r"^[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?$")
_INT = re.compile(r"^[+-]?[0-9]+$")


def number_text(text: str, kind: str = "number") -> str:
    """The option's text stripped, refused when it is no plain decimal number.

    Raises
    ------
    argparse.ArgumentTypeError
        Underscores (``1_000``), words (``inf``, ``nan``), hexadecimal, empty text.
    """
    t = str(text).strip()
    if "_" in t:
        raise argparse.ArgumentTypeError(
            f"must be written without underscores (1000, not 1_000), got {format_number(t)!r}")
    if not (_INT if kind == "integer" else _FLOAT).match(t):
        what = "a whole number" if kind == "integer" else "a finite decimal number"
        raise argparse.ArgumentTypeError(f"must be {what}, got {format_number(t)!r}")
    return t


def _checked(v, lo, hi, lo_open: bool, unit: str):
    """``v`` if in range, else the error saying the bound it crosses."""
    if v < lo or (lo_open and v == lo):
        bound = f"{'>' if lo_open else '≥'} {format_number(lo)}{unit}"
    elif hi is not None and v > hi:
        bound = f"≤ {format_number(hi)}{unit}"
    else:
        return v
    raise argparse.ArgumentTypeError(f"must be {bound}, got {format_number(v)}")


def finite_float(lo: float = -1e6, hi: float | None = 1e6, lo_open: bool = False,
                 unit: str = ""):
    """The type function of a float option in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``).

    Parameters
    ----------
    lo, hi : float
        The range; ``hi=None``: no upper bound beyond finiteness.
    lo_open : bool
        ``lo`` itself is refused (a positive σ, a frame rate).
    unit : str
        Said in the message (``"px"``, ``"s"``).
    """
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        v = float(number_text(text))
        if not math.isfinite(v):  # 1e400 reads as inf
            raise argparse.ArgumentTypeError(
                f"must be a finite decimal number, got {format_number(str(text).strip())!r}")
        return _checked(v, lo, hi, lo_open, suffix)

    parse.__name__ = "number"  # argparse's fallback message: "invalid number value"
    return parse


def whole_number(lo: int = 0, hi: int = 10**9):
    """The type function of an integer option in ``[lo, hi]``."""

    def parse(text: str) -> int:
        t = number_text(text, "integer")
        if len(t.lstrip("+-")) > _MAX_DIGITS:
            raise argparse.ArgumentTypeError(
                f"must be from {lo} to {format_number(hi)}, got a number of "
                f"{len(t.lstrip('+-'))} digits")
        return _checked(int(t), lo, hi, False, "")

    parse.__name__ = "integer"
    return parse


#: The type function of a seed option: 0 … :data:`SEED_MAX`.
seed_int = whole_number(0, SEED_MAX)


def image_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in pixels, each 1 … 10⁶."""
    parts = str(text).lower().split("x")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(
            f"must be WIDTHxHEIGHT (e.g. 640x480), got {format_number(str(text))!r}")
    side = whole_number(1, 10**6)
    return side(parts[0]), side(parts[1])


def spline_knots(text: str) -> tuple[int, int]:
    """``NxM`` control points of the splined lens's grid (:mod:`calibration.splined`)."""
    from calibration.splined import parse_knots

    try:
        return parse_knots(text)
    except ValueError:
        from calibration.splined import KNOT_RANGE

        raise argparse.ArgumentTypeError(
            f"must be NxM control points, each {KNOT_RANGE[0]} to {KNOT_RANGE[1]} (e.g. "
            f"16x9), got {format_number(str(text))!r}") from None


class OptionParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors about an option's value are one line, as
    every other ``rig`` error: ``rig synth: error: --frames must be ≥ 1, got 0`` (no usage
    block), exit 2.  A missing command or option keeps argparse's usage block.

    Its sub-parsers are of this class too (argparse makes them of the parent's class).
    """

    def error(self, message: str):
        m = re.match(r"argument ([^:]+): (.*)$", message, re.DOTALL)
        if m is None:  # a missing command or option: argparse's usage block helps there
            super().error(message)
        # "--frames must be ≥ 1, got 0" (a type function's), "--target: expected 3 …"
        option, text = m.group(1).split("/")[-1], " ".join(m.group(2).split())
        message = f"{option} {text}" if text.startswith("must") else f"{option}: {text}"
        self.exit(2, f"{self.prog}: error: {message}\n")


# -- the kinds of quantity of the rig commands' options ------------------------------------

#: Frame rates (fps): above 0, at most 100 kHz.
frame_rate = finite_float(0, 1e5, True, "fps")
#: Pixel noise σ (px): above 0, at most 1000 (a σ of 1e200 px overflows a covariance).
sigma = finite_float(0, 1e3, True, "px")
#: A robust loss's inlier scale (px): above 0, at most 10⁴.
loss_scale = finite_float(1e-6, 1e4, unit="px")
#: Noise levels (px or grey levels) of synthetic data: 0 to 255.
noise_level = finite_float(0, 255)
#: A point or position (m): within a kilometre.
metres = finite_float(-1e3, 1e3, unit="m")
#: A step or spacing (m): above 0, at most 100.
step_metres = finite_float(0, 100, True, "m")
#: Seconds (a time offset or exposure): within an hour.
seconds = finite_float(-3600, 3600, unit="s")
#: An exposure time (s): 0 to a minute.
exposure = finite_float(0, 60, unit="s")
#: A rolling shutter's line delay (µs per row): 0 to 10 ms a row.
line_delay_us = finite_float(0, 1e4, unit="µs/row")
#: A positive duration (s): above 0, at most an hour.
duration = finite_float(0, 3600, True, "s")
#: A tolerance (mm): above 0, at most a kilometre.
mm = finite_float(0, 1e6, True, "mm")
#: An angle's σ (rad): 0 to 1.
radians = finite_float(0, 1, unit="rad")
#: A whole number within ±10⁹ whose range the command checks itself (with its own message).
integer = whole_number(-10**9, 10**9)
#: A count of frames, views, trials or pairs: 1 to 10⁹.
count = whole_number(1, 10**9)
#: A frame index: 0 to 10⁹.
frame_index = whole_number(0, 10**9)

_distance = finite_float(0, 1e6, True, " m")


def distance_or_infinity(text: str) -> float:
    """A distance of points from a camera (m, above 0), or ``inf``: points at infinity (the
    one infinite value an option takes)."""
    return math.inf if str(text).strip().lower() in ("inf", "infinity") else _distance(text)


def integer_or(*words: str):
    """An option that is one of ``words`` (``auto``, ``all``) or an :data:`integer`."""
    def parse(text: str):
        return text if text in words else integer(text)

    return parse
