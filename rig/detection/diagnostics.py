"""What the errors of a detection pass say: what the frames show when the board is never
found, the rejections counted by reason when too few pairs are usable."""

from __future__ import annotations

import re

import cv2
import numpy as np

from rig.errors import BoardNotFoundError, SequenceError, TooFewPairsError
from rig.io.frames import StereoSource, iter_pairs, read_image
from rig.targets.boards import Board, ChessBoard

__all__ = ["board_not_found", "too_few_pairs", "what_is_seen"]


def what_is_seen(img: np.ndarray, board: Board) -> list[str]:
    """What a frame shows, for the error when the board is never found: another chessboard
    size, ArUco markers, dark quadrilaterals, its grey level and sharpness."""
    seen = []
    if isinstance(board, ChessBoard):
        c, r = board.cols, board.rows
        tried = set()
        for cc, rr in ((c - 1, r - 1), (c + 1, r + 1), (c - 1, r), (c, r - 1), (c + 1, r),
                       (c, r + 1), (c - 2, r - 2)):
            if cc < 3 or rr < 3 or (cc, rr) in tried:
                continue
            tried.add((cc, rr))
            ok, _ = cv2.findChessboardCorners(
                img, (cc, rr), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_FAST_CHECK)
            if ok:
                seen.append(f"a {cc}×{rr} chessboard (inner corners): try "
                            f"chessboard:{cc}x{rr}:{board.square:g}")
                break
    for name in ("DICT_4X4_50", "DICT_5X5_100", "DICT_6X6_250", "DICT_ARUCO_ORIGINAL"):
        det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)))
        _, ids, _ = det.detectMarkers(img)
        if ids is not None and len(ids) >= 2:
            seen.append(f"{len(ids)} ArUco markers of {name} (a ChArUco board? try "
                        f"charuco:COLSxROWS:SQUARE:MARKER:{name})")
            break
    _, mask = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    n_quads = 0
    for ct in contours:
        if cv2.contourArea(ct) < 30:
            continue
        poly = cv2.approxPolyDP(ct, 0.06 * cv2.arcLength(ct, True), True)
        n_quads += len(poly) == 4 and cv2.isContourConvex(poly)
    seen.append(f"{n_quads} dark quadrilaterals")
    seen.append(f"mean grey {img.mean():.0f}, variance of Laplacian "
                f"{cv2.Laplacian(img, cv2.CV_64F).var():.0f}")
    return seen


def board_not_found(src: StereoSource, n_pairs: int, board: Board
                     ) -> BoardNotFoundError:
    """The error when no frame had the board: says what the first left frame shows."""
    seen = []
    try:
        first = read_image(src.left.paths[0]) if src.left.kind == "images" else \
            next(iter(iter_pairs(src)))[1]
        seen = what_is_seen(first, board)
    except (SequenceError, StopIteration):
        pass
    return BoardNotFoundError(
        f"no frame had a {board.size_text} {board.kind} ({board.spec}) in either camera "
        f"({n_pairs} pairs looked at); in the first left frame ({src.left.name(0)}) "
        f"there is: {'; '.join(seen) or 'nothing recognizable'}"
    )


def too_few_pairs(usable_views, rejected, unpaired, n_pairs: int, n_l: int, n_r: int,
                   min_pairs: int) -> TooFewPairsError:
    """The error when fewer than ``min_pairs`` pairs are usable, with the rejections counted
    by reason."""
    reasons: dict[str, int] = {}
    for _, r in rejected:
        for part in r.split("; "):
            key = re.sub(r"\(.*?\)", "(…)", part)
            reasons[key] = reasons.get(key, 0) + 1
    summary = ", ".join(f"{n}× {r}" for r, n in sorted(reasons.items(), key=lambda x: -x[1])
                        ) or "none (record more views of the board)"
    return TooFewPairsError(
        f"only {len(usable_views)} usable pairs of {n_pairs} (need {min_pairs}): "
        f"board found in {n_l} left and {n_r} right frames; rejections: {summary}"
        + (f"; {len(unpaired)} unpaired frames" if unpaired else "")
    )
