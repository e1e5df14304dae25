"""Which detected pairs a stereo calibration can use: both views found the board and share
enough corners (:func:`rig.targets.pairs.shared_corners`)."""

from __future__ import annotations

from rig.detection.results import StereoView
from rig.io.frames import StereoSource
from rig.io.sizes import check_one_size
from rig.targets import Detection, DetectorSettings
from rig.targets.boards import Board, ChessBoard
from rig.targets.pairs import shared_corners
from rig.targets.saddles import MIN_CHESSBOARD_CORNERS

__all__ = ["board_seen", "camera_size", "min_shared_corners", "usable_pair", "usable_views"]


def board_seen(d: Detection) -> bool:
    """The board was found, sharp or blurred."""
    return d.found or d.reason.startswith("blurred")


def min_shared_corners(board: Board, settings: DetectorSettings) -> int:
    """Fewest corners a pair's two views must share to be usable (:func:`usable_views`)."""
    return MIN_CHESSBOARD_CORNERS if isinstance(board, ChessBoard) else \
        max(4, settings.min_charuco_corners)


def usable_pair(dl: Detection, dr: Detection, min_common: int) -> bool:
    """Both views found the board and share ``min_common`` corners (:func:`usable_views`)."""
    return dl.found and dr.found and len(shared_corners(dl, dr)[0]) >= min_common


def usable_views(src: StereoSource, results: dict, n_pairs: int, partial: dict,
                  board: Board, settings: DetectorSettings):
    """``(usable views, rejected (frame, reason), frames with the board left, right)``."""
    rejected: list[tuple[int, str]] = []
    usable_views: list[StereoView] = []
    # as many common corners as one view of the board needs to count as found: a pair that
    # shares only a handful (4 of 54 in a 3600-pair recording, both views otherwise fine)
    # barely fixes its pose, and the view selection, which seeks extremes, picks it: the
    # stereo refinement then did not converge
    min_common = min_shared_corners(board, settings)
    obj_all = board.object_points()
    n_l = n_r = 0
    for i in range(n_pairs):
        if i in partial:
            rejected.append((i, partial[i]))
            continue
        if i not in results:  # skipped by the pre-screening
            continue
        dl, dr = results[i]
        n_l += board_seen(dl)
        n_r += board_seen(dr)
        if not (dl.found and dr.found):
            why = []
            if not dl.found:
                why.append(f"left: {dl.reason}")
            if not dr.found:
                why.append(f"right: {dr.reason}")
            rejected.append((i, "; ".join(why)))
            continue
        ids, uv_l, uv_r = shared_corners(dl, dr)
        if len(ids) < min_common:
            rejected.append((i, f"only {len(ids)} corners seen in both views"))
            continue
        usable_views.append(StereoView(i, ids, uv_l, uv_r, obj_all[ids],
                                       (src.left.name(i), src.right.name(i))))
    return usable_views, rejected, n_l, n_r


def camera_size(side: str, cam, results: dict, n_pairs: int, partial: dict, idx: int
                 ) -> tuple[int, int]:
    """The one image size of a camera's detected frames ((0, 0) when none was detected),
    by :func:`check_one_size` (every odd frame named)."""
    used = [i for i in range(n_pairs) if i not in partial and i in results]
    return check_one_size([cam.name(i) for i in used],
                          [tuple(results[i][idx].image_size) for i in used], f"{side} frames")
