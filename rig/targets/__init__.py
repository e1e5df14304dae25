"""Calibration targets: board specifications, their detection in images, target sheets.

The package's API is the detector's: :func:`detect` (any board, one grey image) and
:func:`rough_detection` (a chessboard's grid alone), their :class:`Detection` and
:class:`DetectorSettings`, :data:`DETECTOR_VERSION`, :data:`DEFAULT_BLUR_THRESHOLD` and
:func:`sharpness`; and the target sheets, :class:`TargetLayout` and :func:`detect_targets`.

Modules: :mod:`~rig.targets.boards` (board specs), :mod:`~rig.targets.detector` (the entry
point and the canonical corner order), :mod:`~rig.targets.detection` (the result and
settings types), :mod:`~rig.targets.chessboard` (the grid, partial views),
:mod:`~rig.targets.grid` (our grid finder), :mod:`~rig.targets.saddles` (corner refinement
and checks), :mod:`~rig.targets.charuco`, :mod:`~rig.targets.squares` (Zhang's pattern),
:mod:`~rig.targets.image` (grey images, sharpness), :mod:`~rig.targets.sampling` (the
bilinear sampler), :mod:`~rig.targets.kernels` (the per-corner loops, compiled),
:mod:`~rig.targets.scratch` (work arrays reused from frame to frame),
:mod:`~rig.targets.sheets` (target sheets and their detection).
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
from rig.targets.sheets import TargetLayout, detect_targets

__all__ = [
    "DEFAULT_BLUR_THRESHOLD",
    "DETECTOR_VERSION",
    "Detection",
    "DetectorSettings",
    "TargetLayout",
    "detect",
    "detect_targets",
    "rough_detection",
    "sharpness",
]
