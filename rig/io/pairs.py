"""Pixel pairs for ``rig triangulate --points``: a CSV of ``u_left,v_left,u_right,v_right``.

One point per line, four numbers separated by commas, semicolons or tabs; blank lines and
lines starting with ``#`` are skipped.  Only the first line (after comments) may be a header,
and only if every field of it is a word (starts with a letter or ``_``, not a number): a typo in
the first data line (``2OO`` for ``200``) is an error naming the line, never a header dropped
in silence, which would shift the ids of every point after it.

Values must be finite, and with the image sizes given, lie within one image size of the
image (``-w ≤ u ≤ 2w``, ``-h ≤ v ≤ 2h``): a pixel far outside the image is a unit or column
mistake, and triangulates to a point kilometres away that looks valid.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.errors import PixelPairsFileError, quote

__all__ = ["PixelPairs", "read_pixel_pairs"]

COLUMNS = ("u_left", "v_left", "u_right", "v_right")
#: The largest file read (bytes): 100 MB is over a million pairs.
MAX_BYTES = 100_000_000
_SEPARATORS = re.compile(r"[,;\t]")
_WORD = re.compile(r"^[A-Za-z_][^\s]*(\s+[^\s]+)*$")


@dataclass
class PixelPairs:
    """Pixel pairs read from a CSV.

    Attributes
    ----------
    uv_left, uv_right : ndarray, shape (N, 2)
        Pixels (u, v) in the left and right images.
    lines : ndarray of int, shape (N,)
        1-based line number of each pair in the file.
    source : str
        The file read.
    """

    uv_left: np.ndarray
    uv_right: np.ndarray
    lines: np.ndarray
    source: str


def _is_word(field: str) -> bool:
    if not _WORD.match(field):
        return False
    try:
        float(field)  # "nan", "inf", "infinity" are numbers, not header words
    except ValueError:
        return True
    return False


def _check_ranges(values: np.ndarray, lines: np.ndarray, path: Path, image_sizes) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise PixelPairsFileError(
            f"{path}:{lines[r]}: {COLUMNS[c]} is {values[r, c]}; every value must be a finite "
            "pixel coordinate")
    if image_sizes is None:
        return
    for side, off, size in (("left", 0, image_sizes[0]), ("right", 2, image_sizes[1])):
        if size is None or min(size) <= 0:
            continue  # a camera of unknown image size
        w, h = (float(s) for s in size)
        uv = values[:, off:off + 2]
        outside = (uv[:, 0] < -w) | (uv[:, 0] > 2 * w) | (uv[:, 1] < -h) | (uv[:, 1] > 2 * h)
        if outside.any():
            r = int(np.flatnonzero(outside)[0])
            raise PixelPairsFileError(
                f"{path}:{lines[r]}: the {side} pixel ({uv[r, 0]:.6g}, {uv[r, 1]:.6g}) lies "
                f"more than one image size outside the {int(w)}×{int(h)} {side} image "
                f"({int(outside.sum())} such rows); check the columns' order "
                f"({','.join(COLUMNS)}) and that the values are pixels of this rig's images")


def read_pixel_pairs(path, image_sizes=None) -> PixelPairs:
    """Read a CSV of pixel pairs (see the module docstring).

    Parameters
    ----------
    path : str or Path
    image_sizes : ((int, int), (int, int)), optional
        ``(width, height)`` of the left and right images (pixels); either may be None (or
        ``(0, 0)``, a camera of unknown size).
        Without it only finiteness is checked.

    Returns
    -------
    PixelPairs

    Raises
    ------
    PixelPairsFileError
        A missing or unreadable file, a line that is not 4 numbers (``file:line`` named), a
        non-finite value, a pixel far outside the image, a file without any pair.
    """
    path = Path(path)
    try:
        if path.stat().st_size > MAX_BYTES:
            raise PixelPairsFileError(
                f"{path}: {path.stat().st_size} bytes is more than the {MAX_BYTES} a pairs CSV "
                "may have; split it")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PixelPairsFileError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PixelPairsFileError(f"{path}: cannot read it as a text file ({exc})") from None
    rows, lines = [], []
    first = True
    for k, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [t.strip() for t in _SEPARATORS.split(line)]
        fields = [t for t in fields if t]
        if first and fields and all(_is_word(t) for t in fields):
            first = False
            continue  # the header
        first = False
        try:
            if "_" in line:  # float() reads '1_000' as 1000: a typo as often as not
                raise ValueError(line)
            vals = [float(t) for t in fields]
        except ValueError:
            raise PixelPairsFileError(
                f"{path}:{k}: expected 4 numbers {','.join(COLUMNS)}, got {quote(line)} (only "
                "the first line may be a header, and only of words; numbers without "
                "underscores)") from None
        if len(vals) != 4:
            raise PixelPairsFileError(
                f"{path}:{k}: expected 4 numbers {','.join(COLUMNS)}, got {len(vals)}")
        rows.append(vals)
        lines.append(k)
    if not rows:
        raise PixelPairsFileError(f"{path}: no point pairs found (one u_left,v_left,u_right,"
                                  "v_right per line)")
    values = np.array(rows, dtype=float)
    line_numbers = np.array(lines, dtype=int)
    _check_ranges(values, line_numbers, path, image_sizes)
    return PixelPairs(values[:, :2].copy(), values[:, 2:].copy(), line_numbers, str(path))
