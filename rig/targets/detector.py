"""Detection of calibration boards in grey images, in a canonical corner order.

:func:`detect` dispatches on the board: chessboards to :mod:`rig.targets.chessboard` (the
grid) and :mod:`rig.targets.saddles` (every corner refined and checked), ChArUco boards to
:mod:`rig.targets.charuco`, Zhang's pattern to :mod:`rig.targets.squares`; it returns a
:class:`rig.targets.detection.Detection`, with the blur check of the settings made on it.

Canonical order (so that the left and right cameras of a rig agree)
-------------------------------------------------------------------
Every board frame has x right, y down and z into the board as the printed side is seen
(see :mod:`rig.targets.boards`).  A camera always sees the printed side, so the image of
the board axes is never mirrored: ``cross(e_x, e_y) > 0`` in pixel coordinates (v down),
``e_x`` and ``e_y`` being the image directions of the board's x and y axes.  This fixes the
mirror ambiguity of a detected grid.  The remaining rotation ambiguity is fixed by:

- chessboard with ``cols + rows`` odd (e.g. 9×6): *the colour of the corner squares*.  A
  180° turn of such a board swaps black and white at its corners, so corner 0 is the one
  whose diagonally-outer corner square is black (as printed by :mod:`rig.synth.render`).
  This is a property of the board, so it holds for any view and both cameras agree
  whatever the board's roll.
- chessboard with ``cols + rows`` even, or square (cols == rows), and Zhang's pattern (whose
  rotations are indistinguishable): *the board's x axis is the one closest to the image's
  +u direction* (for Zhang's images, square 0 is then the bottom-left one, as in his data
  files).  Two cameras of a rig with small relative roll agree unless the board's x axis is
  within a few degrees of the decision boundary (45° from +u for square grids, vertical for
  the others); keep the board's roll below ~40° for such boards.
- ChArUco: the ids of the markers (unambiguous).
"""

from __future__ import annotations

import numpy as np

from rig.targets.boards import Board, CharucoBoard, ChessBoard, ZhangBoard, parse_board
from rig.targets.charuco import charuco_corners
from rig.targets.chessboard import chessboard_corners
from rig.targets.detection import Detection, DetectorSettings, settings_with, with_blur_check
from rig.targets.image import as_gray, sharpness
from rig.targets.squares import zhang_corners

__all__ = ["detect"]


def detect(image_gray: np.ndarray, board: Board | str,
           settings: DetectorSettings | None = None, start: np.ndarray | None = None,
           **options) -> Detection:
    """Detect a board in one image.

    Parameters
    ----------
    image_gray : array, shape (H, W) uint8 (colour (H, W, 3) BGR is converted)
    board : Board or str
        A board or a spec (see :func:`rig.targets.boards.parse_board`).
    settings : DetectorSettings, optional
        Defaults to ``DetectorSettings(blur_threshold=None)`` (no blur check) when omitted;
        ``options`` override single fields, e.g. ``chessboard_method="classic"``.
    start : array, shape (rows·cols, 2), optional
        A chessboard's corners from :func:`rig.targets.chessboard.rough_detection` of this
        image: refined and checked in place of the grid finder's (the finder is not run).

    Returns
    -------
    Detection
        ``found`` False with a ``reason`` when the board is missing or (if a blur threshold
        is set) the image is blurred.
    """
    board = parse_board(board)
    settings = settings_with(settings, options)
    img = as_gray(image_gray)
    size = (img.shape[1], img.shape[0])
    dropped: list[tuple[int, str]] = []
    if start is not None and not isinstance(board, ChessBoard):
        raise ValueError(f"a start needs a chessboard, not {board.spec}")
    if isinstance(board, ChessBoard):
        corners, ids, dropped, reason = chessboard_corners(img, board, settings, start)
    elif isinstance(board, CharucoBoard):
        corners, ids, reason = charuco_corners(img, board, settings)
    elif isinstance(board, ZhangBoard):
        corners, reason = zhang_corners(img, board)
        ids = None if corners is None else np.arange(len(corners), dtype=np.int64)
    else:
        raise TypeError(f"unsupported board type {type(board).__name__}")
    dropped_ids = np.array([i for i, _ in dropped], dtype=np.int64)
    dropped_reasons = [r for _, r in dropped]
    if corners is None:
        return Detection(found=False, reason=reason, sharpness=sharpness(img), image_size=size,
                         dropped_ids=dropped_ids, dropped_reasons=dropped_reasons)
    det = Detection(corners=corners, ids=ids, found=True, sharpness=sharpness(img, corners),
                    image_size=size, dropped_ids=dropped_ids, dropped_reasons=dropped_reasons)
    return with_blur_check(det, settings.blur_threshold)
