"""Pre-screening of long recordings: which frame pairs the detection pass decodes and searches.

A 2-minute 30 fps recording holds 3600 pairs, of which neighbours are near-duplicates (the
board moves a few pixels per frame); the calibration keeps at most ``max_views`` (40) of
them (:func:`rig.detection.selection.choose_views`).  Detecting all of them
costs about 25 ms per pair and core; pre-screening picks the few worth detecting:

1. *Sample* (:func:`prescreen_stride`): every ``stride``-th pair, ``stride`` set so that
   about ``Prescreen.budget`` pairs are left (16 candidates per kept view by default: with
   8, 320 of a 3600-pair 1024×768 recording, the σ of fx came out 21 % above exhaustive
   detection's, with 640 5 % below; ``tests/bench/bench_long_recording.py``).  The
   pairs in between are skipped with ``cv2.VideoCapture.grab()`` without ``retrieve()``
   (no colour conversion and no copy; image files are not read at all).
2. *Skip while the board has not moved* (:class:`StillGate`): a sampled pair whose two
   thumbnails (the grey frame downscaled ``thumbnail_scale`` times by pixel area averaging)
   differ from those of the last pair sent to detection by less than ``still_threshold``
   grey levels (mean absolute difference, both views) is skipped: a board held still, or an
   empty scene, gives no new view.
3. The rest go through the full detector (:func:`rig.targets.detect`), and the view
   selection picks the kept views among them, as for exhaustive detection.
   For a chessboard (the grid finder) they are only *scanned*
   (:func:`rig.targets.rough_detection`: the grid at half size on frames at least
   960 px wide, not refined, not checked; about half a full detection's time), the views
   are chosen on the rough corners for the calibration's precision (the greedy A-optimal
   design, :mod:`rig.detection.view_design`; ``--views spread``: ROS's coverage spread),
   and only the views chosen, with a quarter more as spares, are refined and checked, on
   the surroundings of the board that the scan kept of their frames (no second decode;
   :func:`rig.detection.verification.verified_selection`): the same corners as a full
   detection's, about 50 of 600 pairs verified.

Pre-screening is the default above :func:`prescreen_threshold` pairs (:data:`AUTO_FACTOR` times
the budget: 2560 pairs for 640, about 85 s at 30 fps; :func:`auto_prescreen`, chosen in
:func:`rig.pipeline.calibrate_rig`).  Below it the stride would be 3 or less and every pair
detected costs at most a few times the pre-screening's decode-and-scan, so a short
recording (the tests', the demo's: tens of pairs) keeps the exhaustive pass and its results;
``rig calibrate --prescreen all`` detects every pair of a long one.

``tests/bench/bench_long_recording.py`` measures the wall time and the calibration's σ against
exhaustive detection of the same recording.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["AUTO_FACTOR", "Prescreen", "StillGate", "auto_prescreen", "prescreen_stride",
           "prescreen_threshold", "thumbnail"]

#: Pre-screen by default a recording of more than this many times the budget's pairs.
AUTO_FACTOR = 4


@dataclass(frozen=True)
class Prescreen:
    """Options of the pre-screening (module doc).

    Attributes
    ----------
    budget : int
        About how many pairs to decode and detect (≥ 1); the stride is
        ``ceil(n_pairs / budget)``.
    still_threshold : float
        Mean absolute thumbnail difference (grey levels, 0–255) below which a sampled pair
        counts as unchanged since the last detected one; 0 disables the gate.
    thumbnail_scale : int
        Downscale factor of the thumbnails (≥ 1).
    """

    budget: int = 640
    still_threshold: float = 1.0
    thumbnail_scale: int = 8

    def __post_init__(self):
        if self.budget < 1:
            raise ValueError(f"prescreen budget must be ≥ 1 pair, got {self.budget}")
        if self.still_threshold < 0:
            raise ValueError(f"prescreen still_threshold must be ≥ 0 grey levels, got "
                             f"{self.still_threshold}")
        if self.thumbnail_scale < 1:
            raise ValueError(f"prescreen thumbnail_scale must be ≥ 1, got {self.thumbnail_scale}")


def prescreen_stride(n_pairs: int, budget: int) -> int:
    """Step between sampled pairs so that about ``budget`` of ``n_pairs`` are sampled.

    Parameters
    ----------
    n_pairs, budget : int

    Returns
    -------
    int
        ``ceil(n_pairs / budget)``, at least 1.
    """
    return max(1, -(-int(n_pairs) // max(1, int(budget))))


def prescreen_threshold(budget: int = Prescreen.budget) -> int:
    """Most pairs a recording may hold and still be detected exhaustively by default.

    Parameters
    ----------
    budget : int
        The pre-screening's budget (default 640).

    Returns
    -------
    int
        :data:`AUTO_FACTOR` × ``budget`` (2560 for 640).
    """
    return AUTO_FACTOR * int(budget)


def auto_prescreen(n_pairs: int, above: int | None = None) -> Prescreen | None:
    """The default pre-screening of a recording of ``n_pairs`` pairs: on above a threshold.

    Parameters
    ----------
    n_pairs : int
        Pairs of the recording (a video's count from its header is close enough).
    above : int, optional
        The threshold (default :func:`prescreen_threshold` of the default budget).

    Returns
    -------
    Prescreen or None
        For more than ``above`` pairs, a budget of ``above // AUTO_FACTOR`` (``Prescreen()``
        at the default threshold; a lower one, as the tests give, samples fewer), else None
        (detect every pair).
    """
    above = prescreen_threshold() if above is None else int(above)
    return Prescreen(budget=max(1, above // AUTO_FACTOR)) if n_pairs > above else None


def thumbnail(gray: np.ndarray, scale: int) -> np.ndarray:
    """The grey image downscaled ``scale`` times by pixel-area averaging, float32.

    Parameters
    ----------
    gray : array, shape (H, W), uint8
    scale : int

    Returns
    -------
    array, shape (max(1, H // scale), max(1, W // scale)), float32
        Grey levels 0–255.  Area averaging also averages the sensor noise away, so an
        unchanged scene gives a difference well below one grey level.
    """
    h, w = gray.shape[:2]
    size = (max(1, w // scale), max(1, h // scale))
    return cv2.resize(gray, size, interpolation=cv2.INTER_AREA).astype(np.float32)


class StillGate:
    """Decides, pair by pair, whether the scene changed since the last pair let through.

    Parameters
    ----------
    threshold : float
        Mean absolute thumbnail difference (grey levels); 0 lets every pair through.
    scale : int
        Thumbnail downscale factor.
    """

    def __init__(self, threshold: float, scale: int):
        self.threshold = float(threshold)
        self.scale = int(scale)
        self._ref: tuple[np.ndarray, np.ndarray] | None = None

    def moved(self, gray_left: np.ndarray, gray_right: np.ndarray) -> bool:
        """True when either view differs from the last let-through pair (which it becomes).

        Parameters
        ----------
        gray_left, gray_right : array, shape (H, W), uint8

        Returns
        -------
        bool
        """
        if self.threshold <= 0:
            return True
        thumbs = (thumbnail(gray_left, self.scale), thumbnail(gray_right, self.scale))
        if self._ref is not None and all(
                a.shape == b.shape and float(np.mean(np.abs(a - b))) < self.threshold
                for a, b in zip(thumbs, self._ref, strict=True)):
            return False
        self._ref = thumbs
        return True
