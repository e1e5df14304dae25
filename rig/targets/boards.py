"""Calibration targets: chessboards, ChArUco boards and Zhang's pattern of separate squares.

A board is parsed from a spec string (or a TOML file with a ``[board]`` table):

- ``chessboard:COLSxROWS:SQUARE`` — ``COLS × ROWS`` *inner* corners, squares of side
  ``SQUARE`` metres, e.g. ``chessboard:9x6:0.025`` (10 × 7 squares).
- ``charuco:COLSxROWS:SQUARE:MARKER[:DICT]`` — ``COLS × ROWS`` *squares*, markers of side
  ``MARKER`` metres from the OpenCV dictionary ``DICT`` (default ``DICT_5X5_100``),
  e.g. ``charuco:8x6:0.03:0.022:DICT_5X5_100``.
- ``zhang:COLSxROWS:SIDE:GAP`` — Zhang's (2000) pattern of ``COLS × ROWS`` separate black
  squares of side ``SIDE`` separated by ``GAP``, 4 corners each (256 for 8 × 8),
  e.g. ``zhang:8x8:0.5:0.388889`` reproduces Zhang's ``Model.txt`` (which is in inches).
- ``path/to/board.toml`` — a ``[board]`` table with either ``spec = "..."`` or the fields
  ``type``, ``cols``, ``rows``, ``square`` (``side`` for zhang), ``marker``, ``dictionary``,
  ``gap`` and optionally ``margin``.

Board frames (``T_cam_board`` maps them into a camera frame) all have z = 0 on the board,
x to the right and y down as the board is seen from its printed side, so z points *into*
the board, away from a camera that sees it:

- chessboard: corner ``id = r * cols + c`` at ``(c * square, r * square, 0)``; the square
  diagonally outside corner 0 (``[-square, 0]²``) is black.
- charuco: OpenCV's frame and corner ids (``cv2.aruco.CharucoBoard.getChessboardCorners``):
  origin at the outer top-left corner of the board, first inner corner at
  ``(square, square)``; the top-left square is black.
- zhang: exactly ``Model.txt``: square ``q = r * cols + c`` has its top-left corner at
  ``(c * pitch, -r * pitch)`` with ``pitch = side + gap`` and its 4 corners (ids
  ``4 q … 4 q + 3``) in the order ``(x0, y0 - side)``, ``(x0 + side, y0 - side)``,
  ``(x0 + side, y0)``, ``(x0, y0)``; rows of squares go towards −y.

Every board also has an analytic :meth:`Board.texture` (intensity in [0, 1] of board points,
NaN off the printed sheet) used by :mod:`rig.synth.render` to render it.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.errors import BoardSpecError, quote
from rig.io import tomltext

__all__ = [
    "Board",
    "BoardSpecError",
    "ChessBoard",
    "CharucoBoard",
    "ZhangBoard",
    "parse_board",
]

SPEC_HELP = (
    "use 'chessboard:COLSxROWS:SQUARE' (inner corners, metres, e.g. chessboard:9x6:0.025), "
    "'charuco:COLSxROWS:SQUARE:MARKER[:DICT]' (squares, e.g. charuco:8x6:0.03:0.022:"
    "DICT_5X5_100), 'zhang:COLSxROWS:SIDE:GAP' (e.g. zhang:8x8:0.5:0.388889) or the path of a "
    "TOML file with a [board] table"
)

#: Range of a square's (marker's, gap's) side in board units (metres): a board is printed.
MIN_LENGTH, MAX_LENGTH = 1e-6, 1e3

#: Largest number of columns or rows of a board (corners for a chessboard, squares else).
MAX_GRID = 500

#: Intensities (0–1) of the printed board: black ink, white paper.
BLACK = 0.08
WHITE = 0.92


def _cell_index(v: np.ndarray) -> np.ndarray:
    """``floor(v)`` as int64; −1 (outside every pattern) where ``v`` is not finite (a ray of
    a steep view that misses the board plane) or beyond int64."""
    ok = np.isfinite(v) & (np.abs(v) < 2.0**62)
    return np.where(ok, np.floor(np.where(ok, v, 0.0)), -1).astype(np.int64)


@dataclass(frozen=True)
class Board:
    """Base class of the calibration targets.

    Attributes
    ----------
    cols, rows : int
        Grid size as written in the spec (inner corners for a chessboard, squares for the
        others).
    square : float
        Square side (metres; board units).
    margin : float
        Width of the white margin printed around the pattern (board units).
    """

    cols: int
    rows: int
    square: float
    margin: float = field(default=-1.0)

    kind = "board"

    def __post_init__(self):
        if self.cols < 2 or self.rows < 2:
            raise BoardSpecError(
                f"{self.kind} board needs at least 2×2, got {self.cols}×{self.rows}; {SPEC_HELP}"
            )
        if self.cols > MAX_GRID or self.rows > MAX_GRID:
            # 100000×100000 would allocate 74.5 GiB of corners before anything is detected
            raise BoardSpecError(
                f"{self.kind} board of {self.cols}×{self.rows}: at most {MAX_GRID} per side "
                "is supported (a printed board has tens); check the spec's COLSxROWS"
            )
        if not (np.isfinite(self.square) and MIN_LENGTH <= self.square <= MAX_LENGTH):
            raise BoardSpecError(
                f"square size must be a positive length in [{MIN_LENGTH:g}, {MAX_LENGTH:g}] "
                f"(metres), got {self.square}")
        if self.margin < 0:
            object.__setattr__(self, "margin", float(self.square))

    # -- interface -----------------------------------------------------------------------

    @property
    def spec(self) -> str:
        """The canonical spec string of this board."""
        raise NotImplementedError

    @property
    def size_text(self) -> str:
        """``"9×6"``: the grid size as written in the spec."""
        return f"{self.cols}×{self.rows}"

    @property
    def n_points(self) -> int:
        return int(self.object_points().shape[0])

    def object_points(self) -> np.ndarray:
        """Corner coordinates on the board, shape (N, 3), z = 0, board units (metres)."""
        raise NotImplementedError

    def pattern_extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the pattern itself (without the margin)."""
        raise NotImplementedError

    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the printed sheet (pattern plus margin)."""
        x0, x1, y0, y1 = self.pattern_extent()
        m = self.margin
        return x0 - m, x1 + m, y0 - m, y1 + m

    def outline(self) -> np.ndarray:
        """The 4 corners of the printed sheet, shape (4, 3), z = 0."""
        x0, x1, y0, y1 = self.extent()
        return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])

    def texture(self, xy: np.ndarray) -> np.ndarray:
        """Printed intensity of board points.

        Parameters
        ----------
        xy : array, shape (..., 2)
            Board coordinates (board units).

        Returns
        -------
        intensity : array, shape (...)
            In [0, 1] on the sheet (``BLACK`` ink, ``WHITE`` paper), NaN off the sheet.
        """
        xy = np.asarray(xy)
        x = xy[..., 0]
        y = xy[..., 1]
        x0, x1, y0, y1 = self.extent()
        on_sheet = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        dark = self._dark(x, y)
        out = np.where(dark, np.float32(BLACK), np.float32(WHITE)).astype(np.float32)
        out[~on_sheet] = np.nan
        return out

    def _dark(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def __str__(self) -> str:
        return self.spec


@dataclass(frozen=True)
class ChessBoard(Board):
    """Chessboard of ``cols × rows`` inner corners (``cols + 1 × rows + 1`` squares)."""

    kind = "chessboard"

    @property
    def spec(self) -> str:
        return f"chessboard:{self.cols}x{self.rows}:{_num(self.square)}"

    def object_points(self) -> np.ndarray:
        c, r = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        pts = np.zeros((self.rows * self.cols, 3))
        pts[:, 0] = c.ravel() * self.square
        pts[:, 1] = r.ravel() * self.square
        return pts

    def pattern_extent(self):
        s = self.square
        return -s, self.cols * s, -s, self.rows * s

    def _dark(self, x, y):
        s = self.square
        parity = (_cell_index(x / s) + _cell_index(y / s)) & 1
        x0, x1, y0, y1 = self.pattern_extent()
        inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        return inside & (parity == 0)


@dataclass(frozen=True)
class CharucoBoard(Board):
    """ChArUco board of ``cols × rows`` squares (OpenCV ``cv2.aruco.CharucoBoard``)."""

    marker: float = 0.0
    dictionary: str = "DICT_5X5_100"

    kind = "charuco"
    _PX_PER_SQUARE = 60

    def __post_init__(self):
        super().__post_init__()
        if not (MIN_LENGTH <= self.marker < self.square):
            raise BoardSpecError(
                f"charuco marker side must be in [{MIN_LENGTH:g}, square={self.square}), got "
                f"{self.marker}"
            )
        import cv2

        if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
            known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
            raise BoardSpecError(
                f"unknown ArUco dictionary {self.dictionary!r}; use one of {', '.join(known)}"
            )
        n_markers = (self.cols * self.rows) // 2
        cap = self.cv_dictionary().bytesList.shape[0]
        if n_markers > cap:
            raise BoardSpecError(
                f"charuco {self.cols}×{self.rows} needs {n_markers} markers but "
                f"{self.dictionary} has only {cap}; use a larger dictionary"
            )

    @property
    def spec(self) -> str:
        return (
            f"charuco:{self.cols}x{self.rows}:{_num(self.square)}:{_num(self.marker)}:"
            f"{self.dictionary}"
        )

    def cv_dictionary(self):
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def cv_board(self):
        """The equivalent ``cv2.aruco.CharucoBoard``."""
        import cv2

        return cv2.aruco.CharucoBoard(
            (self.cols, self.rows), float(self.square), float(self.marker), self.cv_dictionary()
        )

    def object_points(self) -> np.ndarray:
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=float).reshape(-1, 3)

    def pattern_extent(self):
        return 0.0, self.cols * self.square, 0.0, self.rows * self.square

    def _image(self) -> np.ndarray:
        img = getattr(self, "_img_cache", None)
        if img is None:
            p = self._PX_PER_SQUARE
            img = self.cv_board().generateImage((self.cols * p, self.rows * p), marginSize=0,
                                                borderBits=1)
            object.__setattr__(self, "_img_cache", img)
        return img

    def _dark(self, x, y):
        img = self._image()
        p = self._PX_PER_SQUARE / self.square
        j = _cell_index(x * p)
        i = _cell_index(y * p)
        inside = (j >= 0) & (j < img.shape[1]) & (i >= 0) & (i < img.shape[0])
        out = np.zeros(x.shape, dtype=bool)
        out[inside] = img[i[inside], j[inside]] < 128
        return out


@dataclass(frozen=True)
class ZhangBoard(Board):
    """Zhang's pattern: ``cols × rows`` separate black squares of side ``square``."""

    gap: float = 0.0

    kind = "zhang"

    def __post_init__(self):
        super().__post_init__()
        if not (np.isfinite(self.gap) and MIN_LENGTH <= self.gap <= MAX_LENGTH):
            raise BoardSpecError(f"zhang gap between squares must be positive (in "
                                 f"[{MIN_LENGTH:g}, {MAX_LENGTH:g}]), got {self.gap}")

    @property
    def pitch(self) -> float:
        return self.square + self.gap

    @property
    def spec(self) -> str:
        return f"zhang:{self.cols}x{self.rows}:{_num(self.square)}:{_num(self.gap)}"

    def object_points(self) -> np.ndarray:
        s, p = self.square, self.pitch
        c, r = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        x0 = (c.ravel() * p)[:, None]
        y0 = (-r.ravel() * p)[:, None]
        dx = np.array([0.0, s, s, 0.0])[None, :]
        dy = np.array([-s, -s, 0.0, 0.0])[None, :]
        pts = np.zeros((self.rows * self.cols, 4, 3))
        pts[..., 0] = x0 + dx
        pts[..., 1] = y0 + dy
        return pts.reshape(-1, 3)

    def pattern_extent(self):
        p, s = self.pitch, self.square
        return 0.0, (self.cols - 1) * p + s, -(self.rows - 1) * p - s, 0.0

    def _dark(self, x, y):
        p, s = self.pitch, self.square
        c = np.floor(x / p)
        r = np.floor(-y / p)
        fx = x - c * p
        fy = -y - r * p
        return (c >= 0) & (c < self.cols) & (r >= 0) & (r < self.rows) & (fx < s) & (fy < s)


# --------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------

_SIZE = re.compile(r"^\s*(\d+)\s*[x×X*]\s*(\d+)\s*$")


def _size(text: str, spec: str) -> tuple[int, int]:
    m = _SIZE.match(text)
    if not m:
        raise BoardSpecError(
            f"board spec {quote(spec)}: size {quote(text)} is not COLSxROWS; {SPEC_HELP}")
    return int(m.group(1)), int(m.group(2))


def _length(text: str, what: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise BoardSpecError(
            f"board spec {quote(spec)}: {what} {quote(text)} is not a number (metres); "
            f"{SPEC_HELP}"
        ) from None
    if not (np.isfinite(v) and v > 0):
        raise BoardSpecError(f"board spec {quote(spec)}: {what} must be positive, got {v}")
    return v


def _num(x: float) -> str:
    """``x`` as short as ``:g`` writes it when that reads back exactly, else every digit.

    The spec is the board's identity (rig files, the detection cache): two boards must not
    share one, as 1000000 and 1000001 did under ``:g``.
    """
    g = f"{x:g}"
    return g if float(g) == x else repr(float(x))


def _table_int(table: dict, key: str, source: str) -> int:
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise BoardSpecError(f"{source}: [board] {key} must be an integer, got "
                             f"{type(v).__name__} {quote(v)}; {SPEC_HELP}")
    return v


def _table_float(table: dict, key: str, source: str) -> float:
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise BoardSpecError(f"{source}: [board] {key} must be a number (metres), got "
                             f"{type(v).__name__} {quote(v)}; {SPEC_HELP}")
    return float(v)


def _table_str(table: dict, key: str, source: str, default: str) -> str:
    v = table.get(key, default)
    if not isinstance(v, str):
        raise BoardSpecError(f"{source}: [board] {key} must be a string, got "
                             f"{type(v).__name__} {quote(v)}; {SPEC_HELP}")
    return v


def _from_table(table: dict, source: str) -> Board:
    if "spec" in table:
        spec = _table_str(table, "spec", source, "")
        if spec.strip().lower().endswith(".toml"):
            # a TOML naming itself (or a chain of them) would recurse without end
            raise BoardSpecError(f"{source}: [board] spec must be a board spec such as "
                                 f"'chessboard:9x6:0.025', not another TOML file "
                                 f"({quote(spec)})")
        return parse_board(spec)
    kind = _table_str(table, "type", source, _table_str(table, "kind", source, "")).lower()
    if kind not in ("chessboard", "charuco", "zhang"):
        raise BoardSpecError(
            f"{source}: [board] type must be 'chessboard', 'charuco' or 'zhang', got "
            f"{quote(kind)} (or give spec = \"chessboard:9x6:0.025\")"
        )
    try:
        cols, rows = _table_int(table, "cols", source), _table_int(table, "rows", source)
        margin = -1.0
        if "margin" in table:
            margin = _table_float(table, "margin", source)
            if not (np.isfinite(margin) and 0 <= margin <= MAX_LENGTH):
                raise BoardSpecError(f"{source}: [board] margin must be a length in "
                                     f"[0, {MAX_LENGTH:g}] (metres), got {margin}")
        if kind == "chessboard":
            return ChessBoard(cols, rows, _table_float(table, "square", source), margin)
        if kind == "charuco":
            return CharucoBoard(cols, rows, _table_float(table, "square", source), margin,
                                marker=_table_float(table, "marker", source),
                                dictionary=_table_str(table, "dictionary", source,
                                                      "DICT_5X5_100"))
        side = _table_float(table, "side" if "side" in table else "square", source)
        return ZhangBoard(cols, rows, side, margin, gap=_table_float(table, "gap", source))
    except KeyError as e:
        raise BoardSpecError(
            f"{source}: [board] lacks the key {e.args[0]!r}; {SPEC_HELP}"
        ) from None


def parse_board(spec: str | Path | Board) -> Board:
    """Board from a spec string or a TOML file path.

    Parameters
    ----------
    spec : str, Path or Board
        See the module docstring; a :class:`Board` is returned unchanged.

    Returns
    -------
    board : Board

    Raises
    ------
    BoardSpecError
        A malformed spec, an unknown board type or dictionary, a TOML file without a
        ``[board]`` table.
    """
    if isinstance(spec, Board):
        return spec
    text = str(spec).strip()
    if text.lower().endswith(".toml") or isinstance(spec, Path):
        path = Path(text)
        if not path.is_file():
            raise BoardSpecError(f"board file {quote(text)} does not exist; {SPEC_HELP}")
        try:
            data = tomltext.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as e:
            raise BoardSpecError(f"board file {path} cannot be read as text ({e})") from None
        except tomllib.TOMLDecodeError as e:
            raise BoardSpecError(f"board file {path} is not valid TOML: {e}") from None
        if "board" not in data or not isinstance(data["board"], dict):
            raise BoardSpecError(f"board file {path} has no [board] table; {SPEC_HELP}")
        return _from_table(data["board"], str(path))
    parts = text.split(":")
    kind = parts[0].lower()
    if kind == "chessboard":
        if len(parts) != 3:
            raise BoardSpecError(f"board spec {quote(text)} needs 3 fields; {SPEC_HELP}")
        cols, rows = _size(parts[1], text)
        return ChessBoard(cols, rows, _length(parts[2], "square size", text))
    if kind == "charuco":
        if len(parts) not in (4, 5):
            raise BoardSpecError(f"board spec {quote(text)} needs 4 or 5 fields; {SPEC_HELP}")
        cols, rows = _size(parts[1], text)
        dictionary = parts[4].upper() if len(parts) == 5 else "DICT_5X5_100"
        if not dictionary.startswith("DICT_"):
            dictionary = "DICT_" + dictionary
        return CharucoBoard(cols, rows, _length(parts[2], "square size", text),
                            marker=_length(parts[3], "marker size", text), dictionary=dictionary)
    if kind == "zhang":
        if len(parts) != 4:
            raise BoardSpecError(f"board spec {quote(text)} needs 4 fields; {SPEC_HELP}")
        cols, rows = _size(parts[1], text)
        return ZhangBoard(cols, rows, _length(parts[2], "square side", text),
                          gap=_length(parts[3], "gap", text))
    raise BoardSpecError(f"unknown board spec {quote(text)}; {SPEC_HELP}")
