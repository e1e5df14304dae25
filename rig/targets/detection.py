"""What a detection returns, and the settings that make it.

:func:`rig.targets.detect` returns a :class:`Detection`: corner pixels ``(N, 2)`` (``(0, 0)``
is the centre of the top-left pixel, as OpenCV), their ``ids`` (indices into
``board.object_points()``), a success flag and, on failure, the reason; for chessboards
also the corners it dropped and why (``dropped_ids``, ``dropped_reasons``).  A view may so
be partial: downstream code pairs and calibrates by ``ids``.

:class:`DetectorSettings` chooses the grid finder and the options around it;
:meth:`DetectorSettings.key` names them, :data:`DETECTOR_VERSION` and every limit of the
corner checks and of the grid finder (the detection cache's key).

Blur
----
:func:`rig.targets.image.sharpness` is the variance of the Laplacian over the board's
bounding box when the board was found, else over the whole image.
:data:`DEFAULT_BLUR_THRESHOLD` (= 100) is the default below which the detection passes
reject a frame as blurred (:func:`with_blur_check`); pass ``blur_threshold=`` to change it
(``None`` or 0 disables the check).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from rig.targets import grid as grid_finder
from rig.targets.boards import Board, parse_board
from rig.targets.saddles import (
    HALF_DISC_SAMPLES,
    MAX_ASYMMETRY,
    MAX_FINAL_STEP,
    MAX_MOVE,
    MAX_NEIGHBOUR_RESIDUAL,
    MAX_SYMMETRY_RADIUS,
    MIN_CHESSBOARD_CORNERS,
    MIN_RELATIVE_CONTRAST,
    NEIGHBOUR_RESIDUAL_FRACTION,
    SYMMETRY_RADIUS,
)

__all__ = [
    "CHESSBOARD_METHODS",
    "COARSE_MIN_WIDTH",
    "DEFAULT_BLUR_THRESHOLD",
    "HALF_SIZE_MIN_WIDTH",
    "DETECTOR_VERSION",
    "Detection",
    "DetectorSettings",
    "settings_with",
    "with_blur_check",
]

#: Variance of the Laplacian below which a frame counts as blurred (module doc).
DEFAULT_BLUR_THRESHOLD = 100.0

#: Version of the detector's algorithms, part of :meth:`DetectorSettings.key`: bump it with
#: any change that moves a corner, so the detection cache does not serve stale ones.
DETECTOR_VERSION = 8


#: The choices of :attr:`DetectorSettings.chessboard_method`.
CHESSBOARD_METHODS = ("auto", "grid", "classic", "sb")

#: Narrowest image (px) that :attr:`DetectorSettings.coarse_first` searches at half size.
COARSE_MIN_WIDTH = 960

#: Narrowest image (px) whose grid is looked for at half size first, and taken from there
#: when every corner of the board is found at half size (:mod:`rig.targets.chessboard`).
#: A 640 × 480 frame's filters cost a third there (easy views: 8.2 → 5.2 ms a frame); on
#: the hard views of ``tests/bench/bench_detect_accuracy.py`` (13 × 12 boards, small
#: squares) two thirds are found whole at half size and the rest at full size, at the same
#: time a frame as before (11.7 against 11.6 ms).
HALF_SIZE_MIN_WIDTH = 640


@dataclass(frozen=True)
class DetectorSettings:
    """Options of :func:`rig.targets.detect` (part of the detection cache key).

    Attributes
    ----------
    chessboard_method : {"auto", "grid", "classic", "sb"}
        The grid finder: ``"auto"`` and ``"grid"``: ours,
        :func:`rig.targets.grid.find_chessboard_grid` (finds steep, small and distorted
        boards; its time per frame with the checks against classic's with
        ``cornerSubPix``: ``tests/bench/bench_detect_wide.py``; no OpenCV fallback: none
        paid, :mod:`rig.targets.chessboard`);
        ``"classic"``: ``cv2.findChessboardCorners``; ``"sb"``:
        ``cv2.findChessboardCornersSB`` with ACCURACY.  The corners are refined and
        checked the same way in every case (:mod:`rig.targets.saddles`).
    blur_threshold : float or None
        Minimum variance of the Laplacian (``None``/0: no check).
    min_charuco_corners : int
        Fewest ChArUco corners for a usable (partial) view.
    partial_chessboard : bool
        Also return a chessboard cut off by the image edge (``"auto"`` and ``"grid"``):
        its corners get the ids of one placement of the visible part on the board
        (:mod:`rig.targets.chessboard`, partial views), valid for ONE camera only (each
        view has its own pose; a shifted origin only moves it).  Never for a stereo pair,
        whose cameras must agree on the ids: only the one-camera path (:mod:`rig.monocular`)
        sets it.
    coarse_first : bool
        ``"auto"`` and ``"grid"``: look for the grid in the image at half size first when it
        is at least ``COARSE_MIN_WIDTH`` wide (the corners are then refined and checked at
        full size, as always), and at full size only where that finds no board.  About
        2× faster on large boards (1024×768: 27 against 56 ms a frame); the corners are the
        full-size path's to the refinement's tolerance (within 0.003 px: the windows are
        sized from the refined grid, :func:`rig.targets.saddles.verified_corners`).  Set
        by the long-recording
        pre-screening (:mod:`rig.detection.prescreen`).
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
                  HALF_DISC_SAMPLES)
        finder = (grid_finder.HESSIAN_SIGMA, grid_finder.MIN_RELATIVE_RESPONSE,
                  grid_finder.RING_RADIUS, grid_finder.MIN_RING_SYMMETRY,
                  grid_finder.GROW_TOLERANCE, grid_finder.MIN_FILL, grid_finder.MAX_SEEDS,
                  grid_finder.OVERSHOOT, grid_finder.MAX_STRAY_FILL)
        return (f"method={self.chessboard_method};blur={self.blur_threshold};"
                f"minch={self.min_charuco_corners};partial={self.partial_chessboard};"
                + (f"coarse={COARSE_MIN_WIDTH};" if self.coarse_first
                   else f"half={HALF_SIZE_MIN_WIDTH};")
                + f"v={DETECTOR_VERSION};"
                f"checks={','.join(f'{c:g}' for c in checks)};"
                f"grid={','.join(f'{c:g}' for c in finder)}")


@dataclass
class Detection:
    """Result of :func:`rig.targets.detect` on one image.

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
        Variance of the Laplacian (:func:`rig.targets.image.sharpness`).
    image_size : (int, int)
        ``(width, height)``.
    dropped_ids : array, shape (D,)
        Ids of the corners the detector found but dropped (chessboards: they failed a check
        of :mod:`rig.targets.saddles`), int64.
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


def settings_with(settings: DetectorSettings | None, options: dict) -> DetectorSettings:
    """``settings`` (default: no blur check) with ``options`` overriding single fields."""
    if settings is None:
        settings = DetectorSettings(blur_threshold=None)
    return replace(settings, **options) if options else settings


def with_blur_check(det: Detection, thr: float | None) -> Detection:
    """``det``, marked not found when its corners' sharpness is below ``thr``."""
    if det.found and thr and det.sharpness < thr:
        det.found = False
        det.reason = f"blurred (variance of Laplacian {det.sharpness:.1f} < {thr:g})"
    return det
