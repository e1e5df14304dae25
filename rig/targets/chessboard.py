"""Chessboards: the grid, its canonical order, partial views.

:func:`chessboard_corners` finds the grid, puts it in canonical order
(:mod:`rig.targets.detector`) and has every corner refined and checked
(:func:`rig.targets.saddles.verified_corners`): right or silent, corner by corner.

*Grid*: our own finder, :func:`rig.targets.grid.find_chessboard_grid` (X-corner candidates
from the Hessian, a grid grown from a seed by local prediction; see that module), or on
request ``cv2.findChessboardCorners`` (``"classic"``) or ``cv2.findChessboardCornersSB``
with ``NORMALIZE_IMAGE | ACCURACY`` (``"sb"``).  Only the grid (which corner is whose
neighbour) and rough positions are used.  :func:`rough_detection` is this step alone.  On
images at least :data:`~rig.targets.detection.HALF_SIZE_MIN_WIDTH` wide our finder looks at
half size first (a quarter of the pixels to filter) and takes that grid only when every
corner of the board is a candidate there; otherwise, and for small or cut-off boards, at
full size.  The corners are refined at full size from either, in windows sized from the
refined grid, so they do not depend on which.

Measured with ``tests/bench/bench_detect_accuracy.py``:

- The bench's 200 hard views (seed 0; 640×480, k1 = −0.3, 60–70° tilt, 13×12 board, blur,
  JPEG 75): our finder finds all 200, classic 55, SB 123; an OpenCV fallback would find no
  more views there and would cost SB's time on every frame without a board, so ``"auto"``
  has none.  Corner errors against the renderer's truth on these hard views: median
  0.0138 px.
- The fisheye hard views (``--lens fisheye``: 180° across 1280 px, boards centred up to 80°
  off-axis, 120 noisy views): median 0.0152 px, boards 60–80° off-axis 0.0171 px.  The
  largest errors left (≈ 0.2 px on either set) are mostly the renderer's: crops of the same
  noise-free corner rendered at 4 × 4 and at 8 × 8 samples a pixel differ by up to 0.15 px.
- The real udacity set (``../shared/data/udacity-camera-cal``, 9×6): all 20 views, where SB
  finds 18 and classic 17 (calibration RMS 0.83 px over its 18 nominal-size views, SB's
  0.92 px over 16), also ``calibration1`` and ``5``, whose last row of inner corners is
  just inside the image (those corners are dropped, their windows leaving the image).
- Of the corners of every board OpenCV's classic detector (+ ``cornerSubPix``) finds whole
  (``tests/bench/bench_detect_wide.py``), the verified corners are 913 of 918 on the udacity
  set, all 1512 and 1404 on the left and right images of the real fisheye pairs
  (``../shared/data/fisheye-stereo-960x600``), all on rendered 160°, 180° and 190° fisheyes
  (13×12 boards up to 80° off-axis; median 0.016 px from the truth, max 0.23 px), and every
  board OpenCV finds is found.  The 6 corners, on those sets, that lie more than 1 px from
  OpenCV's are ``cornerSubPix``'s errors (6–19 px off the saddle).
- OpenCV's 13 sample stereo pairs (``samples/data/left*.jpg``, ``right*.jpg``; 640×480,
  9×6): all 26 images, every pair; median distance to OpenCV's ``cornerSubPix`` (5×5
  window) corners 0.08 px.  ``cv2.stereoCalibrate`` with the sample's flags gives 0.4416 px
  RMS from our corners against 0.6050 px from the sample's own (``findChessboardCorners`` +
  ``cornerSubPix`` 11×11), whose window reaches past the board's outer corners (up to 4 px
  off there).  Stray X-like junctions just past a real board's border, and a second board
  in view (a monitor showing the camera's own live view), are the grid finder's step 4.

Partial views
-------------
Both OpenCV detectors need the whole grid of inner corners, so a view that cuts it is not
found.  Our grid finder needs it too by default (a sub-grid of a plain chessboard is
ambiguous by a shift), but being local it finds a row a few pixels from the border.  With
``DetectorSettings(partial_chessboard=True)`` (the one-camera path only) a grid cut along
one side, with at least 40 % of the corners, is returned with the ids of one rigid
placement on the board (:func:`_partial_labels`); on 6 hard views cut in half it gave each
corner its truth position, under a proper rigid motion of the lattice.  Smaller parts are
refused: there a sheared labelling (rows taken across the squares' diagonal) can occur,
which the edge-direction test of the grid finder also rejects.  A window reaching past the
image border breaks the symmetry, so such a corner is dropped rather than refined.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from rig.targets import grid as grid_finder
from rig.targets.boards import ChessBoard, parse_board
from rig.targets.detection import (
    COARSE_MIN_WIDTH,
    HALF_SIZE_MIN_WIDTH,
    Detection,
    DetectorSettings,
    settings_with,
    with_blur_check,
)
from rig.targets.image import as_gray, cross_z, sharpness
from rig.targets.saddles import MIN_CHESSBOARD_CORNERS, verified_corners
from rig.targets.sampling import bilinear_samples

__all__ = ["chessboard_corners", "rough_detection"]


def _grid_transforms(board: ChessBoard):
    """The index grids of the board's orientation-preserving re-orderings, (rows, cols) each.

    ``grid.reshape(-1, 2)[t.reshape(-1)]`` is the re-ordered grid for each ``t``: identity
    and the 180° turn, plus the two 90° turns of a square board.
    """
    idx = np.arange(board.rows * board.cols).reshape(board.rows, board.cols)
    out = [idx, idx[::-1, ::-1]]
    if board.rows == board.cols:
        t = idx.T[:, ::-1]  # a 90° turn, orientation preserved
        out += [t, t[::-1, ::-1]]
    return out


def _canonical_order(grid: np.ndarray, img: np.ndarray, board: ChessBoard) -> np.ndarray:
    """Permutation, shape (rows·cols,), putting a (rows, cols, 2) grid in canonical order.

    ``grid.reshape(-1, 2)[perm]`` is in the order of ``board.object_points()``
    (:mod:`rig.targets.detector`, canonical order).
    """
    rows, cols = board.rows, board.cols
    flat = grid.reshape(-1, 2)
    base = np.arange(rows * cols).reshape(rows, cols)
    e_c = (grid[:, -1] - grid[:, 0]).mean(axis=0)
    e_r = (grid[-1] - grid[0]).mean(axis=0)
    if cross_z(e_c, e_r) < 0:  # mirrored: the printed side is seen, so flip the rows
        base = base[::-1]
    candidates = [base.reshape(-1)[t.reshape(-1)] for t in _grid_transforms(board)]
    if (cols + rows) % 2 == 1 and rows != cols:
        g = flat[candidates[0]].reshape(rows, cols, 2)
        # Colour of the 4 corner squares: black at (-1,-1) for the right order.  Their
        # centres are extrapolated half a square outwards from each grid corner with the
        # local grid steps there (no homography fit needed to sample a colour).
        outer_rc = ((0, 0, -1, -1), (0, cols - 1, -1, 1), (rows - 1, 0, 1, -1),
                    (rows - 1, cols - 1, 1, 1))
        # Predicted sign (+1 white) at each outer square for the current order.
        parity = np.array([-1 + -1, (cols - 1) + -1, -1 + (rows - 1), cols + rows - 2])
        pred_white = np.where(parity % 2 == 0, -1.0, 1.0)
        offs = np.array([[dx, dy] for dx in (-0.2, 0.0, 0.2) for dy in (-0.2, 0.0, 0.2)])
        ph = []
        for r, c, sr, sc in outer_rc:
            step_c = (g[r, c] - g[r, c - sc]) if 0 <= c - sc < cols else 0.0
            step_r = (g[r, c] - g[r - sr, c]) if 0 <= r - sr < rows else 0.0
            centre = g[r, c] + 0.5 * step_c + 0.5 * step_r
            ph.append(centre + offs[:, :1] * step_c + offs[:, 1:] * step_r)
        ph = np.array(ph)
        h, w = img.shape
        inside = np.all((ph >= 0) & (ph <= [w - 1, h - 1]), axis=(1, 2))
        if inside.sum() >= 2:
            vals = bilinear_samples(img, ph).mean(axis=1)
            vals = vals - vals[inside].mean()
            score = float(np.sum((vals * pred_white)[inside]))
            if abs(score) > 1.0:
                return candidates[0] if score > 0 else candidates[1]
    # Direction rule: board x axis closest to image +u.
    best, best_cos = candidates[0], -2.0
    for perm in candidates:
        g = flat[perm].reshape(rows, cols, 2)
        v = (g[:, -1] - g[:, 0]).mean(axis=0)
        c = v[0] / (np.linalg.norm(v) + 1e-12)
        if c > best_cos + 1e-9:
            best, best_cos = perm, c
    return best


def _initial_chessboard(img: np.ndarray, board: ChessBoard, settings: DetectorSettings):
    """Rough corners of a grid finder, shape (rows, cols, 2) in grid order, or (None, why).

    With ``settings.partial_chessboard`` our finder may return a smaller grid (r, c, 2).
    """
    size = (board.cols, board.rows)
    if settings.chessboard_method in ("auto", "grid"):
        min_width = COARSE_MIN_WIDTH if settings.coarse_first else HALF_SIZE_MIN_WIDTH
        if img.shape[1] >= min_width:
            # At half size first (a quarter of the filters' pixels, fewer candidates of
            # texture and noise), taken only when every corner of the board is found there:
            # a grid with holes, a cut-off or a small board is searched at full size.  The
            # corners are refined and checked at full size either way, in windows sized
            # from the refined grid (not from where the finder put them).
            grid, _ = grid_finder.find_chessboard_grid(cv2.pyrDown(img), board.cols,
                                                       board.rows,
                                                       whole=not settings.coarse_first)
            if grid is not None:  # pyrDown's pixel u is centred on the image's 2u
                return 2.0 * grid, ""
        grid, why = grid_finder.find_chessboard_grid(img, board.cols, board.rows,
                                                     partial=settings.partial_chessboard)
        if grid is not None:
            return grid, ""
        return None, f"no {board.size_text} chessboard found ({why})"
    if settings.chessboard_method == "classic":
        ok, c = cv2.findChessboardCorners(
            img, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            | cv2.CALIB_CB_FAST_CHECK)
        if ok and c is not None and len(c) == board.n_points:
            return c.reshape(board.rows, board.cols, 2).astype(np.float64), ""
    if settings.chessboard_method in ("auto", "sb"):
        # ACCURACY (an upsampled pass) finds small, steep boards that EXHAUSTIVE misses, at
        # less than half its time.
        ok, c = cv2.findChessboardCornersSB(
            img, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY)
        if ok and c is not None and len(c) == board.n_points:
            return c.reshape(board.rows, board.cols, 2).astype(np.float64), ""
    return None, f"no {board.size_text} chessboard found"


def _partial_labels(grid: np.ndarray, board: ChessBoard):
    """A grid smaller than the board, turned to fit it, and ids for its corners.

    The labelling puts the grid's first corner on the board's corner 0, unmirrored (the
    printed side is seen, :mod:`rig.targets.detector`) and, of the turns that fit, with the
    board's x axis closest to the image's +u.  It is one of the placements of the sub-grid
    on the board (which one is not known: a plain chessboard's part does not tell): right
    for one camera, whose every view has its own pose, but not for two that must agree.

    Parameters
    ----------
    grid : array, shape (r, c, 2 + k)
        Pixels (then any ``k`` values per place, turned with them), with ``r ≤ rows,
        c ≤ cols`` or ``r ≤ cols, c ≤ rows``.

    Returns
    -------
    grid : array, shape (r', c', 2 + k)
        Turned, ``r' ≤ rows`` and ``c' ≤ cols``.
    ids : array of int, shape (r', c')
        Indices into ``board.object_points()``.
    """
    xy = grid[..., :2]
    if cross_z((xy[:, -1] - xy[:, 0]).mean(axis=0), (xy[-1] - xy[0]).mean(axis=0)) < 0:
        grid = grid[::-1]
    quarter = grid.transpose(1, 0, 2)[:, ::-1]  # a 90° turn, orientation preserved
    turns = [g for g in (grid, grid[::-1, ::-1], quarter, quarter[::-1, ::-1])
             if g.shape[0] <= board.rows and g.shape[1] <= board.cols]

    def cos_u(g):  # cosine between the board's x axis in the image and +u
        v = (g[:, -1, :2] - g[:, 0, :2]).mean(axis=0)
        return v[0] / (np.linalg.norm(v) + 1e-12)

    best = max(turns, key=cos_u)
    r, c = best.shape[:2]
    ids = np.arange(r)[:, None] * board.cols + np.arange(c)[None, :]
    return np.ascontiguousarray(best), ids.astype(np.int64)


def chessboard_corners(img: np.ndarray, board: ChessBoard, settings: DetectorSettings,
                       start: np.ndarray | None = None):
    """Verified corners of a chessboard: ``(corners (M, 2), ids (M,), dropped, reason)``.

    ``dropped`` lists ``(id, why)`` of the corners that failed a check
    (:mod:`rig.targets.saddles`).
    ``start`` (every corner, in the order of ``board.object_points()``) stands in for the
    grid finder's.
    """
    if start is not None:  # canonical order is grid order: ids are row-major
        grid0 = np.array(start, dtype=np.float64).reshape(board.rows, board.cols, 2)
        perm = ids = np.arange(board.n_points, dtype=np.int64)
        unseen = np.zeros(grid0.shape[:2], bool)
    elif (found := _initial_chessboard(img, board, settings))[0] is None:
        return None, None, [], found[1]
    elif (grid0 := found[0]).shape[:2] == (board.rows, board.cols):
        perm = _canonical_order(grid0, img, board)
        ids = np.arange(board.n_points, dtype=np.int64)
        unseen = np.zeros(grid0.shape[:2], bool)
    else:
        # A partial grid's places past the image edge: the checks need them as neighbours
        # (their predictions), but no corner of theirs is returned.
        unseen = np.isnan(grid0[..., 0])
        filled = grid_finder.filled_grid(grid0)
        turned, labels = _partial_labels(np.dstack([filled, unseen]), board)
        grid0, unseen = turned[..., :2], turned[..., 2] > 0.5
        perm = np.argsort(labels.reshape(-1))
        ids = labels.reshape(-1)[perm]
    uv, why = verified_corners(img, np.ascontiguousarray(grid0))
    why[unseen] = "no X-corner found there (partial view)"
    uv, why = uv.reshape(-1, 2)[perm], why.reshape(-1)[perm]
    keep = why == ""
    dropped = [(int(i), str(w)) for i, w in zip(ids[~keep], why[~keep], strict=True)]
    if keep.sum() < MIN_CHESSBOARD_CORNERS:
        return None, None, dropped, (
            f"only {int(keep.sum())} of the {board.n_points} corners of the "
            f"{board.size_text} chessboard passed the checks (need "
            f"{MIN_CHESSBOARD_CORNERS}); first dropped: {dropped[0][1]}")
    return uv[keep], ids[keep], dropped, ""


def rough_detection(image_gray: np.ndarray, board: ChessBoard | str,
                    settings: DetectorSettings | None = None, **options) -> Detection:
    """The grid finder's corners of a whole chessboard, not refined and not checked.

    The grid step of :func:`rig.targets.detect` alone (module doc): the corners, in canonical
    order, lie within about a pixel of the verified ones (at half size with
    ``settings.coarse_first``), which is enough to choose views by where the board is
    (:mod:`rig.detection.prescreen`); ``detect(img, board, settings, start=rough.corners)`` then
    refines and checks them as :func:`rig.targets.detect` would its own (the windows are
    sized from the refined grid, :func:`rig.targets.saddles.verified_corners`, so the corners
    do not depend on the start).  The blur check is made on them.  Only for a chessboard
    and the grid finder (``chessboard_method`` ``"auto"`` or ``"grid"``); a partial grid
    counts as not found.

    Returns
    -------
    Detection
        ``found`` with every corner (``ids`` ``0 … n - 1``), or not with the finder's reason.
    """
    board = parse_board(board)
    settings = settings_with(settings, options)
    if not isinstance(board, ChessBoard) or settings.chessboard_method not in ("auto", "grid"):
        raise ValueError(f"rough_detection needs a chessboard and the grid finder, not "
                         f"{board.spec} with chessboard_method={settings.chessboard_method!r}")
    img = as_gray(image_gray)
    size = (img.shape[1], img.shape[0])
    grid0, reason = _initial_chessboard(img, board, replace(settings, partial_chessboard=False))
    if grid0 is None or grid0.shape[:2] != (board.rows, board.cols):
        return Detection(found=False, reason=reason or f"no {board.size_text} chessboard "
                         "found (only part of it)", sharpness=sharpness(img), image_size=size)
    corners = grid0.reshape(-1, 2)[_canonical_order(grid0, img, board)]
    det = Detection(corners=corners, ids=np.arange(board.n_points, dtype=np.int64),
                    found=True, sharpness=sharpness(img, corners), image_size=size)
    return with_blur_check(det, settings.blur_threshold)
