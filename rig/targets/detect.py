"""Detection of calibration boards in grey images, in a canonical corner order.

:func:`detect` returns a :class:`Detection`: corner pixels ``(N, 2)`` (``(0, 0)`` is the
centre of the top-left pixel, as OpenCV), their ``ids`` (indices into
``board.object_points()``), a success flag and, on failure, the reason; for chessboards
also the corners it dropped and why (``dropped_ids``, ``dropped_reasons``).  A view may so
be partial: downstream code pairs and calibrates by ``ids``.

Chessboard corners: right or silent, corner by corner
-----------------------------------------------------
1. *Grid*: our own finder, :func:`rig.targets.grid.find_chessboard_grid` (X-corner
   candidates from the Hessian, a grid grown from a seed by local prediction; see that
   module), or on request ``cv2.findChessboardCorners`` (``"classic"``) or
   ``cv2.findChessboardCornersSB`` with ``NORMALIZE_IMAGE | ACCURACY`` (``"sb"``).  Only the
   grid (which corner is whose neighbour) and rough positions are used.
2. *Refinement* (:func:`symmetric_corners`): each corner is the centre of point symmetry of
   the image in a disc of radius ``SYMMETRY_RADIUS`` (0.5) × the distance to its nearest
   of 8 grid neighbours (at most 12 px, and inside the image), by Gauss–Newton.
3. *Checks* (:func:`verified_corners`), the first failed one is the reason a corner is
   dropped: its window fits in the image; the window has a saddle's contrast (≥ 0.35 × the
   board's median); the symmetry residual is ≤ 0.35 of that contrast (a saddle fit of
   quality); the last Gauss–Newton step is ≤ 0.01 px (converged); it moved ≤ 0.35 × the
   neighbour distance from the grid's corner (did not slide to another saddle); and it lies
   within ``max(0.25 px, 0.02 × neighbour distance)`` of the prediction of a smooth local
   map of its verified grid neighbours (:func:`neighbour_residuals`; the worst outlier is
   dropped first, then the rest looked at again).  A board with fewer than
   ``MIN_CHESSBOARD_CORNERS`` (8) verified corners is not found.
4. *Curvature* (:func:`curvature_bias`): where the grid's image bends (lens distortion, a
   fisheye far off-axis) the window is not point symmetric and the fit settles about a
   third of the edges' sagitta off the corner; the bend is known from the smooth local map
   of the verified neighbours, so each verified corner is moved back by the offset it
   predicts.

Why our own grid finder (version 3), measured on the bench's 200 hard views (seed 0):
version 2 found the grid with classic, then SB where classic failed: 135 of 200 views
(classic alone 55, SB 123), at 4.97× the time of classic + ``cornerSubPix``, nearly all of
it SB's on the views classic misses.  The grid finder alone finds all 200, and the same
refinement and checks give median 0.0142 px, 99.9th percentile 0.131 px, max 0.194 px
(none beyond 0.5 px), at 0.55× classic + ``cornerSubPix`` (bench, interleaved in the same
run; 5.12× for version 2 in the same conditions).  An OpenCV fallback would find no more
views there and would cost SB's time on every frame without a board, so ``"auto"`` has
none.  On the real udacity set it finds all 20 views where SB finds 18 and classic 17
(calibration RMS 0.83 px over its 18 nominal-size views, SB's 0.92 px over 16): also
``calibration1`` and ``5``, whose last row of inner corners is just inside the image (those
corners are then dropped, their windows leaving the image).

Real boards, as they come (version 5), measured on OpenCV's 13 sample stereo pairs
(``samples/data/left*.jpg``, ``right*.jpg``; 640×480, 9×6): version 4 found 20 of the 26
images and only 8 of the pairs.  In 6 images a stray X-like junction just past the board's
border (its outer squares against the background) grew the grid a row too large, and growth
stopped at the board's size before the rest of the board was reached; in ``left04`` it
took the board shown on a monitor in the background (the camera's own live view, at a
tenth of the size).  Version 5 crops a grown grid to the board's window and takes the
largest of the boards in view: all 26 images, every pair; median distance to OpenCV's
``cornerSubPix`` (5×5 window) corners 0.08 px.  ``cv2.stereoCalibrate`` with the sample's
flags gives 0.4416 px RMS from our corners against 0.6050 px from the sample's own
(``findChessboardCorners`` + ``cornerSubPix`` 11×11, the same run), whose window reaches
past the board's outer corners (up to 4 px off there).

Why corners went wrong (measured on ``tests/bench/bench_detect_accuracy.py``'s hard views:
640×480, k1 = −0.3, 60–70° tilt, 13×12 board, blur, JPEG 75; and the real wide-lens set of
``../shared/data/udacity-camera-cal``):

- *One window for the whole board*: version 1 refined with ``cv2.cornerSubPix`` at
  0.4 × the smallest spacing anywhere (≤ 11 px): a steep board's far rows set a window too
  small for its near rows.  A window from each corner's own spacing is the fix, but only
  below about half the spacing: at 0.55 × cornerSubPix's square window reaches the
  neighbours' saddles (corners pulled by up to 11 px), at 0.25 × it has too few pixels
  (median 0.08 px, 1 % beyond 0.5 px).  Even at its best (0.45 ×) cornerSubPix gives a
  median 0.043 px on the hard views, where the point-symmetry fit from the same starts
  gives 0.014 px: it weighs every pixel of a disc, needs no right angle between the edges
  (a steep, distorted view has none) and any point-symmetric blur leaves it unbiased.
- *The SB detector's corners*: with ACCURACY, median 0.15 px and outliers of up to 22 px
  (1338 of 19188 corners beyond 0.5 px) on 200 hard views.  Version 1 handed them to
  cornerSubPix with a small window, which cannot pull back a corner several pixels off:
  the 3–8 px errors it returned.  The move and the neighbour checks now drop them (and
  catch a Gauss–Newton run that stalls off the corner from a rough start).
- *Ordering*: no ordering mistake was seen (the bench measures errors by ``ids``).
- *Boards cut off at the edge*: both OpenCV detectors need the whole grid of inner corners,
  so a view that cuts it is not found (udacity ``calibration1`` and ``5``, whose last row
  is just inside the image; SB finds ``calibration4``, whose inner corners are all in
  view).  Our grid finder needs them too by default (a sub-grid of a plain chessboard is
  ambiguous by a shift), but being local it finds a row a few pixels from the border.
  With ``DetectorSettings(partial_chessboard=True)`` (the one-camera path only) a grid
  cut along one side, with at least 40 % of the corners, is returned with the ids of one
  rigid placement on the board (:func:`_partial_labels`); on 6 hard views cut in half it
  gave each corner its truth position, under a proper rigid motion of the lattice.  Smaller
  parts are refused: there a sheared labelling (rows taken across the squares' diagonal)
  was once seen, which the edge-direction test of the grid finder now also rejects.  A window
  reaching past the image border breaks the symmetry, so such a corner is dropped rather
  than refined.
- *JPEG blocking*: 8 × 8 blocks are not point symmetric about a corner; averaged over the
  disc they act as noise (the hard views include JPEG 75).
- *Curved grids*: on the fisheye hard views (``bench_detect_accuracy.py --lens fisheye``:
  180° across 1280 px, boards centred up to 80° off-axis) the point-symmetry fit was off by
  a median 0.022 px on noise-free boards 55–75° off-axis (0.012 px once the curvature
  offset is taken back; the fit's error along the predicted offset regressed on it with
  slope 1.25); over the bench's 120 noisy views the median went from 0.0197 to 0.0152 px
  (boards 60–80° off-axis 0.0237 → 0.0171), on the pinhole hard views 0.0139 → 0.0138.
  The grid's curvature itself needs no other change: the smooth local map predicts the
  truth grids of 60 such views to within 0.12 of the neighbour tolerance.  The largest
  errors left (≈ 0.2 px on either set) are mostly the renderer's: crops of the same
  noise-free corner rendered at 4 × 4 and at 8 × 8 samples a pixel differ by up to 0.15 px.
- *Real sheets*: on the real udacity images (squares of 40–120 px) the refined corners
  agree with cornerSubPix's to 0.06 px (median), yet they are 0.4 px (median), up to
  3.5 px, off a smooth map of their neighbours (print and flatness errors of the sheet; the
  views calibrate to 0.9 px RMS whichever detector is used), hence the neighbour
  tolerance's part that grows with the spacing: 2 % keeps 864 of the 972 corners of SB's
  18 views (the 108 dropped are each the worst of their neighbourhood), and the
  calibration RMS goes from 0.90 to 0.82 px.

Canonical order (so that the left and right cameras of a rig agree)
-------------------------------------------------------------------
Every board frame has x right, y down and z into the board as the printed side is seen
(see :mod:`rig.targets.boards`).  A camera always sees the printed side, so the image of the board
axes is never mirrored: ``cross(e_x, e_y) > 0`` in pixel coordinates (v down), ``e_x`` and
``e_y`` being the image directions of the board's x and y axes.  This fixes the mirror
ambiguity of a detected grid.  The remaining rotation ambiguity is fixed by:

- chessboard with ``cols + rows`` odd (e.g. 9×6): *the colour of the corner squares*.  A
  180° turn of such a board swaps black and white at its corners, so corner 0 is the one
  whose diagonally-outer corner square is black (as printed by :mod:`rig.synth.render`).  This is
  a property of the board, so it holds for any view and both cameras agree whatever the
  board's roll.
- chessboard with ``cols + rows`` even, or square (cols == rows), and Zhang's pattern (whose
  rotations are indistinguishable): *the board's x axis is the one closest to the image's
  +u direction* (for Zhang's images, square 0 is then the bottom-left one, as in his data
  files).  Two cameras of a rig with small relative roll agree unless the board's x axis is
  within a few degrees of the decision boundary (45° from +u for square grids, vertical for
  the others); keep the board's roll below ~40° for such boards.
- ChArUco: the ids of the markers (unambiguous).

Blur
----
:func:`sharpness` is the variance of the Laplacian (``cv2.Laplacian``, 3×3 aperture, on
the uint8 grey image) over the board's bounding box when the board was found, else over
the whole image.  :data:`DEFAULT_BLUR_THRESHOLD` (= 100) is the default below which
:mod:`rig.io.sequences` rejects a frame as blurred; pass ``blur_threshold=`` to change it
(``None`` or 0 disables the check).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from rig.targets import grid as grid_finder
from rig.targets.boards import Board, CharucoBoard, ChessBoard, ZhangBoard, parse_board
from rig.targets.sampling import bilinear_samples

__all__ = [
    "DEFAULT_BLUR_THRESHOLD",
    "DETECTOR_VERSION",
    "Detection",
    "DetectorSettings",
    "curvature_bias",
    "detect",
    "local_grid_maps",
    "neighbour_residuals",
    "neighbour_spacing",
    "rough_detection",
    "sharpness",
    "symmetric_corners",
    "verified_corners",
]

#: Variance of the Laplacian below which a frame counts as blurred (see the module doc).
DEFAULT_BLUR_THRESHOLD = 100.0

#: Version of the detector's algorithms, part of :meth:`DetectorSettings.key`: bump it with
#: any change that moves a corner, so the detection cache does not serve stale ones.
#: 1: cv2.cornerSubPix; 2: point-symmetry refinement and per-corner checks; 3: our own grid
#: finder (:mod:`rig.targets.grid`) for ``"auto"``; 4: the curvature offset taken back
#: (:func:`curvature_bias`); 5: grids cropped to the board past stray border candidates,
#: and the largest of several boards in view taken (:mod:`rig.targets.grid`, step 4); 6: the
#: symmetry windows sized from the refined grid (:func:`verified_corners`).
DETECTOR_VERSION = 6


#: The choices of :attr:`DetectorSettings.chessboard_method`.
CHESSBOARD_METHODS = ("auto", "grid", "classic", "sb")

#: Narrowest image (px) that :attr:`DetectorSettings.coarse_first` searches at half size.
COARSE_MIN_WIDTH = 960


@dataclass(frozen=True)
class DetectorSettings:
    """Options of :func:`detect` (part of the detection cache key of :mod:`rig.io.sequences`).

    Attributes
    ----------
    chessboard_method : {"auto", "grid", "classic", "sb"}
        The grid finder: ``"auto"`` and ``"grid"``: ours,
        :func:`rig.targets.grid.find_chessboard_grid` (finds steep, small and distorted
        boards, faster than classic; no OpenCV fallback: none paid, module doc);
        ``"classic"``: ``cv2.findChessboardCorners``; ``"sb"``:
        ``cv2.findChessboardCornersSB`` with ACCURACY.  The corners are refined and
        checked the same way in every case (module doc).
    blur_threshold : float or None
        Minimum variance of the Laplacian (``None``/0: no check).
    min_charuco_corners : int
        Fewest ChArUco corners for a usable (partial) view.
    partial_chessboard : bool
        Also return a chessboard cut off by the image edge (``"auto"`` and ``"grid"``):
        its corners get the ids of one placement of the visible part on the board
        (:func:`_partial_labels`), valid for ONE camera only (each view has its own pose;
        a shifted origin only moves it).  Never for a stereo pair, whose cameras must
        agree on the ids: only the one-camera path (:mod:`rig.monocular`) sets it.
    coarse_first : bool
        ``"auto"`` and ``"grid"``: look for the grid in the image at half size first when it
        is at least ``COARSE_MIN_WIDTH`` wide (the corners are then refined and checked at
        full size, as always), and at full size only where that finds no board.  About
        2× faster on large boards (1024×768: 27 against 56 ms a frame); the corners are the
        full-size path's to the refinement's tolerance (within 0.003 px: the windows are
        sized from the refined grid, :func:`verified_corners`).  Set by the long-recording
        pre-screening (:mod:`rig.io.prescreen`).
    """

    chessboard_method: str = "auto"
    blur_threshold: float | None = DEFAULT_BLUR_THRESHOLD
    min_charuco_corners: int = 6
    partial_chessboard: bool = False
    coarse_first: bool = False

    def __post_init__(self):
        if self.chessboard_method not in CHESSBOARD_METHODS:
            raise ValueError(
                "chessboard_method must be 'auto', 'grid', 'sb' or 'classic', "
                f"got {self.chessboard_method!r}"
            )

    def key(self) -> str:
        """Text naming these settings and the detector's version (cache key).

        It holds every limit of the corner checks, so changing one misses old entries.
        """
        checks = (SYMMETRY_RADIUS, MAX_SYMMETRY_RADIUS, MAX_NEIGHBOUR_RESIDUAL,
                  NEIGHBOUR_RESIDUAL_FRACTION, MAX_ASYMMETRY,
                  MIN_RELATIVE_CONTRAST, MAX_FINAL_STEP, MAX_MOVE, MIN_CHESSBOARD_CORNERS,
                  len(_HALF_DISC))
        finder = (grid_finder.HESSIAN_SIGMA, grid_finder.MIN_RELATIVE_RESPONSE,
                  grid_finder.RING_RADIUS, grid_finder.MIN_RING_SYMMETRY,
                  grid_finder.GROW_TOLERANCE, grid_finder.MIN_FILL, grid_finder.MAX_SEEDS,
                  grid_finder.OVERSHOOT, grid_finder.MAX_STRAY_FILL)
        return (f"method={self.chessboard_method};blur={self.blur_threshold};"
                f"minch={self.min_charuco_corners};partial={self.partial_chessboard};"
                + (f"coarse={COARSE_MIN_WIDTH};" if self.coarse_first else "")
                + f"v={DETECTOR_VERSION};"
                f"checks={','.join(f'{c:g}' for c in checks)};"
                f"grid={','.join(f'{c:g}' for c in finder)}")


@dataclass
class Detection:
    """Result of :func:`detect` on one image.

    Attributes
    ----------
    corners : array, shape (N, 2)
        Corner pixels (float64), in the order of ``ids``.
    ids : array, shape (N,)
        Indices of the corners into ``board.object_points()`` (int64).
    found : bool
        The board was found (and, if a blur threshold was given, the image is sharp).
    reason : str
        Why not, empty when found.
    sharpness : float
        Variance of the Laplacian (see :func:`sharpness`).
    image_size : (int, int)
        ``(width, height)``.
    dropped_ids : array, shape (D,)
        Ids of the corners the detector found but dropped (chessboards: they failed a check
        of the module doc), int64.
    dropped_reasons : list of str, length D
        Why each was dropped.
    """

    corners: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    found: bool = False
    reason: str = ""
    sharpness: float = float("nan")
    image_size: tuple[int, int] = (0, 0)
    dropped_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    dropped_reasons: list[str] = field(default_factory=list)

    def object_points(self, board: Board) -> np.ndarray:
        """Board coordinates of the detected corners, shape (N, 3)."""
        return parse_board(board).object_points()[self.ids]

    def to_dict(self) -> dict:
        return {
            "corners": self.corners.tolist(), "ids": self.ids.tolist(), "found": self.found,
            "reason": self.reason, "sharpness": self.sharpness,
            "image_size": list(self.image_size), "dropped_ids": self.dropped_ids.tolist(),
            "dropped_reasons": list(self.dropped_reasons),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Detection:
        return cls(np.asarray(d["corners"], dtype=float).reshape(-1, 2),
                   np.asarray(d["ids"], dtype=np.int64).reshape(-1), bool(d["found"]),
                   str(d["reason"]), float(d["sharpness"]), tuple(d["image_size"]),
                   np.asarray(d.get("dropped_ids", []), dtype=np.int64).reshape(-1),
                   [str(r) for r in d.get("dropped_reasons", [])])


def _as_gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    elif img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim != 2:
        raise ValueError(f"image must be a grey (H, W) or colour (H, W, 3) array, got {img.shape}")
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and img.max(initial=0) <= 1.0:
            img = img * 255.0
        img = np.clip(img, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def sharpness(image_gray: np.ndarray, corners: np.ndarray | None = None) -> float:
    """Variance of the Laplacian, over the bounding box of ``corners`` (padded) if given.

    Parameters
    ----------
    image_gray : array, shape (H, W)
    corners : array, shape (N, 2), optional

    Returns
    -------
    float
    """
    img = _as_gray(image_gray)
    if corners is not None and len(corners) >= 2:
        lo = np.floor(corners.min(axis=0)).astype(int)
        hi = np.ceil(corners.max(axis=0)).astype(int)
        pad = max(4, int(0.1 * max(hi - lo)))
        x0, y0 = np.maximum(lo - pad, 0)
        x1, y1 = np.minimum(hi + pad + 1, (img.shape[1], img.shape[0]))
        img = img[y0:y1, x0:x1]
    return float(cv2.Laplacian(img, cv2.CV_64F).var())


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


# --------------------------------------------------------------------------------------
# Chessboard
# --------------------------------------------------------------------------------------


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

    ``grid.reshape(-1, 2)[perm]`` is in the order of ``board.object_points()`` (module doc).
    """
    rows, cols = board.rows, board.cols
    flat = grid.reshape(-1, 2)
    base = np.arange(rows * cols).reshape(rows, cols)
    e_c = (grid[:, -1] - grid[:, 0]).mean(axis=0)
    e_r = (grid[-1] - grid[0]).mean(axis=0)
    if _cross(e_c, e_r) < 0:  # mirrored: the printed side is seen, so flip the rows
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
        if settings.coarse_first and img.shape[1] >= COARSE_MIN_WIDTH:
            grid, _ = grid_finder.find_chessboard_grid(cv2.pyrDown(img), board.cols,
                                                       board.rows)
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
        # less than half its time (module doc).
        ok, c = cv2.findChessboardCornersSB(
            img, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY)
        if ok and c is not None and len(c) == board.n_points:
            return c.reshape(board.rows, board.cols, 2).astype(np.float64), ""
    return None, f"no {board.size_text} chessboard found"


def _partial_labels(grid: np.ndarray, board: ChessBoard):
    """A grid smaller than the board, turned to fit it, and ids for its corners.

    The labelling puts the grid's first corner on the board's corner 0, unmirrored (the
    printed side is seen, module doc) and, of the turns that fit, with the board's x axis
    closest to the image's +u.  It is one of the placements of the sub-grid on the board
    (which one is not known: a plain chessboard's part does not tell): right for one
    camera, whose every view has its own pose, but not for two that must agree.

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
    if _cross((xy[:, -1] - xy[:, 0]).mean(axis=0), (xy[-1] - xy[0]).mean(axis=0)) < 0:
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


def _detect_chessboard(img: np.ndarray, board: ChessBoard, settings: DetectorSettings,
                       start: np.ndarray | None = None):
    """Verified corners of a chessboard: ``(corners (M, 2), ids (M,), dropped, reason)``.

    ``dropped`` lists ``(id, why)`` of the corners that failed a check (module doc).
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


# --------------------------------------------------------------------------------------
# Chessboard corners: refinement by point symmetry, and the checks
# --------------------------------------------------------------------------------------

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
NEIGHBOUR_RESIDUAL_FRACTION = 0.02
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


_HALF_DISC = _spiral_half_disc(128)  # with 64, twice as fast, a rough start can stall 0.8 px off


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


def _window_planes(img: np.ndarray, uv: np.ndarray, radius: np.ndarray):
    """The image and its Sobel gradients over the box that holds every window.

    Returns ``(planes, (x0, y0))``: ``planes`` (h, w, 3) float32 of ``I, ∂I/∂x, ∂I/∂y``
    over the box around ``uv`` (N, 2) padded by the largest ``radius`` (N,) and 3 px
    (clipped to the image), and the box's top-left pixel.
    """
    h, w = img.shape
    pad = int(np.ceil(radius.max(initial=1.0))) + 3
    x0, y0 = np.maximum(np.floor(uv.min(axis=0)).astype(int) - pad, 0)
    x1, y1 = np.minimum(np.ceil(uv.max(axis=0)).astype(int) + pad + 1, (w, h))
    roi = img[y0:y1, x0:x1].astype(np.float32)
    planes = cv2.merge([roi, cv2.Sobel(roi, cv2.CV_32F, 1, 0, ksize=3, scale=0.125),
                        cv2.Sobel(roi, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)])
    return planes, (x0, y0)


def symmetric_corners(img: np.ndarray, uv0: np.ndarray, radius: np.ndarray,
                      iterations: int = 12):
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
    uv = np.asarray(uv0, dtype=np.float64).copy()
    radius = np.asarray(radius, dtype=np.float64)
    # Work in the corners' bounding box: the gradients of the whole frame are not needed.
    planes, (x0, y0) = _window_planes(img, uv, radius)
    uv -= (x0, y0)
    p = (_HALF_DISC[None] * radius[:, None, None]).astype(np.float32)  # (N, K, 2)
    step_len = np.full(len(uv), np.inf)
    active = np.arange(len(uv))
    for _ in range(iterations):
        pa = p[active]
        c = uv[active, None].astype(np.float32)
        sa = bilinear_samples(planes, c + pa, np.float32)  # (n, K, 3): I, Ix, Iy
        sb = bilinear_samples(planes, c - pa, np.float32)
        d = sa - sb
        r, jx, jy = d[..., 0], d[..., 1], d[..., 2]
        # 2 × 2 normal equations of the Gauss–Newton step, solved in closed form.
        axx, axy, ayy = (jx * jx).sum(1), (jx * jy).sum(1), (jy * jy).sum(1)
        bx, by = (jx * r).sum(1), (jy * r).sum(1)
        det = np.maximum(axx * ayy - axy * axy, 1e-9)
        step = -np.stack([ayy * bx - axy * by, axx * by - axy * bx], axis=-1) / det[:, None]
        step_len[active] = np.linalg.norm(step, axis=1)
        # A step longer than a quarter window is a jump, not a refinement: clamp it.
        limit = 0.25 * radius[active]
        step *= np.minimum(1.0, limit / np.maximum(step_len[active], 1e-12))[:, None]
        uv[active] += step
        active = active[step_len[active] >= 1e-3]
        if len(active) == 0:
            break
    ia = bilinear_samples(planes, uv[:, None] + p)[..., 0]
    ib = bilinear_samples(planes, uv[:, None] - p)[..., 0]
    contrast = np.concatenate([ia, ib], axis=1).std(axis=1)
    asym = np.sqrt(np.mean((ia - ib) ** 2, axis=1)) / np.maximum(contrast, 1e-9)
    uv += (x0, y0)
    return uv, step_len, asym, contrast


def neighbour_residuals(grid: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Distance of each corner from its prediction by a smooth local map of its neighbours.

    Within a few squares the image of the grid is a smooth map of the grid coordinates
    (perspective and lens distortion alike), so a quadratic polynomial ``u(x, y)``, ``v(x, y)``
    (6 coefficients each; it has the curvature a homography lacks, which at k1 = −0.3 and
    steep views leaves up to 0.3 px) fitted by least squares to the valid corners of the
    3 × 3 neighbourhood, the corner itself left out, predicts it; where fewer than 7 of those
    are valid (grid edges, dropped neighbours) the 5 × 5 neighbourhood serves, with at least 9.
    The parameters and the residual (rows, cols) are those of :func:`local_grid_maps`.
    """
    return local_grid_maps(grid, valid)[0]


def local_grid_maps(grid: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smooth local maps of :func:`neighbour_residuals`: residuals and derivatives.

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
    """
    rows, cols = grid.shape[:2]
    out = np.full((rows, cols), np.nan)
    deriv = np.full((rows, cols, 5, 2), np.nan)
    for reach, degree, need in ((1, 2, 7), (2, 3, 8)):
        offs = np.array([(dr, dc) for dr in range(-reach, reach + 1)
                         for dc in range(-reach, reach + 1) if dr or dc], dtype=float)
        pad = np.full((rows + 2 * reach, cols + 2 * reach, 2), np.nan)
        pad[reach:-reach, reach:-reach] = np.where(valid[..., None], grid, np.nan)
        nb = np.stack([pad[reach + int(dr):reach + int(dr) + rows,
                           reach + int(dc):reach + int(dc) + cols] for dr, dc in offs],
                      axis=2)  # (rows, cols, K, 2)
        ok = np.all(np.isfinite(nb), axis=-1)
        todo = np.isnan(out) & (ok.sum(axis=-1) >= need)
        if not todo.any():
            continue
        y, x = offs[:, 0], offs[:, 1]
        powers = [(i, n - i) for n in range(degree + 1) for i in range(n + 1)]
        A = np.stack([x ** i * y ** j for i, j in powers], axis=-1)  # (K, P), P = 6 or 10
        # Near neighbours weigh more: the quadratic is a local model.
        w = ok[todo] * np.exp(-0.5 * (x * x + y * y))  # (M, K)
        rel = np.nan_to_num(nb[todo]) - grid[todo][:, None]  # (M, K, 2)
        # A faint ridge on the higher terms: along a grid edge x³ or y³ are not determined
        # by three rows, and need not be.
        ridge = np.diag([(0.0, 0.0, 1e-6, 1e-3)[i + j] for i, j in powers])
        N = np.einsum("mk,ki,kj->mij", w, A, A) + ridge
        rhs = np.einsum("mk,ki,mkd->mid", w, A, rel)
        ev = np.linalg.eigvalsh(N)  # N is symmetric positive semi-definite
        good = ev[:, 0] > 1e-8 * ev[:, -1]  # neighbours not all on one line
        coef = np.linalg.solve(np.where(good[:, None, None], N, np.eye(A.shape[1])), rhs)
        res = np.where(good, np.linalg.norm(coef[:, 0], axis=-1), np.nan)  # value at (0, 0)
        # u_x, u_y, u_xx = 2 c(x²), u_xy = c(xy), u_yy = 2 c(y²)
        scale = {(1, 0): 1.0, (0, 1): 1.0, (2, 0): 2.0, (1, 1): 1.0, (0, 2): 2.0}
        d = np.stack([scale[q] * coef[:, powers.index(q)] for q in scale], axis=1)
        sub, sub_d = out[todo], deriv[todo]
        sub[good], sub_d[good] = res[good], d[good]
        out[todo], deriv[todo] = sub, sub_d
    return out, deriv


def curvature_bias(img: np.ndarray, uv: np.ndarray, radius: np.ndarray,
                   derivatives: np.ndarray) -> np.ndarray:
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
    planes, (x0, y0) = _window_planes(img, uv, radius)
    grads = np.ascontiguousarray(planes[..., 1:])
    p = _HALF_DISC[None] * radius[:, None, None]  # (M, K, 2)
    c = (uv - (x0, y0))[:, None]
    J = bilinear_samples(grads, c + p) - bilinear_samples(grads, c - p)  # (M, K, 2)
    hp = np.einsum("mki,mjil,mkl->mkj", p, S, p)  # (M, K, 2): h(p)
    N = np.einsum("mki,mkj->mij", J, J)
    b = np.einsum("mki,mkj,mkj->mi", J, J, hp)
    valid = np.abs(det) > 1e-9
    sol = np.linalg.solve(N + 1e-9 * np.eye(2), b[..., None])[..., 0]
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
    uv, last, asym, contrast = symmetric_corners(img, uv0, radius)
    # The windows again, from the refined grid: a saddle's centre of symmetry depends a
    # little on its window (blur, curvature), so windows sized from the finder's rough grid
    # made the corners depend on where the finder put them (up to 0.03 px between a search
    # at full and at half size); sized from the refined grid they do not.
    sane = np.linalg.norm(uv - uv0, axis=1) <= MAX_MOVE * spacing.reshape(-1)
    spacing, want, radius2 = _symmetry_windows(
        img, np.where(sane[:, None], uv, uv0).reshape(rows, cols, 2))
    again = np.nonzero(sane & (np.abs(radius2 - radius) > 1e-3))[0]
    if len(again):
        redo = symmetric_corners(img, uv[again], radius2[again])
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
        res, derivatives = local_grid_maps(grid, why == "")
        excess = np.where(why == "", res / limit, np.nan)
        if not np.any(excess > 1.0):
            break
        r, c = np.unravel_index(np.nanargmax(excess), res.shape)
        why[r, c] = (f"off the prediction from its grid neighbours ({res[r, c]:.2f} px "
                     f"> {limit[r, c]:.2f})")
    # The last pass had no outlier left: its NaNs are the corners it could not check.
    why[(why == "") & np.isnan(res)] = "too few verified neighbours to check it"
    # The verified corners' local maps are those of verified neighbours: they say how the
    # grid bends at each, and so how far its centre of symmetry is off the corner.
    ok = (why == "").reshape(-1)
    flat = grid.reshape(-1, 2)
    flat[ok] -= curvature_bias(img, flat[ok], radius[ok], derivatives.reshape(-1, 5, 2)[ok])
    return flat.reshape(rows, cols, 2), why


# --------------------------------------------------------------------------------------
# ChArUco
# --------------------------------------------------------------------------------------

_CHARUCO_DETECTORS: dict[str, object] = {}


def _detect_charuco(img: np.ndarray, board: CharucoBoard, settings: DetectorSettings):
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


# --------------------------------------------------------------------------------------
# Zhang's pattern of separate squares
# --------------------------------------------------------------------------------------


def _find_quads(img: np.ndarray):
    """Dark convex quadrilaterals: list of (4, 2) corner arrays (image order) and areas."""
    quads, areas = [], []
    blurred = cv2.GaussianBlur(img, (3, 3), 0)
    h, w = img.shape
    block = int(max(15, (min(h, w) // 8) | 1))
    masks = [
        cv2.threshold(blurred, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)[1],
        cv2.adaptiveThreshold(blurred, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV,
                              block, 10),
    ]
    results = []
    for mask in masks:
        contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
        quads, areas = [], []
        for c in contours:
            a = cv2.contourArea(c)
            if a < 30 or a > 0.05 * h * w:
                continue
            peri = cv2.arcLength(c, True)
            poly = cv2.approxPolyDP(c, 0.06 * peri, True)
            if len(poly) != 4 or not cv2.isContourConvex(poly):
                continue
            pa = cv2.contourArea(poly)
            if pa <= 0 or abs(a - pa) > 0.2 * pa:
                continue
            p = poly.reshape(4, 2).astype(np.float64)
            sides = np.linalg.norm(p - np.roll(p, -1, axis=0), axis=1)
            if sides.min() < 0.3 * sides.max():
                continue
            if np.any(p <= 1) or np.any(p[:, 0] >= w - 2) or np.any(p[:, 1] >= h - 2):
                continue
            quads.append(p)
            areas.append(pa)
        results.append((quads, np.asarray(areas)))
    return results


def _largest_cluster(quads, areas, n_expected):
    """Quads forming the biggest group of similar-sized neighbours."""
    n = len(quads)
    if n == 0:
        return []
    centres = np.array([q.mean(axis=0) for q in quads])
    size = np.sqrt(areas)
    d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    ratio = size[:, None] / size[None]
    link = (d < 2.6 * np.maximum(size[:, None], size[None])) & (ratio > 0.5) & (ratio < 2.0)
    # Remove duplicates (the same square found as two contours)
    parent = np.arange(n)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(link, 1)), strict=True):
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[ri] = rj
    roots = np.array([find(i) for i in range(n)])
    labels, counts = np.unique(roots, return_counts=True)
    # Prefer the cluster with the expected count, else the largest one.
    exact = labels[counts == n_expected]
    lab = exact[0] if len(exact) else labels[np.argmax(counts)]
    keep = np.nonzero(roots == lab)[0]
    # Drop near-duplicate centres (nested contours of one square).
    out = []
    for i in keep[np.argsort(-areas[keep])]:
        if all(np.linalg.norm(centres[i] - centres[j]) > 0.5 * size[i] for j in out):
            out.append(i)
    return sorted(out)


def _grid_from_centres(centres: np.ndarray, cols: int, rows: int):
    """Integer grid coordinates (a along one hull side, b along the next) of the centres."""
    hull = cv2.convexHull(centres.astype(np.float32)).reshape(-1, 2)
    peri = cv2.arcLength(hull.reshape(-1, 1, 2), True)
    corners4 = None
    for eps in (0.01, 0.02, 0.03, 0.05, 0.08):
        poly = cv2.approxPolyDP(hull.reshape(-1, 1, 2), eps * peri, True).reshape(-1, 2)
        if len(poly) == 4:
            corners4 = poly.astype(np.float64)
            break
    if corners4 is None:
        return None
    for na, nb in ((cols, rows), (rows, cols)) if cols != rows else ((cols, rows),):
        dst = np.array([[0, 0], [na - 1, 0], [na - 1, nb - 1], [0, nb - 1]], dtype=np.float64)
        for shift in (0, 1):
            src = np.roll(corners4, -shift, axis=0)
            H = cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))
            g = cv2.perspectiveTransform(centres.reshape(-1, 1, 2), H).reshape(-1, 2)
            gi = np.rint(g).astype(int)
            if np.abs(g - gi).max() > 0.35:
                continue
            if gi[:, 0].min() < 0 or gi[:, 0].max() >= na or gi[:, 1].min() < 0 \
                    or gi[:, 1].max() >= nb:
                continue
            flat = gi[:, 1] * na + gi[:, 0]
            if len(np.unique(flat)) != na * nb:
                continue
            return gi, na, nb
    return None


def _edge_refine(img: np.ndarray, quads: np.ndarray, iterations: int = 2,
                 half_width: float = 3.0) -> np.ndarray:
    """Sub-pixel corners of dark quads by line fits to their 4 edges.

    Parameters
    ----------
    quads : array, shape (Q, 4, 2)
        Approximate corners, consecutive around each quad.

    Returns
    -------
    refined : array, shape (Q, 4, 2)
    """
    imgf = img.astype(np.float32)
    t = np.linspace(0.18, 0.82, 15)
    s = np.arange(-half_width, half_width + 1e-9, 0.25)
    ds = s[1] - s[0]
    q = quads.astype(np.float64)
    for _ in range(iterations):
        p0 = q
        p1 = np.roll(q, -1, axis=1)
        d = p1 - p0
        length = np.linalg.norm(d, axis=-1, keepdims=True)
        u = d / length
        # Outward normal: depends on the quad's winding (centroid side).
        nrm = np.stack([u[..., 1], -u[..., 0]], axis=-1)
        centre = q.mean(axis=1, keepdims=True)
        mid = 0.5 * (p0 + p1)
        sign = np.sign(np.sum((mid - centre) * nrm, axis=-1, keepdims=True))
        nrm = nrm * sign
        base = p0[..., None, :] + t[None, None, :, None] * d[..., None, :]  # (Q,4,T,2)
        pts = base[..., None, :] + s[None, None, None, :, None] * nrm[..., None, None, :]
        prof = bilinear_samples(imgf, pts)  # (Q,4,T,S) dark → bright
        lo = prof[..., :3].mean(axis=-1, keepdims=True)
        hi = prof[..., -3:].mean(axis=-1, keepdims=True)
        contrast = hi - lo
        good = contrast[..., 0] > 10
        z = np.clip((prof - lo) / np.where(np.abs(contrast) < 1e-6, 1.0, contrast), 0.0, 1.0)
        # Area method: for a step at s_e, ∫ z ds over [s0 - ds/2, s1 + ds/2] = s1 + ds/2 - s_e
        s_edge = (s[-1] + 0.5 * ds) - z.sum(axis=-1) * ds  # (Q,4,T)
        edge_pts = base + s_edge[..., None] * nrm[..., None, :]
        # Total least-squares line per edge (weights: good samples only)
        wgt = good.astype(np.float64)
        wsum = np.maximum(wgt.sum(axis=-1, keepdims=True), 1e-9)
        c = (edge_pts * wgt[..., None]).sum(axis=-2) / wsum  # (Q,4,2)
        r = edge_pts - c[..., None, :]
        cov = np.einsum("qetw,qetx->qewx", r * wgt[..., None], r)
        _, vecs = np.linalg.eigh(cov)
        direction = vecs[..., :, 1]  # largest eigenvalue
        normal = np.stack([-direction[..., 1], direction[..., 0]], axis=-1)
        off = np.sum(normal * c, axis=-1)
        # Corner k = intersection of edge k-1 and edge k.
        n_prev = np.roll(normal, 1, axis=1)
        o_prev = np.roll(off, 1, axis=1)
        A = np.stack([n_prev, normal], axis=-2)  # (Q,4,2,2)
        b = np.stack([o_prev, off], axis=-1)
        det = np.linalg.det(A)
        ok = (np.abs(det) > 1e-6) & np.all(good.sum(axis=-1) >= 4, axis=1)[:, None]
        sol = np.linalg.solve(np.where(ok[..., None, None], A, np.eye(2)), b[..., None])[..., 0]
        q = np.where(ok[..., None], sol, q)
    return q


def _detect_zhang(img: np.ndarray, board: ZhangBoard):
    n_sq = board.cols * board.rows
    best_reason = "no dark squares found"
    for quads, areas in _find_quads(img):
        keep = _largest_cluster(quads, areas, n_sq)
        if len(keep) != n_sq:
            best_reason = (f"found {len(keep)} of the {n_sq} squares of the "
                           f"{board.size_text} pattern")
            continue
        qs = np.array([quads[i] for i in keep])
        centres = qs.mean(axis=1)
        res = _grid_from_centres(centres, board.cols, board.rows)
        if res is None:
            best_reason = f"the {n_sq} squares do not form a {board.size_text} grid"
            continue
        gi, na, nb = res
        ordered = _order_zhang(qs, centres, gi, na, nb, board)
        if ordered is None:
            best_reason = "could not orient the grid of squares"
            continue
        refined = _edge_refine(img, ordered.reshape(-1, 4, 2))
        return refined.reshape(-1, 2), ""
    return None, best_reason


def _order_zhang(qs, centres, gi, na, nb, board: ZhangBoard):
    """Map grid indices to Model.txt's (c, r) and order each square's corners."""
    cols, rows = board.cols, board.rows
    # Affine fit centre ≈ origin + a e_a + b e_b for the image directions of the grid axes.
    A = np.column_stack([gi.astype(float), np.ones(len(gi))])
    coef, *_ = np.linalg.lstsq(A, centres, rcond=None)
    e_a, e_b = coef[0], coef[1]
    best = None
    for swap in (False, True):
        n1, n2 = (nb, na) if swap else (na, nb)
        if (n1, n2) != (cols, rows):
            continue
        for fa in (False, True):
            for fb in (False, True):
                ga = gi[:, 1] if swap else gi[:, 0]
                gb = gi[:, 0] if swap else gi[:, 1]
                va = e_b if swap else e_a
                vb = e_a if swap else e_b
                c = (n1 - 1 - ga) if fa else ga
                r = (n2 - 1 - gb) if fb else gb
                e_c = -va if fa else va
                e_r = -vb if fb else vb
                # Model: x along +c, y along -r; seen from the front cross(e_x, e_y) > 0.
                if _cross(e_c, -e_r) <= 0:
                    continue
                score = e_c[0] / (np.linalg.norm(e_c) + 1e-12)
                if best is None or score > best[0] + 1e-9:
                    best = (score, c, r, e_c, e_r)
    if best is None:
        return None
    _, c, r, e_c, e_r = best
    order = np.argsort(r * cols + c)
    qs = qs[order]
    # Corner order in a square: (left, -y side), (right, -y side), (right, y0), (left, y0);
    # the -y side is towards +r.  Local coordinates in the (e_c, e_r) basis:
    M = np.linalg.inv(np.column_stack([e_c, e_r]))
    rel = (qs - qs.mean(axis=1, keepdims=True)) @ M.T  # (Q,4,2) in (dc, dr)
    targets = np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]], dtype=float)
    out = np.empty_like(qs)
    for k in range(len(qs)):
        score = rel[k] @ targets.T  # (4 corners, 4 targets)
        # Best cyclic assignment keeping the winding.
        best_s, best_perm = -np.inf, None
        for perm in _CORNER_PERMS:
            sc = score[perm, np.arange(4)].sum()
            if sc > best_s:
                best_s, best_perm = sc, perm
        out[k] = qs[k][best_perm]
    return out


_CORNER_PERMS = [np.roll(np.arange(4), -k) for k in range(4)] + [
    np.roll(np.arange(4)[::-1], -k) for k in range(4)]


# --------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------


def _settings(settings: DetectorSettings | None, options: dict) -> DetectorSettings:
    """``settings`` (default: no blur check) with ``options`` overriding single fields."""
    if settings is None:
        settings = DetectorSettings(blur_threshold=None)
    return replace(settings, **options) if options else settings


def _with_blur_check(det: Detection, thr: float | None) -> Detection:
    """``det``, marked not found when its corners' sharpness is below ``thr``."""
    if det.found and thr and det.sharpness < thr:
        det.found = False
        det.reason = f"blurred (variance of Laplacian {det.sharpness:.1f} < {thr:g})"
    return det


def rough_detection(image_gray: np.ndarray, board: ChessBoard | str,
                    settings: DetectorSettings | None = None, **options) -> Detection:
    """The grid finder's corners of a whole chessboard, not refined and not checked.

    Step 1 of :func:`detect` alone (module doc): the corners, in canonical order, lie within
    about a pixel of the verified ones (at half size with ``settings.coarse_first``), which
    is enough to choose views by where the board is (:mod:`rig.io.prescreen`);
    ``detect(img, board, settings, start=rough.corners)`` then refines and checks them as
    :func:`detect` would its own (the windows are sized from the refined grid,
    :func:`verified_corners`, so the corners do not depend on the start).  The blur check
    is made on them.  Only for a chessboard and the grid finder (``chessboard_method``
    ``"auto"`` or ``"grid"``); a partial grid counts as not found.

    Returns
    -------
    Detection
        ``found`` with every corner (``ids`` ``0 … n - 1``), or not with the finder's reason.
    """
    board = parse_board(board)
    settings = _settings(settings, options)
    if not isinstance(board, ChessBoard) or settings.chessboard_method not in ("auto", "grid"):
        raise ValueError(f"rough_detection needs a chessboard and the grid finder, not "
                         f"{board.spec} with chessboard_method={settings.chessboard_method!r}")
    img = _as_gray(image_gray)
    size = (img.shape[1], img.shape[0])
    grid0, reason = _initial_chessboard(img, board, replace(settings, partial_chessboard=False))
    if grid0 is None or grid0.shape[:2] != (board.rows, board.cols):
        return Detection(found=False, reason=reason or f"no {board.size_text} chessboard "
                         "found (only part of it)", sharpness=sharpness(img), image_size=size)
    corners = grid0.reshape(-1, 2)[_canonical_order(grid0, img, board)]
    det = Detection(corners=corners, ids=np.arange(board.n_points, dtype=np.int64),
                    found=True, sharpness=sharpness(img, corners), image_size=size)
    return _with_blur_check(det, settings.blur_threshold)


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
        A chessboard's corners from :func:`rough_detection` of this image: refined and
        checked in place of the grid finder's (the finder is not run).

    Returns
    -------
    Detection
        ``found`` False with a ``reason`` when the board is missing or (if a blur threshold
        is set) the image is blurred.
    """
    board = parse_board(board)
    settings = _settings(settings, options)
    img = _as_gray(image_gray)
    size = (img.shape[1], img.shape[0])
    dropped: list[tuple[int, str]] = []
    if start is not None and not isinstance(board, ChessBoard):
        raise ValueError(f"a start needs a chessboard, not {board.spec}")
    if isinstance(board, ChessBoard):
        corners, ids, dropped, reason = _detect_chessboard(img, board, settings, start)
    elif isinstance(board, CharucoBoard):
        corners, ids, reason = _detect_charuco(img, board, settings)
    elif isinstance(board, ZhangBoard):
        corners, reason = _detect_zhang(img, board)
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
    return _with_blur_check(det, settings.blur_threshold)
