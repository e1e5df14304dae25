"""Calibration targets: board specifications and their detection in images.

The package's API is the detector's: :func:`detect` (any board, one grey image) and
:func:`rough_detection` (a chessboard's grid alone), their :class:`Detection` and
:class:`DetectorSettings`, :data:`DETECTOR_VERSION`, :data:`DEFAULT_BLUR_THRESHOLD` and
:func:`sharpness`.

Modules: :mod:`~rig.targets.boards` (board specs), :mod:`~rig.targets.detector` (the entry
point and the canonical corner order), :mod:`~rig.targets.detection` (the result and
settings types), :mod:`~rig.targets.chessboard` (the grid, partial views),
:mod:`~rig.targets.grid` (our grid finder), :mod:`~rig.targets.saddles` (corner refinement
and checks), :mod:`~rig.targets.charuco`, :mod:`~rig.targets.squares` (Zhang's pattern),
:mod:`~rig.targets.image` (grey images, sharpness), :mod:`~rig.targets.sampling` (the
bilinear sampler).
"""

from rig.targets.chessboard import rough_detection
from rig.targets.detection import (
    DEFAULT_BLUR_THRESHOLD,
    DETECTOR_VERSION,
    Detection,
    DetectorSettings,
)
from rig.targets.detector import detect
from rig.targets.image import sharpness

__all__ = [
    "DEFAULT_BLUR_THRESHOLD",
    "DETECTOR_VERSION",
    "Detection",
    "DetectorSettings",
    "detect",
    "rough_detection",
    "sharpness",
]
