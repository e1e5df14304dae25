"""A calibrated stereo rig: its cameras and extrinsics, epipolar geometry, projection.

Triangulation (:mod:`rig.stereo.triangulate`) and rectification (:mod:`rig.stereo.rectify`)
are free functions of a rig; :class:`StereoRig` offers them as methods.

Conventions
-----------
- Extrinsics as OpenCV's ``stereoCalibrate``: ``X_right = R @ X_left + T``, i.e. ``(R, T)``
  is ``T_right_left``.  Metres, radians, pixels.
- Triangulated points are returned in the LEFT camera frame (``X_left``).
- ``E = [T]_x R`` so that ``x_rightᵀ E x_left = 0`` for ideal normalized homogeneous
  coordinates ``x = (X/Z, Y/Z, 1)``; ``F = K_right⁻ᵀ E K_left⁻¹`` so that
  ``ũ_rightᵀ F ũ_left = 0`` for ideal (undistorted) homogeneous pixels ``ũ = K x``, with the
  skew of each camera's ``K``.

Every function is vectorized over N points: arrays are ``(N, 2)`` pixels or ``(N, 3)`` points.
"""

from __future__ import annotations

import numpy as np

from calibration.camera import CameraModel
from calibration.errors import InvalidInputError
from calibration.poses import check_rotation, invert_transform, skew_matrix, transform_from_rt
from rig.stereo.checks import checked_points
from rig.stereo.rectify import (
    Rectification,
    RectificationChoice,
    VerticalDisparity,
    chosen_rectification,
    rectify,
    rectify_points,
    vertical_disparity,
)
from rig.stereo.triangulate import Triangulation, triangulate

# --------------------------------------------------------------------------------------
# The rig
# --------------------------------------------------------------------------------------


class StereoRig:
    """Two calibrated cameras and the pose of the right one relative to the left one.

    Parameters
    ----------
    left, right : CameraModel
        Intrinsics and distortion of each camera.
    R : array, shape (3, 3)
        Rotation of ``T_right_left``: ``X_right = R @ X_left + T``.
    T : array, shape (3,) or (3, 1)
        Translation of ``T_right_left`` (metres); its norm is the baseline.
    meta : dict, optional
        Provenance (``model``, ``inputs``, ``package_version``, ``date``, ``command_line``,
        anything else JSON-serializable); written to the project's JSON files.
    uncertainty : dict, optional
        Standard deviations / covariances of the calibration, any JSON-serializable content
        (numpy arrays are written as lists).
    rectification_choice : RectificationChoice, optional
        The rectification its files carry (:func:`rig.stereo.rectify.chosen_rectification`);
        default ``RectificationChoice()`` (a pinhole up to 120°, lat-long beyond).

    Raises
    ------
    InvalidInputError
        Cameras that are not :class:`CameraModel`, ``R`` not a rotation, ``T`` not 3 finite
        non-zero values.
    """

    def __init__(self, left: CameraModel, right: CameraModel, R, T,
                 meta: dict | None = None, uncertainty: dict | None = None,
                 rectification_choice: RectificationChoice | None = None):
        for name, cam in (("left", left), ("right", right)):
            if not isinstance(cam, CameraModel):
                raise InvalidInputError(
                    f"{name} must be a calibration.CameraModel, got {type(cam).__name__}"
                )
        R = check_rotation(R, name="R (stereo extrinsics, X_right = R X_left + T)")
        T = np.asarray(T, dtype=float)
        if T.size != 3 or not np.all(np.isfinite(T)):
            raise InvalidInputError(f"T must be 3 finite values (metres), got {T.shape}")
        T = T.reshape(3)
        if not np.any(T):
            raise InvalidInputError("T is zero: the two cameras must be apart (baseline > 0)")
        if meta is not None and not isinstance(meta, dict):
            raise InvalidInputError(f"meta must be a dict or None, got {type(meta).__name__}")
        if uncertainty is not None and not isinstance(uncertainty, dict):
            raise InvalidInputError(
                f"uncertainty must be a dict or None, got {type(uncertainty).__name__}"
            )
        self.left = left
        self.right = right
        self.R = R
        self.T = T
        self.meta: dict = dict(meta) if meta else {}
        self.uncertainty: dict = dict(uncertainty) if uncertainty else {}
        if rectification_choice is not None and not isinstance(rectification_choice,
                                                               RectificationChoice):
            raise InvalidInputError("rectification_choice must be a RectificationChoice, got "
                                    f"{type(rectification_choice).__name__}")
        self.rectification_choice = rectification_choice or RectificationChoice()

    def __repr__(self) -> str:
        return (f"StereoRig(baseline={self.baseline:.6f} m, left=({self.left.summary()}), "
                f"right=({self.right.summary()}))")

    # -- geometry --------------------------------------------------------------------

    @property
    def baseline(self) -> float:
        """Distance between the optical centres, ``|T|`` (metres)."""
        return float(np.linalg.norm(self.T))

    @property
    def T_right_left(self) -> np.ndarray:
        """Homogeneous transform, shape (4, 4), mapping left-frame points into the right frame."""
        return transform_from_rt(self.R, self.T)

    @property
    def T_left_right(self) -> np.ndarray:
        """Homogeneous transform, shape (4, 4), mapping right-frame points into the left frame."""
        return invert_transform(self.T_right_left)

    @property
    def E(self) -> np.ndarray:
        """Essential matrix ``[T]_x R``, shape (3, 3): ``x_rᵀ E x_l = 0`` (normalized coords)."""
        return skew_matrix(self.T) @ self.R

    @property
    def F(self) -> np.ndarray:
        """Fundamental matrix ``K_r⁻ᵀ E K_l⁻¹``, shape (3, 3), on ideal (undistorted) pixels.

        ``ũ_rᵀ F ũ_l = 0`` with ``ũ = K (X/Z, Y/Z, 1)`` including each camera's skew; raw
        pixels must be undistorted first (:meth:`CameraModel.undistort`).
        """
        Kl_inv = np.linalg.inv(self.left.K)
        Kr_inv = np.linalg.inv(self.right.K)
        return Kr_inv.T @ self.E @ Kl_inv

    def to_opencv(self) -> dict:
        """OpenCV's ``M1 D1 M2 D2 R T`` (D as (5,) with k3 = 0) and ``image_size``."""
        M1, D1 = self.left.to_opencv()
        M2, D2 = self.right.to_opencv()
        return {"M1": M1, "D1": D1, "M2": M2, "D2": D2, "R": self.R.copy(),
                "T": self.T.copy(), "image_size": self.left.image_size}

    # -- projection ------------------------------------------------------------------

    def project(self, X_left: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels of left-frame points in both images.

        Parameters
        ----------
        X_left : array, shape (N, 3)

        Returns
        -------
        uv_left, uv_right : array, shape (N, 2)
        """
        X_left = checked_points("X_left", X_left, 3)
        return self.left.project(X_left), self.right.project(X_left @ self.R.T + self.T)

    # -- triangulation and rectification ---------------------------------------------

    def triangulate(self, uv_left, uv_right, pixel_sigma: float = 0.3,
                    max_iterations: int = 20) -> Triangulation:
        """Optimal triangulation of correspondences: :func:`rig.stereo.triangulate.triangulate`.

        Parameters
        ----------
        uv_left, uv_right : array, shape (N, 2)
            Observed (distorted) pixels of the same points in each image.
        pixel_sigma : float
            Standard deviation of the pixel noise per coordinate (pixels).
        max_iterations : int
            Gauss–Newton iterations at most.

        Returns
        -------
        Triangulation
            Points in the left camera frame, reprojection errors, covariances, flags.
        """
        return triangulate(self, uv_left, uv_right, pixel_sigma=pixel_sigma,
                           max_iterations=max_iterations)

    def rectify(self, alpha: float = 0.0, new_image_size: tuple[int, int] | None = None,
                zero_disparity: bool = True, maps: bool = True) -> Rectification:
        """Bouguet rectification: :func:`rig.stereo.rectify.rectify` (same parameters)."""
        return rectify(self, alpha=alpha, new_image_size=new_image_size,
                       zero_disparity=zero_disparity, maps=maps)

    def chosen_rectification(self, maps: bool = True):
        """The rectification of :attr:`rectification_choice`: a :class:`Rectification` or
        a :class:`rig.stereo.rectify_latlon.LatLonRectification`
        (:func:`rig.stereo.rectify.chosen_rectification`)."""
        return chosen_rectification(self, maps=maps)

    def rectify_points(self, uv_left, uv_right, rectification: Rectification | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Rectified pixels (N, 2) of observed pixels: :func:`rig.stereo.rectify.rectify_points`."""
        return rectify_points(self, uv_left, uv_right, rectification)

    def vertical_disparity(self, uv_left, uv_right,
                           rectification: Rectification | None = None) -> VerticalDisparity:
        """Disparity across the epipolar lines: :func:`rig.stereo.rectify.vertical_disparity`."""
        return vertical_disparity(self, uv_left, uv_right, rectification)


__all__ = ["StereoRig"]
