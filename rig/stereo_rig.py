"""A calibrated stereo rig: epipolar geometry, optimal triangulation and rectification.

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

import os
from dataclasses import dataclass, field

import cv2
import numpy as np

from calibration.camera import CameraModel, distort, skew_matrix, undistort_normalized_points
from calibration.errors import InvalidInputError

#: Triangulation stops refining a point when its step is below this (relative) size.
_XTOL = 1e-10
#: ... or when its squared reprojection error decreases by less than this fraction.
_FTOL = 1e-14
#: Normalized coordinates are clipped to this magnitude so that nothing overflows.
_XY_LIMIT = 1e6
#: Newton steps of the undistortion giving the triangulation's starting point.
_START_UNDISTORT_ITERATIONS = 4


def _points(name: str, value, dim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise InvalidInputError(
            f"{name} must have shape (N, {dim}), got {arr.shape}; pass one row per point"
        )
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        raise InvalidInputError(
            f"{name} contains NaN or inf in rows {bad[:10].tolist()}; remove those points first"
        )
    return arr


def _pair(uv_left, uv_right) -> tuple[np.ndarray, np.ndarray]:
    uv_l = _points("uv_left", uv_left, 2)
    uv_r = _points("uv_right", uv_right, 2)
    if uv_l.shape != uv_r.shape:
        raise InvalidInputError(
            f"uv_left and uv_right must hold the same number of correspondences, got "
            f"{uv_l.shape[0]} and {uv_r.shape[0]}"
        )
    return uv_l, uv_r


def _homogeneous(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Triangulation:
    """Points triangulated by :meth:`StereoRig.triangulate`.

    Attributes
    ----------
    X_left : array, shape (N, 3)
        Points in the left camera frame (metres), minimizing the reprojection error in both
        images.
    error_left, error_right : array, shape (N,)
        Reprojection error of each point in each image (pixels, Euclidean norm).
    cov_left : array, shape (N, 3, 3)
        Covariance of each point (m²), ``pixel_sigma² (JᵀJ)⁻¹`` with ``J`` the 4×3 Jacobian
        of both projections at the optimum; NaN where ``JᵀJ`` is singular.
    in_front : array of bool, shape (N,)
        The point lies in front of both cameras (z > 0 in each frame).
    converged : array of bool, shape (N,)
        The refinement reached its tolerance with a well-conditioned ``JᵀJ``.
    pixel_sigma : float
        Standard deviation of the pixel noise (per coordinate) used for ``cov_left``.
    iterations : int
        Gauss–Newton iterations run (for the slowest point).
    """

    X_left: np.ndarray
    error_left: np.ndarray
    error_right: np.ndarray
    cov_left: np.ndarray
    in_front: np.ndarray
    converged: np.ndarray
    pixel_sigma: float
    iterations: int

    def __len__(self) -> int:
        return self.X_left.shape[0]

    @property
    def behind(self) -> np.ndarray:
        """Points behind at least one camera, shape (N,) bool."""
        return ~self.in_front

    @property
    def sigma_left(self) -> np.ndarray:
        """Standard deviations of x, y, z of each point (m), shape (N, 3)."""
        return np.sqrt(np.diagonal(self.cov_left, axis1=-2, axis2=-1))

    @property
    def rms_predicted(self) -> float:
        """Predicted RMS 3-D error (m): ``sqrt(mean(trace(cov)))`` over the finite ones."""
        tr = np.trace(self.cov_left, axis1=-2, axis2=-1)
        tr = tr[np.isfinite(tr)]
        return float(np.sqrt(np.mean(tr))) if tr.size else float("nan")

    @property
    def rms_reprojection(self) -> float:
        """RMS reprojection error over both images (pixels per point per image)."""
        if len(self) == 0:
            return float("nan")
        return float(np.sqrt(np.mean(np.concatenate([self.error_left, self.error_right]) ** 2)))


@dataclass(frozen=True)
class Rectification:
    """Bouguet rectification of a rig, as ``cv2.stereoRectify`` computes it.

    Attributes
    ----------
    R1, R2 : array, shape (3, 3)
        Rotations ``T_rect_cam`` of the left and right camera into their rectified frames.
    P1, P2 : array, shape (3, 4)
        Projection matrices of the rectified cameras, in the rectified LEFT frame
        (``P2[0, 3] = fx' Tx`` for a horizontal rig, ``P2[1, 3] = fy' Ty`` for a vertical one).
    Q : array, shape (4, 4)
        Disparity-to-depth matrix.
    roi_left, roi_right : tuple of 4 int
        Valid pixel rectangles ``(x, y, w, h)`` in the rectified images.
    image_size : (int, int)
        ``(width, height)`` of the rectified images.
    alpha : float
        The free scaling parameter used (0: only valid pixels, 1: all source pixels).
    map_left, map_right : tuple of 2 arrays, shape (height, width), float32, or None
        ``cv2.remap`` tables (x and y source coordinates of each rectified pixel); None when
        not computed (``maps=False``).
    """

    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    roi_left: tuple[int, int, int, int]
    roi_right: tuple[int, int, int, int]
    image_size: tuple[int, int]
    alpha: float
    map_left: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    map_right: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def vertical(self) -> bool:
        """The rig is vertical (cameras stacked): epipolar lines are image columns."""
        return abs(self.P2[1, 3]) > abs(self.P2[0, 3])

    def remap(self, image_left: np.ndarray, image_right: np.ndarray,
              interpolation: int = cv2.INTER_LINEAR) -> tuple[np.ndarray, np.ndarray]:
        """Rectify a pair of images with the remap tables (``cv2.remap``)."""
        if self.map_left is None or self.map_right is None:
            raise InvalidInputError(
                "this Rectification was computed without remap tables; call "
                "StereoRig.rectify(maps=True)"
            )
        return (cv2.remap(image_left, *self.map_left, interpolation),
                cv2.remap(image_right, *self.map_right, interpolation))


@dataclass(frozen=True)
class VerticalDisparity:
    """Residual disparity across the epipolar lines of rectified correspondences.

    Attributes
    ----------
    dy : array, shape (N,)
        ``y_right − y_left`` of the rectified points (pixels); ``x_right − x_left`` for a
        vertical rig.
    mean_abs, max_abs, rms : float
        Statistics of ``|dy|`` (pixels).
    """

    dy: np.ndarray
    mean_abs: float
    max_abs: float
    rms: float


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

    Raises
    ------
    InvalidInputError
        Cameras that are not :class:`CameraModel`, ``R`` not a rotation, ``T`` not 3 finite
        non-zero values.
    """

    def __init__(self, left: CameraModel, right: CameraModel, R, T,
                 meta: dict | None = None, uncertainty: dict | None = None):
        for name, cam in (("left", left), ("right", right)):
            if not isinstance(cam, CameraModel):
                raise InvalidInputError(
                    f"{name} must be a calibration.CameraModel, got {type(cam).__name__}"
                )
        R = np.asarray(R, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise InvalidInputError(f"R must be a finite 3×3 rotation matrix, got shape {R.shape}")
        ortho = np.max(np.abs(R.T @ R - np.eye(3)))
        if ortho > 1e-6 or np.linalg.det(R) <= 0:
            raise InvalidInputError(
                f"R is not a proper rotation (|RᵀR − I| = {ortho:.2e}, det = "
                f"{np.linalg.det(R):.6f}); project it with calibration.nearest_rotation or "
                "pass a rotation vector through calibration.rotation_from_rvec"
            )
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
        M = np.eye(4)
        M[:3, :3] = self.R
        M[:3, 3] = self.T
        return M

    @property
    def T_left_right(self) -> np.ndarray:
        """Homogeneous transform, shape (4, 4), mapping right-frame points into the left frame."""
        M = np.eye(4)
        M[:3, :3] = self.R.T
        M[:3, 3] = -self.R.T @ self.T
        return M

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
        X_left = _points("X_left", X_left, 3)
        return self.left.project(X_left), self.right.project(X_left @ self.R.T + self.T)

    def _residuals(self, X_left: np.ndarray, uv_l: np.ndarray, uv_r: np.ndarray,
                   jacobian: bool):
        """Stacked reprojection residuals (N, 4) and, optionally, their Jacobian (N, 4, 3)."""
        X_right = X_left @ self.R.T + self.T
        out_r = []
        out_J = []
        for cam, X, uv, R in ((self.left, X_left, uv_l, None),
                              (self.right, X_right, uv_r, self.R)):
            z = X[:, 2]
            z = np.where(np.abs(z) < 1e-300, 1e-300, z)
            inv_z = 1.0 / z
            xy = np.clip(X[:, :2] * inv_z[:, None], -_XY_LIMIT, _XY_LIMIT)
            if jacobian:
                xy_d, d_xy, _ = distort(xy, cam.dist, jacobian=True)
            else:
                xy_d = distort(xy, cam.dist)
            out_r.append(cam.pixels_from_distorted(xy_d) - uv)
            if jacobian:
                # ∂uv/∂xy = [[fx, γ], [0, fy]] @ ∂xy_d/∂xy, by hand (batched 2×2 products are
                # slow in numpy), then ∂xy/∂X_cam = [[1/z, 0, −x/z], [0, 1/z, −y/z]].
                g00 = cam.fx * d_xy[:, 0, 0] + cam.skew * d_xy[:, 1, 0]
                g01 = cam.fx * d_xy[:, 0, 1] + cam.skew * d_xy[:, 1, 1]
                g10 = cam.fy * d_xy[:, 1, 0]
                g11 = cam.fy * d_xy[:, 1, 1]
                x, y = xy[:, 0], xy[:, 1]
                J = np.empty(xy.shape[:-1] + (2, 3))  # ∂uv/∂X_cam
                J[:, 0, 0] = g00 * inv_z
                J[:, 0, 1] = g01 * inv_z
                J[:, 0, 2] = -(g00 * x + g01 * y) * inv_z
                J[:, 1, 0] = g10 * inv_z
                J[:, 1, 1] = g11 * inv_z
                J[:, 1, 2] = -(g10 * x + g11 * y) * inv_z
                if R is not None:  # ∂X_right/∂X_left = R, as one (2N, 3) @ (3, 3) product
                    J = (J.reshape(-1, 3) @ R).reshape(J.shape)
                out_J.append(J)
        r = np.concatenate(out_r, axis=1)
        if not jacobian:
            return r
        return r, np.concatenate(out_J, axis=1)

    # -- triangulation ---------------------------------------------------------------

    def _midpoint(self, xy_l: np.ndarray, xy_r: np.ndarray) -> np.ndarray:
        """Midpoint of the common perpendicular of the two rays, in the left frame (N, 3)."""
        d1 = _homogeneous(xy_l)
        d2 = _homogeneous(xy_r) @ self.R  # Rᵀ d_r, rows
        c2 = -self.R.T @ self.T
        a = np.einsum("ni,ni->n", d1, d1)
        b = np.einsum("ni,ni->n", d1, d2)
        c = np.einsum("ni,ni->n", d2, d2)
        d = d1 @ c2
        e = d2 @ c2
        den = a * c - b * b
        den = np.maximum(den, 1e-15 * a * c)  # parallel rays: a far point, refined below
        s = (d * c - b * e) / den
        t = (b * d - a * e) / den
        return 0.5 * (s[:, None] * d1 + c2 + t[:, None] * d2)

    def triangulate(self, uv_left, uv_right, pixel_sigma: float = 0.3,
                    max_iterations: int = 20) -> Triangulation:
        """Optimal (minimum reprojection error) triangulation of correspondences.

        The pixels are undistorted, the midpoint of the two rays gives a first estimate,
        then Gauss–Newton on the 3 coordinates of each point minimizes the squared
        reprojection error in both images (analytic Jacobians through the distortion,
        batched 3×3 normal equations, step halving where the error would grow).  The
        covariance of each point is ``pixel_sigma² (JᵀJ)⁻¹`` of the 4×3 Jacobian at the
        optimum.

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
            Points in the left camera frame with their reprojection errors, covariances
            and flags (``in_front``, ``converged``).
        """
        uv_l, uv_r = _pair(uv_left, uv_right)
        pixel_sigma = float(pixel_sigma)
        if not np.isfinite(pixel_sigma) or pixel_sigma <= 0:
            raise InvalidInputError(f"pixel_sigma must be positive (pixels), got {pixel_sigma}")
        if int(max_iterations) < 1:
            raise InvalidInputError(f"max_iterations must be ≥ 1, got {max_iterations}")
        n = uv_l.shape[0]
        # A few Newton steps of the undistortion suffice for the start: the refinement
        # works on the observed pixels through the distortion.
        xy = [undistort_normalized_points(cam.distorted_from_pixels(uv), cam.dist,
                                          iterations=_START_UNDISTORT_ITERATIONS)
              for cam, uv in ((self.left, uv_l), (self.right, uv_r))]
        X = self._midpoint(*xy)
        r, J = self._residuals(X, uv_l, uv_r, jacobian=True)
        cost = np.sum(r * r, axis=1)
        ok = np.ones(n, dtype=bool)
        active = np.arange(n)
        iterations = 0
        while active.size and iterations < int(max_iterations):
            iterations += 1
            H = _normal_matrix(J[active])
            g = _gradient(J[active], r[active])
            c0 = cost[active]
            good = _well_conditioned(H) & np.isfinite(c0)
            H[~good] = np.eye(3)
            g[~good] = 0.0
            delta = -np.linalg.solve(H, g[..., None])[..., 0]
            # Accept the step where the error does not grow, else halve it (a few times).
            Xa, ul, ur = X[active], uv_l[active], uv_r[active]
            step = np.ones(active.size)
            X_try = Xa + delta
            r_try, J_try = self._residuals(X_try, ul, ur, jacobian=True)
            c_try = np.sum(r_try * r_try, axis=1)
            worse = ~(c_try <= c0 * (1.0 + 1e-10) + 1e-30)
            for _ in range(8):
                if not worse.any():
                    break
                w = np.flatnonzero(worse)
                step[w] *= 0.5
                X_try[w] = Xa[w] + step[w, None] * delta[w]
                r_try[w], J_try[w] = self._residuals(X_try[w], ul[w], ur[w], jacobian=True)
                c_try[w] = np.sum(r_try[w] * r_try[w], axis=1)
                worse[w] = ~(c_try[w] <= c0[w])
            accepted = active[~worse]  # the others are at the optimum to rounding
            X[accepted] = X_try[~worse]
            r[accepted] = r_try[~worse]
            J[accepted] = J_try[~worse]
            cost[accepted] = c_try[~worse]
            size = step * np.linalg.norm(delta, axis=1)
            small = size <= _XTOL * (np.linalg.norm(Xa, axis=1) + _XTOL)
            stalled = c0 - c_try <= _FTOL * c0
            done = worse | ~good | small | stalled
            ok[active[~good]] = False
            active = active[~done]
        converged = ok.copy()
        converged[active] = False

        # Covariance at the optimum (r, J are evaluated there): σ² (JᵀJ)⁻¹.
        H = _normal_matrix(J)
        invertible = _well_conditioned(H)
        cov = np.full((n, 3, 3), np.nan)
        cov[invertible] = pixel_sigma**2 * _inverse_sym3(H[invertible])
        converged &= invertible
        z_right = X @ self.R[2] + self.T[2]
        return Triangulation(
            X_left=X,
            error_left=np.linalg.norm(r[:, :2], axis=1),
            error_right=np.linalg.norm(r[:, 2:], axis=1),
            cov_left=cov,
            in_front=(X[:, 2] > 0) & (z_right > 0),
            converged=converged,
            pixel_sigma=pixel_sigma,
            iterations=iterations,
        )

    # -- rectification ---------------------------------------------------------------

    def rectify(self, alpha: float = 0.0, new_image_size: tuple[int, int] | None = None,
                zero_disparity: bool = True, maps: bool = True) -> Rectification:
        """Bouguet rectification, as ``cv2.stereoRectify`` (which computes it).

        Parameters
        ----------
        alpha : float
            Free scaling in [0, 1], or −1 for OpenCV's default: 0 keeps only valid pixels,
            1 keeps every source pixel.
        new_image_size : (int, int), optional
            ``(width, height)`` of the rectified images; the cameras' size by default.
        zero_disparity : bool
            ``cv2.CALIB_ZERO_DISPARITY``: same principal point in both rectified images.
        maps : bool
            Also compute the ``cv2.remap`` tables of both cameras.  They come from
            ``cv2.initUndistortRectifyMap`` for cameras without skew; OpenCV ignores the
            skew of ``K`` when distorting, so cameras with skew get tables computed with
            their own model (same layout, float32).

        Returns
        -------
        Rectification
        """
        size = tuple(int(v) for v in self.left.image_size)
        if size[0] <= 0 or size[1] <= 0:
            raise InvalidInputError(
                "the left camera has no image_size; set CameraModel.image_size=(width, "
                "height) (both cameras must share it) before rectifying"
            )
        if tuple(self.right.image_size) != size:
            raise InvalidInputError(
                f"the cameras' image sizes differ ({size} and {self.right.image_size}); "
                "Bouguet rectification as OpenCV implements it needs one size"
            )
        alpha = float(alpha)
        if not (alpha == -1.0 or 0.0 <= alpha <= 1.0):
            raise InvalidInputError(f"alpha must be in [0, 1] or -1, got {alpha}")
        out_size = size if new_image_size is None else tuple(int(v) for v in new_image_size)
        if out_size[0] <= 0 or out_size[1] <= 0:
            raise InvalidInputError(f"new_image_size must be positive, got {new_image_size}")
        M1, D1 = self.left.to_opencv()
        M2, D2 = self.right.to_opencv()
        flags = cv2.CALIB_ZERO_DISPARITY if zero_disparity else 0
        R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
            M1, D1, M2, D2, size, self.R, self.T.reshape(3, 1), flags=flags, alpha=alpha,
            newImageSize=out_size,
        )
        map_l = map_r = None
        if maps:
            map_l = _rectify_map(self.left, R1, P1, out_size)
            map_r = _rectify_map(self.right, R2, P2, out_size)
        return Rectification(R1=R1, R2=R2, P1=P1, P2=P2, Q=Q, roi_left=tuple(roi1),
                             roi_right=tuple(roi2), image_size=out_size, alpha=alpha,
                             map_left=map_l, map_right=map_r)

    def rectify_points(self, uv_left, uv_right, rectification: Rectification | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Rectified pixels of observed (distorted) pixels.

        Parameters
        ----------
        uv_left, uv_right : array, shape (N, 2)
        rectification : Rectification, optional
            ``self.rectify(alpha=0, maps=False)`` by default.

        Returns
        -------
        uv_left_rect, uv_right_rect : array, shape (N, 2)
        """
        uv_l, uv_r = _pair(uv_left, uv_right)
        rect = rectification or self.rectify(alpha=0.0, maps=False)
        return (_rectified_pixels(self.left, rect.R1, rect.P1, uv_l),
                _rectified_pixels(self.right, rect.R2, rect.P2, uv_r))

    def vertical_disparity(self, uv_left, uv_right,
                           rectification: Rectification | None = None) -> VerticalDisparity:
        """Disparity across the epipolar lines of rectified correspondences.

        Zero for perfect correspondences and a perfect calibration; its size measures the
        calibration's (or the matching's) error.

        Parameters
        ----------
        uv_left, uv_right : array, shape (N, 2)
            Observed (distorted) pixels of the same points.
        rectification : Rectification, optional
            ``self.rectify(alpha=0, maps=False)`` by default.

        Returns
        -------
        VerticalDisparity
            ``dy`` (N,) = ``y_right − y_left`` after rectification (``x`` for a vertical
            rig) and the mean, max and RMS of ``|dy|`` (pixels).
        """
        rect = rectification or self.rectify(alpha=0.0, maps=False)
        a, b = self.rectify_points(uv_left, uv_right, rect)
        axis = 0 if rect.vertical else 1
        dy = b[:, axis] - a[:, axis]
        if dy.size == 0:
            return VerticalDisparity(dy=dy, mean_abs=float("nan"), max_abs=float("nan"),
                                     rms=float("nan"))
        return VerticalDisparity(dy=dy, mean_abs=float(np.mean(np.abs(dy))),
                                 max_abs=float(np.max(np.abs(dy))),
                                 rms=float(np.sqrt(np.mean(dy**2))))

    # -- files -----------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> None:
        """Write the rig, choosing the format by extension (see :func:`rig.files.save_rig`).

        ``.yaml``/``.yml``/``.xml``: OpenCV FileStorage (stereo_calib layout);
        ``.json``: the project's own format with uncertainty and provenance.
        """
        from .files import save_rig

        save_rig(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> StereoRig:
        """Read a rig written by :meth:`save` (or by OpenCV's stereo_calib sample)."""
        from .files import load_rig

        return load_rig(path)


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------


def _normal_matrix(J: np.ndarray) -> np.ndarray:
    """``JᵀJ``, shape (N, 3, 3), of stacked Jacobians (N, K, 3), entry by entry."""
    H = np.empty((J.shape[0], 3, 3))
    for i in range(3):
        for j in range(i, 3):
            h = J[:, 0, i] * J[:, 0, j]
            for k in range(1, J.shape[1]):  # the K rows (4), not the N points
                h += J[:, k, i] * J[:, k, j]
            H[:, i, j] = H[:, j, i] = h
    return H


def _gradient(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``Jᵀ r``, shape (N, 3), of stacked Jacobians (N, K, 3) and residuals (N, K)."""
    g = J[:, 0, :] * r[:, :1]
    for k in range(1, J.shape[1]):
        g += J[:, k, :] * r[:, k:k + 1]
    return g


def _det_sym3(H: np.ndarray) -> np.ndarray:
    """Determinants, shape (N,), of symmetric 3×3 matrices (N, 3, 3)."""
    a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 0, 2]
    d, e, f = H[:, 1, 1], H[:, 1, 2], H[:, 2, 2]
    return a * (d * f - e * e) - b * (b * f - c * e) + c * (b * e - c * d)


def _inverse_sym3(H: np.ndarray) -> np.ndarray:
    """Inverses, shape (N, 3, 3), of invertible symmetric 3×3 matrices (adjugate / det)."""
    a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 0, 2]
    d, e, f = H[:, 1, 1], H[:, 1, 2], H[:, 2, 2]
    A = np.empty_like(H)
    A[:, 0, 0] = d * f - e * e
    A[:, 0, 1] = A[:, 1, 0] = c * e - b * f
    A[:, 0, 2] = A[:, 2, 0] = b * e - c * d
    A[:, 1, 1] = a * f - c * c
    A[:, 1, 2] = A[:, 2, 1] = b * c - a * e
    A[:, 2, 2] = a * d - b * b
    det = a * A[:, 0, 0] + b * A[:, 0, 1] + c * A[:, 0, 2]
    return A / det[:, None, None]


def _well_conditioned(H: np.ndarray) -> np.ndarray:
    """Which symmetric 3×3 matrices (N, 3, 3) are finite and safely invertible."""
    finite = np.all(np.isfinite(H), axis=(1, 2))
    Hf = np.where(finite[:, None, None], H, 0.0)
    tr = Hf[:, 0, 0] + Hf[:, 1, 1] + Hf[:, 2, 2]
    return finite & (tr > 0) & (_det_sym3(Hf) > 1e-30 * tr**3)


def _rectified_pixels(cam: CameraModel, R_rect: np.ndarray, P: np.ndarray,
                      uv: np.ndarray) -> np.ndarray:
    """Pixels in a rectified image of observed pixels (N, 2) of ``cam``."""
    ray = _homogeneous(cam.undistort_normalized(uv)) @ (P[:, :3] @ R_rect).T
    return ray[:, :2] / ray[:, 2:3]


def _rectify_map(cam: CameraModel, R_rect: np.ndarray, P: np.ndarray,
                 size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` tables (map_x, map_y), float32 (h, w), from rectified to source pixels."""
    M, D = cam.to_opencv()
    if cam.skew == 0.0:
        return cv2.initUndistortRectifyMap(M, D, R_rect, P, size, cv2.CV_32FC1)
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    uv1 = np.stack([u, v, np.ones_like(u)], axis=-1)
    ray = uv1 @ np.linalg.inv(P[:, :3] @ R_rect).T  # rays in the camera frame
    xy = np.clip(ray[..., :2] / ray[..., 2:3], -_XY_LIMIT, _XY_LIMIT)
    src = cam.pixels_from_distorted(distort(xy, cam.dist))
    src = np.where(ray[..., 2:3] > 0, src, -1.0)  # behind the camera: outside the image
    return src[..., 0].astype(np.float32), src[..., 1].astype(np.float32)


__all__ = ["Rectification", "StereoRig", "Triangulation", "VerticalDisparity"]
