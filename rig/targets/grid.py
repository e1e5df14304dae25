"""Our own chessboard grid finder: X-corner candidates, then a grid grown from a seed.

:func:`find_chessboard_grid` returns the rough inner corners of a chessboard in grid order,
shape ``(rows, cols, 2)``, for :func:`rig.targets.saddles.verified_corners` to refine and
check; it does not fix which corner is corner 0 (:mod:`rig.targets.detector` does, from the
colours and the axes).  It is local, so it follows strong distortion, steep tilt and
fisheye curvature, and it is fast: a few cv2 filters over the image, then compiled loops
over a few hundred candidates (:mod:`rig.targets.kernels`).  :mod:`rig.targets.chessboard`
runs it on the image at half size first and takes that grid only when it holds every
corner of the board.

1. *Candidates* (:func:`saddle_candidates`): at an X-junction the Hessian of the
   (Gaussian-smoothed) image is indefinite, ``det H = Ixx Iyy − Ixy² < 0`` (Chen & Zhang,
   "A new sub-pixel detector for X-corners in camera calibration targets", 2005); its
   local maxima of ``−det H`` above a fraction of the strong ones are candidates, placed
   at the saddle point of the local quadratic (``x − H⁻¹ ∇I``).  A candidate is kept if
   the smoothed image on a ring around it changes sign (about its mean) exactly 4 times
   and is point symmetric (an X, not the L where the pattern meets its margin, nor an edge
   or a blob).  The 4 crossings give the two edges through the junction, and so the two
   grid directions (a chessboard's edges are its grid lines); the Hessian's directions of
   zero curvature, which are the edges only when they are orthogonal, were 20–40° off on
   steep views.  The eigenvector of ``H``'s positive eigenvalue is along the diagonal of
   the two bright squares (the polarity, which alternates between grid neighbours).
2. *Seed* (:func:`_arms`): a candidate with a neighbour on both sides of both of its edge
   directions, at consistent distances, and the corner diagonal to two of them.
3. *Growth* (:func:`grow_grid`): every empty grid place next to found ones is predicted
   from them: along a row or column from the last three, ``z₀ = z₁ + (z₁ − z₂)² / (z₂ −
   z₃)`` in complex pixels (the step turns and shrinks as the previous one did: this
   follows perspective foreshortening and lens curvature), else linearly from two, or as
   the fourth corner of a parallelogram.  The nearest unused candidate within
   ``GROW_TOLERANCE`` grid steps of the prediction (along each local grid direction),
   whose edges are along the grid steps and whose polarity is the place's, is taken; all
   places of a wavefront at once, until none is added.
4. *Identity*: growth may run up to ``OVERSHOOT`` lines past the board's size, and the
   grown grid is cropped to the window of the board's size that holds most of its corners
   (:func:`_board_window`): real boards have stray X-like junctions just past their
   border.  A line outside that window with ``MAX_STRAY_FILL`` of its places found makes
   it a larger pattern, which is refused.  The grid must then span exactly the board's
   ``cols × rows`` (either way round) with at least ``MIN_FILL`` of its places found; the
   missing ones are filled with their prediction (the refinement and checks then keep or
   drop them).  A grid smaller than the board is a partial view, ambiguous for a plain
   chessboard by a shift (:mod:`rig.targets.chessboard`, partial views), and is returned only
   on request (``partial=True``); a larger one is not this board.  ``MAX_SEEDS`` seeds
   are grown even after a board is found, and of several boards in view (a monitor
   showing the camera's own live view, a poster) the largest complete one in the image
   is returned.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from rig.targets import kernels
from rig.targets.scratch import scratch

__all__ = ["filled_grid", "find_chessboard_grid", "grow_grid", "saddle_candidates"]

#: Smoothing (pixels) before the Hessian: small, since an X-junction looks the same at
#: every scale near its centre and the far rows of a steep board are a few pixels apart.
HESSIAN_SIGMA = 1.0

#: A candidate's ``−det H`` must reach this fraction of the board's typical corner (the
#: median of the strongest ``n_points`` maxima).
MIN_RELATIVE_RESPONSE = 0.05

#: Radius (pixels) and number of samples of the ring of the X check.
RING_RADIUS = 3.0
RING_SAMPLES = 32

#: Least correlation between the ring and its half-turn (point symmetry of an X).
MIN_RING_SYMMETRY = 0.3

#: Largest angle (degrees) between an edge direction and the way to a seed neighbour.
ARM_ANGLE = 25.0

#: Radius of acceptance around a predicted corner, in grid steps along each local grid
#: direction.
GROW_TOLERANCE = 0.35

#: Least fraction of the board's corners found for a grid to be returned.
MIN_FILL = 0.8

#: ... and of the places of a partial grid's box (``partial=True``).
MIN_PARTIAL_FILL = 0.5

#: Seeds tried before giving up.
MAX_SEEDS = 6

#: Lines (rows or columns) a grid may grow past the board's size before growth stops.  A
#: real board's border often holds an X-like junction or two next to its outer corners (the
#: outer squares against a dark background, a hand, a frame): measured on OpenCV's sample
#: pairs, such a candidate grew 6 of the 26 grids a row too large, where stopping at the
#: board's size cut off the rest of the board.  The grid is cropped to the board
#: (:func:`_board_window`).
OVERSHOOT = 2

#: A line beyond the board's window with at least this fraction of its places found makes
#: the grid a larger pattern (another board, a tiled floor), not this board with a few
#: stray candidates at its border.
MAX_STRAY_FILL = 0.5


def saddle_candidates(img: np.ndarray, n_expected: int = 50):
    """X-junction candidates of a grey image (module doc, step 1).

    Parameters
    ----------
    img : array, shape (H, W), uint8
    n_expected : int
        About how many X-junctions the board has (sets the response threshold).

    Returns
    -------
    pts : array, shape (n, 2)
        Sub-pixel candidate positions (pixels, float64).
    dirs : array, shape (n, 2, 2)
        The two unit edge directions at each candidate.
    response : array, shape (n,)
        ``−det H`` at the candidate.
    bright : array, shape (n, 2)
        Unit direction of positive curvature: the diagonal through the two bright squares.
    """
    h, w = img.shape
    # Full-frame work arrays reused from frame to frame (rig.targets.scratch): ``dil``
    # first holds the image as float, then ``Ixx Iyy``, then the dilated response.
    g, dil = scratch("grid.g", (h, w)), scratch("grid.dil", (h, w))
    np.copyto(dil, img)
    cv2.GaussianBlur(dil, (0, 0), HESSIAN_SIGMA, dst=g)
    # Sobel 3×3 second derivatives are all 4× the derivative: ratios are unaffected.
    ixx = cv2.Sobel(g, cv2.CV_32F, 2, 0, ksize=3, dst=scratch("grid.ixx", (h, w)))
    iyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, ksize=3, dst=scratch("grid.iyy", (h, w)))
    ixy = cv2.Sobel(g, cv2.CV_32F, 1, 1, ksize=3, dst=scratch("grid.ixy", (h, w)))
    resp = np.multiply(ixy, ixy, out=scratch("grid.resp", (h, w)))
    resp -= np.multiply(ixx, iyy, out=dil)  # −det H
    edge = int(np.ceil(RING_RADIUS)) + 2
    cv2.dilate(resp, np.ones((5, 5), np.uint8), dst=dil)
    # Local maxima (the response equals its dilation there) above 0, away from the border;
    # cv2.findNonZero lists them row by row, as np.nonzero would.
    peak = cv2.compare(resp, dil, cv2.CMP_GE, dst=scratch("grid.peak", (h, w), np.uint8))
    pos = cv2.compare(resp, 0.0, cv2.CMP_GT, dst=scratch("grid.pos", (h, w), np.uint8))
    cv2.bitwise_and(peak, pos, dst=peak)
    inner = cv2.findNonZero(peak[edge:h - edge, edge:w - edge])
    inner = np.zeros((0, 2), np.int64) if inner is None else inner.reshape(-1, 2) + edge
    # The whole-frame filters are OpenCV's (vectorised, 10x numba's loops over pixels);
    # the peaks' threshold, saddle points and ring test, candidate by candidate, compiled
    # (rig.targets.kernels).
    xs, ys = inner[:, 0], inner[:, 1]
    r = resp[ys, xs]
    if len(r) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros((0, 2))
    k = min(len(r), max(n_expected, 4))
    typical = float(np.median(np.partition(r, len(r) - k)[len(r) - k:]))
    keep = r >= MIN_RELATIVE_RESPONSE * typical
    return kernels.x_candidates(g, ixx, ixy, iyy, np.ascontiguousarray(xs[keep], np.int64),
                                np.ascontiguousarray(ys[keep], np.int64),
                                r[keep].astype(np.float64), RING_RADIUS, RING_SAMPLES,
                                MIN_RING_SYMMETRY)


def _arms(pts: np.ndarray, dirs: np.ndarray, k: int = 12):
    """Nearest neighbour of each candidate on each side of each edge direction, among its
    ``k − 1`` nearest others, within ``ARM_ANGLE`` of it (compiled:
    :func:`rig.targets.kernels.arms`).

    Returns
    -------
    arms : array of int, shape (n, 4)
        Indices of the neighbours along ``+d1, −d1, +d2, −d2`` (−1: none).
    """
    return kernels.arms(np.ascontiguousarray(pts, np.float64), np.argsort(pts[:, 0]),
                        np.ascontiguousarray(dirs, np.float64), k, _COS_ARM)


_COS_ARM = np.cos(np.deg2rad(ARM_ANGLE))


def _predictions(z: np.ndarray, pi: np.ndarray, pj: np.ndarray):
    """Predicted positions and local grid steps of places (module doc, step 3).

    Every way of predicting a place from its found neighbours: along a row or column from
    the last three (``z₁ + (z₁ − z₂)² / (z₂ − z₃)``, averaged over the lines that have
    them), else the mean of the linear ones (``2 z₁ − z₂``, the midpoint of the places
    before and after, the parallelograms' fourth corners ``z_a + z_b − z_c``); the grid
    steps along ``j`` and ``i`` the mean of the differences of found neighbours along
    each.  Compiled (:func:`rig.targets.kernels.predictions`).

    Parameters
    ----------
    z : array of complex, shape (h, w)
        The grid (NaN: no corner there).
    pi, pj : array of int, shape (m,)
        Places to predict.

    Returns
    -------
    pred : array of complex, shape (m,)
        Predicted position ``u + i v``.
    e_j, e_i : arrays of complex, shape (m,)
        The grid steps there along ``j`` and ``i`` (from the found neighbours).
    All NaN where they cannot be made.
    """
    return kernels.predictions(np.ascontiguousarray(z, dtype=complex),
                               np.asarray(pi, np.int64), np.asarray(pj, np.int64))


def grow_grid(pts: np.ndarray, dirs: np.ndarray, bright: np.ndarray, seed_places: dict,
              size: int, max_extent: tuple[int, int]):
    """Grow a grid of candidates from seed places (module doc, step 3).

    A candidate is taken for a place if its offset from the prediction is at most
    ``GROW_TOLERANCE`` of a grid step along each of the local grid directions, its edge
    directions are along those grid steps, and its polarity (bright diagonal) is that of
    the place's parity.

    Parameters
    ----------
    pts : array, shape (n, 2)
        Candidates.
    dirs, bright : arrays, shape (n, 2, 2) and (n, 2)
        Their edge directions and bright diagonals (:func:`saddle_candidates`).
    seed_places : dict
        ``{(i, j): candidate index}`` of the seed, ``(0, 0)`` among them.
    size : int
        Side of the square work grid (places); the seed is put at its centre.
    max_extent : (int, int)
        The grown grid may not span more places than this along either axis, in the
        order ``(larger, smaller)`` of the board's sides (growth stops there).

    Returns
    -------
    ids : array of int, shape (size, size)
        Candidate index at each place, −1 where none.
    z : array of complex, shape (size, size)
        Positions ``u + i v`` (NaN where none).
    """
    seed = np.array([(i, j, k) for (i, j), k in seed_places.items() if (i, j) == (0, 0)]
                    + [(i, j, k) for (i, j), k in seed_places.items() if (i, j) != (0, 0)],
                    dtype=np.int64)
    return kernels.grow(np.ascontiguousarray(pts, np.float64), np.argsort(pts[:, 0]),
                        np.ascontiguousarray(dirs, np.float64),
                        np.ascontiguousarray(bright, np.float64), seed[:, 0], seed[:, 1],
                        seed[:, 2], size, max_extent[0], max_extent[1], GROW_TOLERANCE,
                        _COS_ARM)


def _armed(arms: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Candidates (n,) bool with all four arms, each pair of opposite ones within a factor 2
    of each other in length: :func:`_seed`'s first checks, for every candidate at once."""
    ok = np.all(arms >= 0, axis=1)
    d = np.linalg.norm(pts[np.where(ok[:, None], arms, 0)] - pts[:, None], axis=-1)  # (n, 4)
    for e in (0, 2):
        lo, hi = np.minimum(d[:, e], d[:, e + 1]), np.maximum(d[:, e], d[:, e + 1])
        ok &= ~(hi > 2 * lo)
    return ok


def _seed(i: int, arms: np.ndarray, pts: np.ndarray, tree: cKDTree):
    """Seed places ``{(i, j): index}`` around candidate ``i``, or None (module doc, step 2)."""
    a = arms[i]
    if np.any(a < 0):
        return None
    d = np.linalg.norm(pts[a] - pts[i], axis=1)
    if max(d[0], d[1]) > 2 * min(d[0], d[1]) or max(d[2], d[3]) > 2 * min(d[2], d[3]):
        return None
    places = {(0, 0): i, (0, 1): a[0], (0, -1): a[1], (1, 0): a[2], (-1, 0): a[3]}
    if len(set(places.values())) != 5:
        return None
    # The corner diagonal to (0, 1) and (1, 0) closes a square of the lattice.
    for (si, sj), (ka, kb) in (((1, 1), (a[0], a[2])), ((-1, -1), (a[1], a[3])),
                               ((1, -1), (a[1], a[2])), ((-1, 1), (a[0], a[3]))):
        q = pts[ka] + pts[kb] - pts[i]
        dq, kq = tree.query(q)
        if dq <= GROW_TOLERANCE * min(d) and kq not in places.values():
            places[(si, sj)] = int(kq)
            return places
    return None


def find_chessboard_grid(img: np.ndarray, cols: int, rows: int, partial: bool = False,
                         whole: bool = False):
    """Rough inner corners of a ``cols × rows`` chessboard, in grid order (module doc).

    Parameters
    ----------
    img : array, shape (H, W), uint8
    cols, rows : int
        Inner corners along the board's x and y axes.
    partial : bool
        Also return a grid smaller than the board (a board cut off by the image edge) that
        spans it along one side and holds at least 40 % of its corners.  Which part of the
        board it is, is not known.

    Returns
    -------
    grid : array, shape (rows, cols, 2), or None
        Corner pixels; the order along each axis (and so corner 0) is not fixed.  With
        ``partial``, shape ``(r, c, 2)`` with ``r ≤ rows`` and ``c ≤ cols`` (or, when only
        that fits, ``r ≤ cols`` and ``c ≤ rows``), NaN at the places no corner was found.
    whole : bool
        Return only a grid whose every place holds a candidate (none filled with its
        prediction): the test of :mod:`rig.targets.chessboard`'s search at half size.
    reason : str
        Why no grid was returned (empty when one was).
    """
    n_points = cols * rows
    pts, dirs, resp, bright = saddle_candidates(img, n_expected=n_points)
    if len(pts) < (9 if partial else max(8, int(MIN_FILL * n_points))):
        return None, f"only {len(pts)} X-corner candidates"
    tree = cKDTree(pts)
    arms = _arms(pts, dirs)
    big, small = max(cols, rows), min(cols, rows)
    size = 2 * big + 1
    tried = np.zeros(len(pts), bool)
    reason = "no seed of 3 × 3 corners"
    armed = _armed(arms, pts)
    grids = []  # (complete, extent, grid)
    n_seeds = 0
    for i in np.argsort(-resp):
        if n_seeds >= MAX_SEEDS:
            break
        if tried[i] or not armed[i]:
            continue
        seed = _seed(int(i), arms, pts, tree)
        if seed is None:
            continue
        n_seeds += 1
        ids, z = grow_grid(pts, dirs, bright, seed, size,
                           (big + OVERSHOOT, small + OVERSHOOT))
        tried[ids[ids >= 0]] = True
        out, why = _grid_of_board(ids, z, rows, cols, partial, whole)
        if out is None:
            reason = why
            continue
        complete = bool(np.isfinite(out).all())
        grids.append((complete, float(np.ptp(out[np.isfinite(out[..., 0])], axis=0).prod()),
                      out))
    if not grids:
        return None, reason
    # Several boards (a monitor showing the camera's own view, a poster): the nearest,
    # the largest complete one in the image, is the one being waved at the camera.
    return max(grids, key=lambda t: t[:2])[2], ""


def _grid_of_board(ids: np.ndarray, z: np.ndarray, rows: int, cols: int, partial: bool,
                   whole: bool = False):
    """The board's grid ``(rows, cols, 2)`` (or a partial one) of a grown grid, or (None, why).

    Steps 4 of the module doc: the grown grid's box is cropped to the board's window, must
    span the board (or, with ``partial``, one whole side of it and 40 % of its corners) and
    be ``MIN_FILL`` (``MIN_PARTIAL_FILL``) found; its holes are filled with predictions,
    except where a partial view's places are past the image edge (NaN).
    """
    n_points = rows * cols
    r_used = np.nonzero((ids >= 0).any(axis=1))[0]
    c_used = np.nonzero((ids >= 0).any(axis=0))[0]
    sub = z[r_used[0]:r_used[-1] + 1, c_used[0]:c_used[-1] + 1]
    shape = sub.shape
    sub, why = _board_window(sub, rows, cols)
    if sub is None:
        return None, why
    if sub.shape == (cols, rows) and cols != rows:
        sub = sub.T
    found = np.isfinite(sub)
    fits = sub.shape[0] <= rows and sub.shape[1] <= cols
    if not fits and sub.shape[0] <= cols and sub.shape[1] <= rows:
        sub, found, fits = sub.T, found.T, True
    # A partial grid must still span the whole board one way (cut along one side) and
    # hold 40 % of its corners: small parts are where a sheared labelling was seen.
    one_side = sub.shape[0] == rows or sub.shape[1] == cols
    smaller = (fits and sub.shape != (rows, cols) and one_side
               and found.sum() >= 0.4 * n_points)
    if sub.shape != (rows, cols) and not (partial and smaller):
        return None, _spans(shape, rows, cols)
    # A cut-off board's grid has the image border across its box, not along it.
    need = sub.size if whole else (MIN_PARTIAL_FILL if smaller else MIN_FILL) * sub.size
    if found.sum() < need:
        return None, f"the grid has only {int(found.sum())} of {sub.size} corners"
    sub = _filled(sub)
    if sub is None:
        return None, "the grid has holes that cannot be predicted"
    out = np.stack([sub.real, sub.imag], axis=-1)
    if smaller:  # only what was seen: the filled places are guesses past the edge
        out[~found] = np.nan
    return out, ""


def _board_window(sub: np.ndarray, rows: int, cols: int):
    """The board's window of a grown grid (either way round), or (None, why).

    ``sub`` (complex, NaN where no corner was found) is the grown grid's bounding box.  A
    box no larger than the board is returned as it is.  Otherwise the window of the board's
    size (or of the box's, along a side where the box is the smaller) that holds the most
    found places is taken.  The box is refused if a line of it outside that window holds
    ``MAX_STRAY_FILL`` of a line's places (a pattern larger than the board), or if another
    window holds as many (which one is the board is then not known).
    """
    h, w = sub.shape
    if (h <= rows and w <= cols) or (h <= cols and w <= rows):
        return sub, ""
    larger = _spans(sub.shape, rows, cols)
    found = np.isfinite(sub).astype(np.int64)
    integral = np.pad(found.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    windows = []  # (count, i, j, r, c)
    for r, c in {(min(rows, h), min(cols, w)), (min(cols, h), min(rows, w))}:
        n = integral[r:, c:] - integral[:-r, c:] - integral[r:, :-c] + integral[:-r, :-c]
        windows += [(int(n[i, j]), i, j, r, c) for i, j in np.ndindex(*n.shape)]
    windows.sort(key=lambda t: -t[0])
    n_best, i, j, r, c = windows[0]
    if len(windows) > 1 and windows[1][0] == n_best:
        return None, larger + " (which part is the board is ambiguous)"
    outside = found.copy()
    outside[i:i + r, j:j + c] = 0
    if (outside[:, j:j + c].sum(axis=1).max() >= MAX_STRAY_FILL * c
            or outside[i:i + r].sum(axis=0).max() >= MAX_STRAY_FILL * r):
        return None, larger
    return sub[i:i + r, j:j + c], ""


def _spans(shape: tuple[int, int], rows: int, cols: int) -> str:
    """Why a grown grid of ``shape`` (its box) is not the ``rows × cols`` board."""
    return (f"the grid grown from the best seed spans {shape[0]} × {shape[1]} corners, not "
            f"{rows} × {cols}")


def filled_grid(grid: np.ndarray):
    """A grid ``(r, c, 2)`` with its NaN places set to their predictions (module doc), or None.
    """
    z = _filled(grid[..., 0] + 1j * grid[..., 1])
    return None if z is None else np.stack([z.real, z.imag], axis=-1)


def _filled(z: np.ndarray):
    """``z`` with its empty places set to their predictions (several passes), or None."""
    z = np.array(z, dtype=complex)
    for _ in range(z.size):
        hi, hj = np.nonzero(~np.isfinite(z))
        if len(hi) == 0:
            return z
        pred, _, _ = _predictions(z, hi, hj)
        fill = np.isfinite(pred)
        if not fill.any():
            return None
        z[hi[fill], hj[fill]] = pred[fill]
    return None
