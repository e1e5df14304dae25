"""Chessboard corners, right or silent: refinement by point symmetry, the checks, curvature.

:func:`verified_corners` takes a grid finder's rough corners (:mod:`rig.targets.chessboard`)
and returns every corner refined, with the reason each dropped one failed:

1. *Refinement* (:func:`symmetric_corners`): each corner is the centre of point symmetry of
   the image in a disc of radius :data:`SYMMETRY_RADIUS` (0.5) × the distance to its
   nearest of 8 grid neighbours (at most :data:`MAX_SYMMETRY_RADIUS`, 12 px, and inside the
   image), by Gauss–Newton.  The windows are sized again from the refined grid, so a corner
   does not depend on where the finder put it (within 0.003 px from a start 0.4 px off, or
   between a search at full and at half size).
2. *Checks*, the first failed one is the reason a corner is dropped: its window fits in the
   image; the window has a saddle's contrast (≥ 0.35 × the board's median); the symmetry
   residual is ≤ 0.35 of that contrast (a saddle fit of quality); the last Gauss–Newton
   step is ≤ 0.01 px (converged); it moved ≤ 0.35 × the neighbour distance from the grid's
   corner (did not slide to another saddle); and it lies within ``max(0.25 px, 0.03 ×
   neighbour distance)`` of the prediction of a smooth local map of its verified grid
   neighbours (:func:`neighbour_residuals`), widened by the noise that prediction carries
   over an interior corner's (its *gain*, :func:`local_grid_maps`: along the border and at
   the board's outer corners the prediction is an extrapolation); the worst outlier is
   dropped first, then the rest looked at again.  A board with fewer than
   :data:`MIN_CHESSBOARD_CORNERS` (8) verified corners is not found.
3. *Curvature* (:func:`curvature_bias`): where the grid's image bends (lens distortion, a
   fisheye far off-axis) the window is not point symmetric and the fit settles about a
   third of the edges' sagitta off the corner; the bend is known from the smooth local map
   of the verified neighbours, so each verified corner is moved back by the offset it
   predicts.

Why these rules (``tests/bench/bench_detect_accuracy.py``'s hard views: 640×480,
k1 = −0.3, 60–70° tilt, 13×12 board, blur, JPEG 75; and the real wide-lens set of
``../shared/data/udacity-camera-cal``):

- *A window per corner, from its own spacing*: one window for the whole board, set by a
  steep board's far rows, is too small for its near rows.  Below about half the spacing
  only: at 0.55 × a square window (``cv2.cornerSubPix``'s) reaches the neighbours' saddles
  (corners pulled by up to 11 px), at 0.25 × it has too few pixels (median 0.08 px, 1 %
  beyond 0.5 px).
- *Point symmetry, not cornerSubPix*: at its best (0.45 × the spacing) cornerSubPix gives a
  median 0.043 px on the hard views where the point-symmetry fit from the same starts gives
  0.014 px: it weighs every pixel of a disc, needs no right angle between the edges (a
  steep, distorted view has none) and any point-symmetric blur leaves it unbiased.  JPEG's
  8 × 8 blocks are not point symmetric about a corner; averaged over the disc they act as
  noise.
- *The move and neighbour checks*: the SB detector's corners (ACCURACY) are off by a median
  0.15 px with outliers of up to 22 px (1338 of 19188 corners beyond 0.5 px on 200 hard
  views); a refinement cannot pull back a corner several pixels off, and a Gauss–Newton run
  may stall off the corner from a rough start.  These two checks drop such corners.
- *The neighbour tolerance's part that grows with the spacing*: on the real udacity images
  (squares of 40–120 px) the refined corners agree with cornerSubPix's to 0.06 px (median),
  yet they lie 0.4 px (median), up to 3.5 px, off a smooth map of their neighbours (print
  and flatness errors of the sheet), most at a curled border: of the corners the classic
  detector also finds (within 0.3 px), the worst interior one is 2.9 % of the spacing off.
  Corners the refinement put wrong (over 0.5 px from the truth, ``bench_detect_accuracy``'s
  hard views with this check off) were 1.8× to 94× (median 36×) the old 2 % tolerance
  off.  3 % keeps 913 of the 918 corners of the udacity boards OpenCV's classic detector
  finds whole (2 % kept 894).
- *The gain*: a fixed tolerance dropped the outer corners first — 46 of the 216 outer
  corners of the real fisheye pairs, each within 0.3 px of ``cornerSubPix``'s, against none
  of its interior ones: their prediction, one step outside its neighbours, carries 3.8×
  an interior corner's noise (the cubic of the 5 × 5 neighbourhood; ``tests/bench/
  bench_detect_wide.py`` measures the kept share per set).
- *Curvature*: on noise-free fisheye boards 55–75° off-axis the point-symmetry fit alone is
  off by a median 0.022 px, 0.012 px once the offset is taken back.  The grid's curvature
  needs nothing else: the smooth local map predicts the truth grids of 60 such views to
  within 0.12 of the neighbour tolerance.
"""

from __future__ import annotations

import cv2
import numpy as np

from rig.targets import kernels
from rig.targets.scratch import scratch

__all__ = [
    "HALF_DISC_SAMPLES",
    "MAX_ASYMMETRY",
    "MAX_FINAL_STEP",
    "MAX_MOVE",
    "MAX_NEIGHBOUR_RESIDUAL",
    "MAX_SYMMETRY_RADIUS",
    "MIN_CHESSBOARD_CORNERS",
    "MIN_RELATIVE_CONTRAST",
    "NEIGHBOUR_RESIDUAL_FRACTION",
    "SYMMETRY_RADIUS",
    "curvature_bias",
    "local_grid_maps",
    "neighbour_residuals",
    "neighbour_spacing",
    "symmetric_corners",
    "verified_corners",
]

#: Fewest verified chessboard corners for a usable (partial) view.
MIN_CHESSBOARD_CORNERS = 8

#: Radius of the symmetry window, as a fraction of the distance to the nearest of the 8 grid
#: neighbours (so the window never reaches a neighbour's saddle, whatever the view).
SYMMETRY_RADIUS = 0.5

#: Largest window radius (pixels); beyond it more pixels add nothing but time.
MAX_SYMMETRY_RADIUS = 12.0

#: Limits of the checks (module doc): homography residual (pixels), symmetry residual over
#: the window's contrast, contrast over the board's median, final Gauss–Newton step (pixels)
#: and the move from the detector's corner (fraction of the neighbour distance).
MAX_NEIGHBOUR_RESIDUAL = 0.25
#: ... or this fraction of the neighbour distance, whichever is larger: a real sheet's print
#: and flatness errors grow with the squares' size in the image (module doc).
NEIGHBOUR_RESIDUAL_FRACTION = 0.03
MAX_ASYMMETRY = 0.35
MIN_RELATIVE_CONTRAST = 0.35
MAX_FINAL_STEP = 0.01
MAX_MOVE = 0.35


def _spiral_half_disc(n: int) -> np.ndarray:
    """``n`` offsets in the unit half disc (y ≥ 0), area-uniform, shape (n, 2).

    A golden-angle spiral: the offsets share no sub-pixel phase, so the interpolation
    error of each sample does not add up to a bias of the centre.
    """
    k = np.arange(n) + 0.5
    r = np.sqrt(k / n)
    th = np.pi * ((k * 0.6180339887498949) % 1.0)
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=-1)


#: Samples of the symmetry window (a half disc): with 64, twice as fast, a rough start can
#: stall 0.8 px off the corner.
HALF_DISC_SAMPLES = 128

_HALF_DISC = _spiral_half_disc(HALF_DISC_SAMPLES)


def neighbour_spacing(grid: np.ndarray) -> np.ndarray:
    """Distance of each grid corner to its nearest 8-neighbour, shape (rows, cols), pixels.

    Parameters
    ----------
    grid : array, shape (rows, cols, 2)
        Corner pixels in grid order.
    """
    rows, cols = grid.shape[:2]
    pad = np.full((rows + 2, cols + 2, 2), np.nan)
    pad[1:-1, 1:-1] = grid
    d = np.full((rows, cols), np.inf)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                nb = pad[1 + dr:1 + dr + rows, 1 + dc:1 + dc + cols]
                d = np.fmin(d, np.linalg.norm(nb - grid, axis=-1))
    return d


def _window_planes(img: np.ndarray, uv: np.ndarray, radius: np.ndarray, cover=None):
    """The image and its Sobel gradients over the box that holds every window.

    Returns ``(planes, (x0, y0))``: ``planes`` (h, w, 3) float32 of ``I, ∂I/∂x, ∂I/∂y``
    over the box around ``uv`` (N, 2) padded by the largest ``radius`` (N,) and 3 px
    (clipped to the image), and the box's top-left pixel.  ``cover``, planes of this image
    returned by an earlier call, serves as they are when its box holds this one: the box is
    cut out of it (the same values but on the box's border row and column, where only a
    corner that ran more than 2 px out of the box samples), else the planes are made
    afresh in work arrays of this thread (:func:`rig.targets.scratch.scratch`: valid until
    the next call without ``cover``; with a ``cover`` too small, in new arrays).
    """
    h, w = img.shape
    pad = int(np.ceil(radius.max(initial=1.0))) + 3
    x0, y0 = np.maximum(np.floor(uv.min(axis=0)).astype(int) - pad, 0)
    x1, y1 = np.minimum(np.ceil(uv.max(axis=0)).astype(int) + pad + 1, (w, h))
    if cover is not None:
        planes, (cx, cy) = cover
        if cx <= x0 and cy <= y0 and x1 <= cx + planes.shape[1] and y1 <= cy + planes.shape[0]:
            return planes[y0 - cy:y1 - cy, x0 - cx:x1 - cx], (x0, y0)
    shape = (y1 - y0, x1 - x0)
    work = scratch if cover is None else lambda _, sh: np.empty(sh, np.float32)
    roi = work("saddles.roi", shape)
    np.copyto(roi, img[y0:y1, x0:x1])
    gx = cv2.Sobel(roi, cv2.CV_32F, 1, 0, ksize=3, scale=0.125, dst=work("saddles.gx", shape))
    gy = cv2.Sobel(roi, cv2.CV_32F, 0, 1, ksize=3, scale=0.125, dst=work("saddles.gy", shape))
    planes = cv2.merge([roi, gx, gy], dst=work("saddles.planes", shape + (3,)))
    return planes, (x0, y0)


def symmetric_corners(img: np.ndarray, uv0: np.ndarray, radius: np.ndarray,
                      iterations: int = 12, cover=None):
    """Centres of point symmetry of the image near ``uv0``, by Gauss–Newton.

    An X-junction of two straight edges, blurred by any point-symmetric PSF, is point
    symmetric about the corner whatever the angle between the edges: ``I(c + p) =
    I(c − p)``.  Each corner ``c`` minimises ``Σ_p (I(c + p) − I(c − p))²`` over the
    offsets ``p`` of a half disc of the given radius (bilinear samples; the Jacobian from
    the Sobel gradient).  Unlike ``cv2.cornerSubPix`` (gradients orthogonal to ``q − c``)
    this needs no right angle and weighs every pixel of the window, not only the edges'.

    Parameters
    ----------
    img : array, shape (H, W), uint8
    uv0 : array, shape (N, 2)
        Starting pixels.
    radius : array, shape (N,)
        Window radius per corner, pixels.
    iterations : int
    cover : optional
        Planes of this image from :func:`_window_planes` to cut the windows' box from.

    Returns
    -------
    uv : array, shape (N, 2)
        Refined pixels.
    last_step : array, shape (N,)
        Length of the last Gauss–Newton step (pixels): small when converged.
    asymmetry : array, shape (N,)
        RMS of ``I(c + p) − I(c − p)`` over the window's contrast (std of its samples).
    contrast : array, shape (N,)
        Standard deviation of the samples (grey levels).
    """
    uv = np.asarray(uv0, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    # Work in the corners' bounding box: the gradients of the whole frame are not needed.
    # Each corner's Gauss–Newton run, compiled (rig.targets.kernels).
    planes, (x0, y0) = _window_planes(img, uv, radius, cover)
    uv, step_len, asym, contrast = kernels.symmetry_fit(
        planes, np.ascontiguousarray(uv - (x0, y0)), radius, _HALF_DISC, iterations)
    uv += (x0, y0)
    return uv, step_len, asym, contrast


def neighbour_residuals(grid: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Distance of each corner from its prediction by a smooth local map of its neighbours.

    Within a few squares the image of the grid is a smooth map of the grid coordinates
    (perspective and lens distortion alike), so a quadratic polynomial ``u(x, y)``, ``v(x, y)``
    (6 coefficients each; it has the curvature a homography lacks, which at k1 = −0.3 and
    steep views leaves up to 0.3 px) fitted by least squares to the valid corners of the
    3 × 3 neighbourhood, the corner itself left out, predicts it; where fewer than 7 of those
    are valid (grid edges, dropped neighbours) a cubic on the 5 × 5 neighbourhood serves,
    with at least 8, then on the 7 × 7 one with at least 10 (:data:`LOCAL_MAPS`).
    The parameters and the residual (rows, cols) are those of :func:`local_grid_maps`.
    """
    return local_grid_maps(grid, valid)[0]


#: The local maps of :func:`local_grid_maps`, tried in turn where the last left a corner
#: without a prediction: ``(reach, degree, fewest neighbours)``.  First the quadratic on
#: the 3 × 3 neighbourhood (an interpolation inside the grid), then the cubic on the 5 × 5
#: one (along the board's border and at its outer corners, an extrapolation by one step).
#: A quadratic there amplifies the noise less (2.7× at an outer corner against 5.8×), but
#: cannot bend with a fisheye's grid over four squares: on boards 50–60° off-axis it put
#: right corners 0.7 px off and dropped half the board.
LOCAL_MAPS = ((1, 2, 7), (2, 3, 8), (3, 3, 10))


def _interior_gain() -> float:
    """The gain of :func:`local_grid_maps` at a corner with all 8 neighbours (1.50): the
    first map's prediction weights ``c = W A N⁻¹ e₀`` with every neighbour there."""
    _, A, w, ridge = _LOCAL_MAP_TERMS[0][:4]
    N = (A.T * w) @ A + np.diag(ridge)
    c = w * (A @ np.linalg.solve(N, np.eye(len(N))[0]))
    return float(np.sqrt(1.0 + c @ c))


def local_grid_maps(grid: np.ndarray, valid: np.ndarray):
    """The smooth local maps of :func:`neighbour_residuals`: residuals, derivatives, gains.

    Parameters
    ----------
    grid : array, shape (rows, cols, 2)
        Corner pixels.
    valid : array of bool, shape (rows, cols)
        Corners that may serve as neighbours.

    Returns
    -------
    residual : array, shape (rows, cols)
        Pixels; NaN where too few valid neighbours are near.
    derivatives : array, shape (rows, cols, 5, 2)
        The map's ``u_x, u_y, u_xx, u_xy, u_yy`` at each corner (pixels per grid step, x
        along the columns, y along the rows), from the same fit; NaN with the residual.
    gain : array, shape (rows, cols)
        The residual's noise gain ``√(1 + Σ c_k²)``: the prediction is a linear combination
        ``Σ c_k z_k`` of the neighbours (weighted least squares), so with independent noise
        σ on every corner the residual's standard deviation is σ × the gain (1.50 inside
        the grid, up to 5.8 at an outer corner: an extrapolation).  NaN with the residual.
    """
    rows, cols = grid.shape[:2]
    out = np.full((rows, cols), np.nan)
    deriv = np.full((rows, cols, 5, 2), np.nan)
    gain = np.full((rows, cols), np.nan)
    grid = np.ascontiguousarray(grid, dtype=np.float64)
    valid = np.ascontiguousarray(valid, dtype=bool)
    for level in _LOCAL_MAP_TERMS:  # each corner's fit, compiled (rig.targets.kernels)
        kernels.local_map_level(grid, valid, *level, out, deriv, gain)
    return out, deriv, gain


def _local_map_terms(reach: int, degree: int, need: int):
    """The fixed parts of one of :data:`LOCAL_MAPS`' fits for
    :func:`rig.targets.kernels.local_map_level`: the neighbours' offsets, the design matrix
    of the polynomial at them, their weights, the ridge, the fewest neighbours, and where
    the derivatives are among the coefficients."""
    offs = np.array([(dr, dc) for dr in range(-reach, reach + 1)
                     for dc in range(-reach, reach + 1) if dr or dc], dtype=np.int64)
    y, x = offs[:, 0].astype(float), offs[:, 1].astype(float)
    powers = [(i, n - i) for n in range(degree + 1) for i in range(n + 1)]
    A = np.stack([x ** i * y ** j for i, j in powers], axis=-1)  # (K, P), P = 6 or 10
    # Near neighbours weigh more: the quadratic is a local model.
    w = np.exp(-0.5 * (x * x + y * y))
    # A faint ridge on the higher terms: along a grid edge x³ or y³ are not determined by
    # three rows, and need not be.
    ridge = np.array([(0.0, 0.0, 1e-6, 1e-3)[i + j] for i, j in powers])
    # u_x, u_y, u_xx = 2 c(x²), u_xy = c(xy), u_yy = 2 c(y²)
    terms = ((1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
    idx = np.array([powers.index(t) for t in terms], dtype=np.int64)
    scale = np.array([1.0, 1.0, 2.0, 1.0, 2.0])
    return offs, np.ascontiguousarray(A), w, ridge, need, idx, scale


_LOCAL_MAP_TERMS = [_local_map_terms(*level) for level in LOCAL_MAPS]


#: :func:`local_grid_maps`' gain inside the grid: the neighbour tolerance is met there as it
#: is and widened by a corner's gain over it elsewhere.
INTERIOR_GAIN = _interior_gain()


def curvature_bias(img: np.ndarray, uv: np.ndarray, radius: np.ndarray,
                   derivatives: np.ndarray, cover=None) -> np.ndarray:
    """Offset of the point-symmetry centre from the corner where the grid's image is curved.

    Where the image of the grid bends (lens distortion; a fisheye far off-axis), the window
    about a corner is not point symmetric: with the local map's first derivatives ``F =
    [u_x u_y]`` and second ``Q(a) = u_xx a_x² + 2 u_xy a_x a_y + u_yy a_y²`` the image at
    ``c + p`` shows what a straight grid would show at ``c + p − h(p)``, ``h(p) = ½ Q(F⁻¹ p)``.
    Linearised, the residual of :func:`symmetric_corners` is ``r(p) = −J(p) · h(p)`` (``J``
    the gradient of ``I(c + p) − I(c − p)``), so its Gauss–Newton fit settles at ``c + d``,
    ``d = (Σ J Jᵀ)⁻¹ Σ J (J · h(p))`` over the window: about a third of the edges' sagitta at
    the window's radius.

    Parameters
    ----------
    img : array, shape (H, W), uint8
    uv : array, shape (N, 2)
        Centres of point symmetry (:func:`symmetric_corners`).
    radius : array, shape (N,)
        Their windows' radii (pixels).
    derivatives : array, shape (N, 5, 2)
        ``u_x, u_y, u_xx, u_xy, u_yy`` of the local map (:func:`local_grid_maps`).
    cover : optional
        Planes of this image from :func:`_window_planes` to cut the windows' box from.

    Returns
    -------
    d : array, shape (N, 2)
        Pixels: the corner is ``uv − d``; 0 where the derivatives are not finite.
    """
    d = np.zeros((len(uv), 2))
    ok = np.all(np.isfinite(derivatives), axis=(1, 2))
    if not ok.any():
        return d
    uv, radius, der = uv[ok], radius[ok], derivatives[ok]
    F = np.stack([der[:, 0], der[:, 1]], axis=-1)  # (M, 2, 2): columns u_x, u_y
    det = F[:, 0, 0] * F[:, 1, 1] - F[:, 0, 1] * F[:, 1, 0]
    G = np.stack([np.stack([F[:, 1, 1], -F[:, 0, 1]], -1),
                  np.stack([-F[:, 1, 0], F[:, 0, 0]], -1)], 1) / det[:, None, None]  # F⁻¹
    # h_m(p) = pᵀ S_m p, S_m = ½ (u_xx,m g0 g0ᵀ + u_xy,m (g0 g1ᵀ + g1 g0ᵀ) + u_yy,m g1 g1ᵀ)
    g0, g1 = G[:, 0], G[:, 1]
    outer = lambda a, b: a[:, :, None] * b[:, None, :]  # noqa: E731
    S = 0.5 * (der[:, 2, :, None, None] * outer(g0, g0)[:, None]
               + der[:, 3, :, None, None] * (outer(g0, g1) + outer(g1, g0))[:, None]
               + der[:, 4, :, None, None] * outer(g1, g1)[:, None])  # (M, 2, 2, 2)
    planes, (x0, y0) = _window_planes(img, uv, radius, cover)
    # h(p) per image axis as a form in (p₀², p₀ p₁, p₁²); J · h(p) and the 2 × 2 normal
    # equations Σ J Jᵀ d = Σ J (J · h) per corner, compiled (rig.targets.kernels).
    form = np.stack([S[:, :, 0, 0], S[:, :, 0, 1] + S[:, :, 1, 0], S[:, :, 1, 1]], axis=-1)
    sol = kernels.curvature_sums(planes, np.ascontiguousarray(uv - (x0, y0)),
                                 np.ascontiguousarray(radius, np.float64),
                                 np.ascontiguousarray(form), _HALF_DISC)
    valid = np.abs(det) > 1e-9
    d[ok] = np.where(valid[:, None] & np.all(np.isfinite(sol), axis=1)[:, None], sol, 0.0)
    return d


def _symmetry_windows(img: np.ndarray, grid: np.ndarray):
    """``(spacing (rows, cols), wanted radius (N,), radius (N,))`` of the symmetry windows
    of a grid's corners: :data:`SYMMETRY_RADIUS` of the neighbour spacing, at most
    :data:`MAX_SYMMETRY_RADIUS`, shrunk to stay inside the image (a clamped sample breaks the
    symmetry), at least 1 px."""
    h, w = img.shape
    spacing = neighbour_spacing(grid)
    uv = grid.reshape(-1, 2)
    want = np.minimum(SYMMETRY_RADIUS * spacing.reshape(-1), MAX_SYMMETRY_RADIUS)
    border = np.min(np.concatenate([uv, [w - 1, h - 1] - uv], axis=1), axis=1) - 1.5
    return spacing, want, np.maximum(np.minimum(want, border), 1.0)


def verified_corners(img: np.ndarray, grid0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Refine a detected chessboard grid and check every corner (module doc).

    Parameters
    ----------
    img : array, shape (H, W), uint8
    grid0 : array, shape (rows, cols, 2)
        The detector's corners in grid order.

    Returns
    -------
    grid : array, shape (rows, cols, 2)
        Refined corners (of the dropped ones too, for display).
    why : array of str, shape (rows, cols)
        Empty for a verified corner, else why it was dropped.
    """
    rows, cols = grid0.shape[:2]
    uv0 = grid0.reshape(-1, 2)
    spacing, want, radius = _symmetry_windows(img, grid0)
    # The image planes once, over a box that also holds the second pass's and the curvature
    # step's windows unless a corner moved far (those boxes are cut out of it).
    cover = _window_planes(img, uv0, np.array([MAX_SYMMETRY_RADIUS + 8.0]))
    uv, last, asym, contrast = symmetric_corners(img, uv0, radius, cover=cover)
    # The windows again, from the refined grid: a saddle's centre of symmetry depends a
    # little on its window (blur, curvature), so windows sized from the finder's rough grid
    # made the corners depend on where the finder put them (up to 0.03 px between a search
    # at full and at half size); sized from the refined grid they do not.
    sane = np.linalg.norm(uv - uv0, axis=1) <= MAX_MOVE * spacing.reshape(-1)
    spacing, want, radius2 = _symmetry_windows(
        img, np.where(sane[:, None], uv, uv0).reshape(rows, cols, 2))
    again = np.nonzero(sane & (np.abs(radius2 - radius) > 1e-3))[0]
    if len(again):
        redo = symmetric_corners(img, uv[again], radius2[again], cover=cover)
        for full, part in zip((uv, last, asym, contrast), redo, strict=True):
            full[again] = part
    radius = radius2
    why = np.full(rows * cols, "", dtype=object)
    moved = np.linalg.norm(uv - uv0, axis=1)
    board_contrast = float(np.median(contrast))
    # The first failed check names the reason.
    checks = [
        (radius < np.maximum(0.6 * want, 2.0), lambda i: "its window leaves the image"),
        (contrast < MIN_RELATIVE_CONTRAST * board_contrast,
         lambda i: f"no saddle (contrast {contrast[i]:.0f}, board median {board_contrast:.0f})"),
        (asym > MAX_ASYMMETRY,
         lambda i: f"poor saddle fit (asymmetry {asym[i]:.2f} > {MAX_ASYMMETRY:g})"),
        (last > MAX_FINAL_STEP,
         lambda i: f"refinement did not converge (last step {last[i]:.3f} px)"),
        (moved > MAX_MOVE * spacing.reshape(-1),
         lambda i: f"refinement moved {moved[i]:.1f} px from the detector's corner"),
    ]
    for bad, text in checks:
        for i in np.nonzero(bad & (why == ""))[0]:
            why[i] = text(i)
    grid = uv.reshape(rows, cols, 2)
    why = why.reshape(rows, cols)
    # Drop the worst outlier of the neighbour prediction, then look again: one wrong corner
    # also spoils its neighbours' predictions, which recover once it is gone.
    limit = np.maximum(MAX_NEIGHBOUR_RESIDUAL, NEIGHBOUR_RESIDUAL_FRACTION * spacing)
    for _ in range(rows * cols):
        res, derivatives, gain = local_grid_maps(grid, why == "")
        tolerance = limit * np.fmax(gain / INTERIOR_GAIN, 1.0)
        excess = np.where(why == "", res / tolerance, np.nan)
        if not np.any(excess > 1.0):
            break
        r, c = np.unravel_index(np.nanargmax(excess), res.shape)
        why[r, c] = (f"off the prediction from its grid neighbours ({res[r, c]:.2f} px "
                     f"> {tolerance[r, c]:.2f})")
    # The last pass had no outlier left: its NaNs are the corners it could not check.
    why[(why == "") & np.isnan(res)] = "too few verified neighbours to check it"
    # The verified corners' local maps are those of verified neighbours: they say how the
    # grid bends at each, and so how far its centre of symmetry is off the corner.
    ok = (why == "").reshape(-1)
    flat = grid.reshape(-1, 2)
    flat[ok] -= curvature_bias(img, flat[ok], radius[ok], derivatives.reshape(-1, 5, 2)[ok],
                               cover)
    return flat.reshape(rows, cols, 2), why
