"""ChArUco boards: OpenCV's detector, its corners in the order of their ids.

``cv2.aruco.CharucoDetector`` (one per board spec, kept for the process) finds the markers
and interpolates the chessboard corners between them; the markers' ids name every corner,
so no ordering rule is needed (:mod:`rig.targets.detector`, canonical order).
"""

from __future__ import annotations

import cv2
import numpy as np

from rig.targets.boards import CharucoBoard
from rig.targets.detection import DetectorSettings

__all__ = ["charuco_corners"]

_CHARUCO_DETECTORS: dict[str, object] = {}


def charuco_corners(img: np.ndarray, board: CharucoBoard, settings: DetectorSettings):
    """``(corners (N, 2), ids (N,), "")`` sorted by id, or ``(None, None, why)`` with fewer
    than ``settings.min_charuco_corners`` (at least 4)."""
    det = _CHARUCO_DETECTORS.get(board.spec)
    if det is None:
        det = cv2.aruco.CharucoDetector(board.cv_board())
        _CHARUCO_DETECTORS[board.spec] = det
    cc, ci, _, mi = det.detectBoard(img)
    n_markers = 0 if mi is None else len(mi)
    n = 0 if ci is None else len(ci)
    if n < max(4, settings.min_charuco_corners):
        return None, None, (f"only {n} ChArUco corners ({n_markers} markers of "
                            f"{board.dictionary}) found, need {settings.min_charuco_corners}")
    ids = ci.reshape(-1).astype(np.int64)
    order = np.argsort(ids)
    return cc.reshape(-1, 2).astype(np.float64)[order], ids[order], ""
