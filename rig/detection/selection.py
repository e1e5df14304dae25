"""View selection: which of the usable views a calibration keeps.

Of the usable pairs at most ``max_views`` (default 40) are kept, chosen by greedy
farthest-point sampling in the 8-D space of the X, Y, size and skew of the board in both
images, the four measures of ROS ``camera_calibration`` (X, Y: centroid of the board's
outer corners over the image size; size: √(board area / image area); skew:
``min(1, 2 |π/2 − angle at the top-right corner|)``), each scaled by ROS's target range
(0.7, 0.7, 0.4, 0.5).  :attr:`rig.detection.results.StereoDetections.coverage` reports, per
camera and measure, the min, max and ``progress = min(1, (max − min) / range)`` over the
kept views, as ROS's bars.

That is ``--views spread``.  By default (``--views design``, :func:`choose_views`) the views
are chosen for the calibration's precision instead: the greedy A-optimal design of
:mod:`rig.detection.view_design`, for a rig the views that most lower the σ of both
cameras' focal lengths and of the baseline (:func:`precision_order`), for one camera those
of its focal lengths and principal point (:func:`camera_precision_order`), weighed with a
first, rough calibration (OpenCV's) on :data:`DESIGN_VIEWS` of the usable views; where that
calibration fails the views are spread as above.  A spread counts each view for where it
lies, not for what it adds to the others: on ``tests/bench/bench_long_recording.py``
(pre-screened, the default) the design's σ of fx is 0.253 px against the spread's 0.335
(−24 %), of the baseline 10.5 against 12.9 µm, the errors against the truth within the
issue's bounds for both (fx −0.046 against −0.012 %, 1.8 and 0.4 of their σ; baseline
−0.004 against −0.020 %); on the real sets (``tests/bench/bench_view_design.py``) σ of fx
24–26 % lower and a lower held-out error, except a 180° fisheye at 10 of 29 pairs (the
stand-in pinhole model is poor there).
"""

from __future__ import annotations

import cv2
import numpy as np

from calibration.folds import farthest_point_order
from rig.detection.view_design import (
    a_optimal_order,
    camera_view_information,
    camera_weights,
    scale_weights,
    stereo_view_information,
)
from rig.targets import Detection
from rig.targets.boards import Board, ChessBoard
from rig.targets.pairs import Corners, shared_corners

__all__ = ["CHOICE_TEXT", "ROS_RANGES", "VIEW_CHOICES", "camera_precision_order", "choose_views",
           "pair_features", "precision_order", "select_views", "selection_features",
           "view_coverage", "view_features"]


#: ROS camera_calibration's target ranges of X, Y, size and skew.
ROS_RANGES = {"X": 0.7, "Y": 0.7, "size": 0.4, "skew": 0.5}


def view_features(board: Board, ids: np.ndarray, uv: np.ndarray,
                  image_size: tuple[int, int]) -> np.ndarray:
    """ROS-style measures ``(X, Y, size, skew)`` of a board in one image.

    The board's outer corners (of :meth:`Board.pattern_extent`) are mapped into the image
    by the homography of the detected corners.

    Parameters
    ----------
    board : Board
    ids : array, shape (M,)
    uv : array, shape (M, 2)
    image_size : (int, int)

    Returns
    -------
    features : array, shape (4,)
    """
    obj = board.object_points()[ids][:, :2]
    H, _ = cv2.findHomography(obj.astype(np.float64), uv.astype(np.float64), 0)
    if isinstance(board, ChessBoard):
        x0, x1, y0, y1 = 0.0, (board.cols - 1) * board.square, 0.0, (board.rows - 1) * board.square
    else:
        x0, x1, y0, y1 = board.pattern_extent()
    outer = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
    if H is None:
        quad = np.array([uv.min(0), [uv[:, 0].max(), uv[:, 1].min()], uv.max(0),
                         [uv[:, 0].min(), uv[:, 1].max()]])
    else:
        quad = cv2.perspectiveTransform(outer.reshape(-1, 1, 2), H).reshape(4, 2)
    w, h = image_size
    cx, cy = quad.mean(axis=0)
    area = abs(cv2.contourArea(quad.astype(np.float32)))
    size = np.sqrt(area / (w * h))
    a = quad[0] - quad[1]
    b = quad[2] - quad[1]
    ang = np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12), -1, 1))
    skew = min(1.0, 2.0 * abs(np.pi / 2 - ang))
    return np.array([cx / w, cy / h, size, skew])


def selection_features(board: Board, ids: np.ndarray, uv: np.ndarray,
                       image_size: tuple[int, int]) -> np.ndarray:
    """:func:`view_features` over their ROS ranges (``ROS_RANGES``), shape (4,): the
    measures :func:`select_views` spreads the kept views over (a stereo view: the left
    camera's then the right one's)."""
    scale = np.array([ROS_RANGES[k] for k in ("X", "Y", "size", "skew")])
    return view_features(board, ids, uv, image_size) / scale


def select_views(features: np.ndarray, max_views: int) -> np.ndarray:
    """Greedy farthest-point subset of views.

    Parameters
    ----------
    features : array, shape (V, F)
        Already scaled (e.g. by ROS's ranges).
    max_views : int

    Returns
    -------
    indices : array, shape (min(V, max_views),)
        Sorted indices of the chosen views.
    """
    V = len(features)
    if V <= max_views:
        return np.arange(V)
    return np.sort(farthest_point_order(features, max_views))


def view_coverage(feats: np.ndarray, cameras: tuple[str, ...] = ("left", "right")) -> dict:
    """Per camera and ROS measure ``{min, max, progress}`` of the kept views.

    ``feats`` (V, 4 × len(cameras)) are :func:`selection_features` (the measures over their
    ROS ranges); ``min`` and ``max`` are the measures themselves (X, Y in image widths and
    heights, size and skew as :func:`view_features`), ``progress = min(1, (max − min) /
    range)`` as ROS's bars.
    """
    out = {}
    for cam, off in zip(cameras, range(0, 4 * len(cameras), 4), strict=True):
        c = {}
        for j, name in enumerate(("X", "Y", "size", "skew")):
            col = feats[:, off + j] if len(feats) else np.zeros(1)
            lo, hi = float(col.min()), float(col.max())
            r = ROS_RANGES[name]
            c[name] = {"min": lo * r, "max": hi * r, "progress": min(1.0, hi - lo)}
        out[cam] = c
    out["n_views"] = int(len(feats))
    return out


def pair_features(board: Board, dl: Detection, dr: Detection) -> np.ndarray:
    """The selection features of a usable pair (left's, then right's)."""
    ids, uv_l, uv_r = shared_corners(dl, dr)
    return np.concatenate([selection_features(board, ids, uv_l, dl.image_size),
                           selection_features(board, ids, uv_r, dr.image_size)])


#: Views of each camera that the intrinsics of :func:`precision_order` are estimated from.
DESIGN_VIEWS = 24
#: ``--views``: chosen for the calibration's precision (the default) or spread over ROS's
#: coverage measures.
VIEW_CHOICES = ("design", "spread")
#: How :func:`choose_views` chose, for the summary (``"all"``: no more usable views than
#: the budget).
CHOICE_TEXT = {"design": "for the calibration's precision (A-optimal design; --views spread: "
                         "ROS's coverage spread)",
               "spread": "spread over ROS's coverage measures (--views spread)",
               "all": "all of them (no more than --max-views)"}


def _rough_cameras(obj: list, uv: list, sizes: tuple) -> list | None:
    """``[(K, dist (5,))]`` of each camera from ``uv[c]`` (``cv2.calibrateCamera``), or
    None where that fails or fits worse than 5 px RMS."""
    cams = []
    try:
        for c, size in enumerate(sizes):
            rms, K, dist = cv2.calibrateCamera(obj, uv[c], tuple(size), None, None)[:3]
            if not np.isfinite(rms) or rms > 5.0:
                return None
            cams.append((K, dist.reshape(-1)[:5]))
    except cv2.error:
        return None
    return cams


def _spread_pick(frames: list) -> list:
    """:data:`DESIGN_VIEWS` of ``frames`` evenly spread over the recording."""
    return [frames[k] for k in
            np.unique(np.linspace(0, len(frames) - 1, DESIGN_VIEWS).round().astype(int))]


def precision_order(board: Board, pairs: dict, n: int,
                    image_sizes: tuple | None = None) -> list[int] | None:
    """The first ``n`` of ``pairs`` (``{frame: (left, right) Detection}``, or
    :class:`~rig.targets.pairs.Corners` with ``image_sizes`` (left, right) given) in the
    order of :func:`rig.detection.view_design.a_optimal_order`: the views that most sharpen
    the focal lengths and the baseline (:func:`~rig.detection.view_design.scale_weights`),
    weighed with a rig estimated (``cv2.calibrateCamera``, ``cv2.stereoCalibrate``) from
    :data:`DESIGN_VIEWS` of them spread over the recording; None where that fails."""
    frames = sorted(pairs)
    obj_all = board.object_points().astype(np.float64)
    pick = _spread_pick(frames)
    common = {i: shared_corners(*pairs[i]) for i in pick}
    obj = [obj_all[common[i][0]].astype(np.float32) for i in pick]
    uv = [[common[i][1 + c].astype(np.float32) for i in pick] for c in range(2)]
    sizes = image_sizes or tuple(tuple(d.image_size) for d in pairs[frames[0]])
    cams = _rough_cameras(obj, uv, sizes)
    if cams is None:
        return None
    try:
        rms, *_, R, T, _, _ = cv2.stereoCalibrate(obj, uv[0], uv[1], *cams[0], *cams[1],
                                                  tuple(sizes[0]),
                                                  flags=cv2.CALIB_FIX_INTRINSIC)
    except cv2.error:
        return None
    if not np.isfinite(rms) or rms > 5.0:
        return None
    rvec = cv2.Rodrigues(R)[0].reshape(3)
    infos = np.stack([stereo_view_information(
        (obj_all[pairs[i][0].ids], obj_all[pairs[i][1].ids]),
        pairs[i][0].corners, cams, rvec, T.reshape(3))
        for i in frames])
    return [frames[k] for k in a_optimal_order(infos, n, scale_weights(*(K for K, _ in cams),
                                                                       T.reshape(3)))]


def camera_precision_order(board: Board, views: dict, n: int,
                           image_size: tuple[int, int]) -> list[int] | None:
    """One camera's :func:`precision_order`: the first ``n`` of ``views`` (``{frame:
    Corners}``) in the A-optimal order of its focal lengths and principal point
    (:func:`~rig.detection.view_design.camera_weights`), weighed with a camera estimated from
    :data:`DESIGN_VIEWS` of them; None where that fails."""
    frames = sorted(views)
    obj_all = board.object_points().astype(np.float64)
    pick = _spread_pick(frames)
    cams = _rough_cameras([obj_all[views[i].ids].astype(np.float32) for i in pick],
                          [[views[i].corners.astype(np.float32) for i in pick]], (image_size,))
    if cams is None:
        return None
    infos = np.stack([camera_view_information(obj_all[views[i].ids], views[i].corners,
                                              cams[0]) for i in frames])
    return [frames[k] for k in a_optimal_order(infos, n, camera_weights(cams[0][0]))]


def choose_views(board: Board, views: list, feats: np.ndarray, max_views: int,
                 choice: str = "design", image_sizes: tuple = ()) -> tuple[np.ndarray, str]:
    """Which of the usable ``views`` a calibration keeps (module doc).

    Parameters
    ----------
    board : Board
    views : list of StereoView or CameraView
        The usable views (:mod:`rig.detection.results`).
    feats : array, shape (V, F)
        Their :func:`selection_features` (for ``"spread"``, and where no camera can be
        estimated for the design).
    max_views : int
    choice : {"design", "spread"}
        :data:`VIEW_CHOICES`: the A-optimal design (:func:`precision_order` for a rig,
        :func:`camera_precision_order` for one camera), or ROS's coverage spread
        (:func:`select_views`).
    image_sizes : tuple of (int, int)
        Each camera's (left, right; or the one camera's).

    Returns
    -------
    keep : array of int
        Sorted indices into ``views``.
    how : str
        ``"design"``, ``"spread"`` (asked, or the design's fallback) or ``"all"``: a key of
        :data:`CHOICE_TEXT`.
    """
    if choice not in VIEW_CHOICES:
        raise ValueError(f"views: one of {', '.join(VIEW_CHOICES)}, got {choice!r}")
    if len(views) <= max_views:
        return np.arange(len(views)), "all"
    if choice == "design":
        at = {v.frame: k for k, v in enumerate(views)}
        if hasattr(views[0], "right"):
            order = precision_order(board, {v.frame: (Corners(v.ids, v.left),
                                                      Corners(v.ids, v.right))
                                            for v in views}, max_views, image_sizes)
        else:
            order = camera_precision_order(board, {v.frame: Corners(v.ids, v.corners)
                                                   for v in views}, max_views, image_sizes[0])
        if order is not None:
            return np.sort([at[f] for f in order]), "design"
    return select_views(feats, max_views), "spread"
