"""Camera calibration on point correspondences (no file or video I/O here).

The improved two-stage planar method of Mao, Zou & Zhu (2004) — ``model="mao2004"`` — and
Zhang's method (2000) — ``model="zhang2000"`` — share one camera model
(:class:`CameraModel`, distortion in OpenCV order ``(k1, k2, p1, p2)``).
"""

from .calibrate import CalibrationResult, RejectedCorner, calibrate_camera
from .camera import INTRINSIC_NAMES, LENSES, CameraModel, intrinsic_names, project_views
from .errors import (
    CalibrationError,
    ConvergenceError,
    DegenerateConfigurationError,
    DegenerateViewError,
    InvalidInputError,
    TooFewViewsError,
)
from .lens_selection import LensSelection, select_lens
from .lenses import distort
from .poses import (
    check_rotation,
    check_transform,
    invert_transform,
    look_at,
    nearest_rotation,
    rotation_from_rvec,
    rvec_from_rotation,
    transform_from_rt,
    transform_from_rvec,
)
from .stage1 import CentreRule
from .stereo import StereoCalibrationResult, calibrate_stereo, epipolar_distances

__all__ = [
    "CalibrationResult",
    "CentreRule",
    "RejectedCorner",
    "calibrate_camera",
    "calibrate_stereo",
    "epipolar_distances",
    "LensSelection",
    "select_lens",
    "StereoCalibrationResult",
    "INTRINSIC_NAMES",
    "LENSES",
    "intrinsic_names",
    "CalibrationError",
    "CameraModel",
    "ConvergenceError",
    "DegenerateConfigurationError",
    "DegenerateViewError",
    "InvalidInputError",
    "TooFewViewsError",
    "check_rotation",
    "check_transform",
    "distort",
    "invert_transform",
    "look_at",
    "nearest_rotation",
    "project_views",
    "rotation_from_rvec",
    "rvec_from_rotation",
    "transform_from_rt",
    "transform_from_rvec",
]
