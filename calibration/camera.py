"""Pinhole camera with Brown–Conrady distortion, eqs. (4)–(7) of Mao, Zou & Zhu (2004).

Conventions
-----------
- Frames: a point ``X_cam`` (metres, or the board's units) in the camera frame has z along
  the optical axis, x to the right and y down in the image.  A pose ``(rvec, tvec)`` of a
  board maps board coordinates into the camera frame: ``X_cam = R(rvec) @ X_board + tvec``
  (``T_cam_board``), the rotation vector being the axis-angle (Rodrigues) vector.
- Pixels: ``(u, v)`` with ``(0, 0)`` the centre of the top-left pixel, as OpenCV.
- Distortion order is OpenCV's and Bouguet's, ``dist = (k1, k2, p1, p2)``:

  .. math::
     x_d = x (1 + k_1 r^2 + k_2 r^4) + 2 p_1 x y + p_2 (r^2 + 2 x^2)
     y_d = y (1 + k_1 r^2 + k_2 r^4) + p_1 (r^2 + 2 y^2) + 2 p_2 x y

  The paper's tangential k3, k4 are p1, p2 here.  Its eq. (5) as printed puts k3 on
  ``(3x² + y²)`` in δx, which swaps the two tangential coefficients relative to its own
  Table 1; the table (and so this module) follows the OpenCV order above.
- Pixel mapping, eq. (6) extended by Zhang's skew γ: ``u = fx x_d + γ y_d + cx``,
  ``v = fy y_d + cy``.  γ is 0 for the mao2004 model.

Every function broadcasts over leading dimensions: points are ``(..., 3)`` or ``(..., 2)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import CalibrationError, InvalidInputError
from .poses import left_jacobian_so3, rotation_from_rvec

#: Names of the 9 intrinsic parameters in the order of every parameter vector of this package.
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "skew", "k1", "k2", "p1", "p2")


def _as_float_array(name: str, value, last_dim: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if last_dim is not None and (arr.ndim == 0 or arr.shape[-1] != last_dim):
        raise InvalidInputError(
            f"{name} must have shape (..., {last_dim}), got {arr.shape}; "
            f"pass one row of {last_dim} coordinates per point"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} contains NaN or inf; remove those points first")
    return arr


# --------------------------------------------------------------------------------------
# Distortion on normalized coordinates
# --------------------------------------------------------------------------------------


def distort(xy: np.ndarray, dist: np.ndarray, jacobian: bool = False):
    """Apply eq. (5) (OpenCV order) to ideal normalized coordinates.

    Parameters
    ----------
    xy : array, shape (..., 2)
        Ideal normalized coordinates ``(X/Z, Y/Z)``.
    dist : array, shape (4,)
        ``(k1, k2, p1, p2)``.
    jacobian : bool
        Also return the derivatives.

    Returns
    -------
    xy_d : array, shape (..., 2)
        Distorted normalized coordinates.
    d_xy : array, shape (..., 2, 2)
        ``∂xy_d/∂xy`` (only with ``jacobian=True``).
    d_dist : array, shape (..., 2, 4)
        ``∂xy_d/∂(k1, k2, p1, p2)`` (only with ``jacobian=True``).
    """
    k1, k2, p1, p2 = np.asarray(dist, dtype=float)
    x = xy[..., 0]
    y = xy[..., 1]
    x2 = x * x
    y2 = y * y
    xy_ = x * y
    r2 = x2 + y2
    radial = 1.0 + r2 * (k1 + k2 * r2)
    xd = x * radial + 2.0 * p1 * xy_ + p2 * (r2 + 2.0 * x2)
    yd = y * radial + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy_
    out = np.stack([xd, yd], axis=-1)
    if not jacobian:
        return out
    dradial = 2.0 * (k1 + 2.0 * k2 * r2)  # ∂radial/∂x = x · dradial
    d_xy = np.empty(xy.shape[:-1] + (2, 2))
    d_xy[..., 0, 0] = radial + x2 * dradial + 2.0 * p1 * y + 6.0 * p2 * x
    d_xy[..., 0, 1] = xy_ * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    d_xy[..., 1, 0] = xy_ * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    d_xy[..., 1, 1] = radial + y2 * dradial + 6.0 * p1 * y + 2.0 * p2 * x
    d_dist = np.empty(xy.shape[:-1] + (2, 4))
    d_dist[..., 0, 0] = x * r2
    d_dist[..., 0, 1] = x * r2 * r2
    d_dist[..., 0, 2] = 2.0 * xy_
    d_dist[..., 0, 3] = r2 + 2.0 * x2
    d_dist[..., 1, 0] = y * r2
    d_dist[..., 1, 1] = y * r2 * r2
    d_dist[..., 1, 2] = r2 + 2.0 * y2
    d_dist[..., 1, 3] = 2.0 * xy_
    return out, d_xy, d_dist


def undistort_normalized_points(
    xy_d: np.ndarray, dist: np.ndarray, iterations: int = 30, tol: float = 1e-14
) -> np.ndarray:
    """Invert :func:`distort` by Newton's method, vectorized.

    Parameters
    ----------
    xy_d : array, shape (..., 2)
        Distorted normalized coordinates.
    dist : array, shape (4,)
        ``(k1, k2, p1, p2)``.

    Returns
    -------
    xy : array, shape (..., 2)
        Ideal normalized coordinates with ``distort(xy) == xy_d`` to ``tol``.
    """
    xy_d = np.asarray(xy_d, dtype=float)
    xy = xy_d.copy()
    if not np.any(dist):
        return xy
    for _ in range(iterations):
        f, J, _ = distort(xy, dist, jacobian=True)
        r = f - xy_d
        if np.max(np.abs(r), initial=0.0) < tol:
            break
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        dx = (J[..., 1, 1] * r[..., 0] - J[..., 0, 1] * r[..., 1]) / det
        dy = (-J[..., 1, 0] * r[..., 0] + J[..., 0, 0] * r[..., 1]) / det
        step = np.stack([dx, dy], axis=-1)
        # Damp steps that would leave the region where the polynomial is monotonic.
        norm = np.linalg.norm(step, axis=-1, keepdims=True)
        scale = np.minimum(1.0, 0.5 / np.maximum(norm, 1e-300))
        xy = xy - step * scale
    return xy


# --------------------------------------------------------------------------------------
# The camera
# --------------------------------------------------------------------------------------


@dataclass
class CameraModel:
    """Intrinsics and distortion of one camera.

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels (the paper's f_x, f_y; Zhang's α, β).
    cx, cy : float
        Principal point in pixels (C_x, C_y; Zhang's u0, v0).
    dist : array, shape (4,)
        ``(k1, k2, p1, p2)``, OpenCV order (the paper's k1, k2, k3, k4).
    skew : float
        Zhang's γ (pixels); 0 for the mao2004 model.
    image_size : (int, int)
        ``(width, height)`` in pixels.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    dist: np.ndarray = field(default_factory=lambda: np.zeros(4))
    skew: float = 0.0
    image_size: tuple[int, int] = (0, 0)

    def __post_init__(self):
        self.fx, self.fy, self.cx, self.cy, self.skew = (
            float(v) for v in (self.fx, self.fy, self.cx, self.cy, self.skew)
        )
        self.dist = np.asarray(self.dist, dtype=float).reshape(-1)
        if self.dist.shape != (4,):
            if self.dist.shape == (5,) and self.dist[4] == 0.0:
                self.dist = self.dist[:4].copy()
            else:
                raise InvalidInputError(
                    f"dist must be (k1, k2, p1, p2), got {self.dist.size} values; "
                    "a 5-term OpenCV vector is accepted only with k3 = 0"
                )
        vals = np.array([self.fx, self.fy, self.cx, self.cy, self.skew, *self.dist])
        if not np.all(np.isfinite(vals)):
            raise InvalidInputError(f"camera parameters must be finite, got {vals}")
        if self.fx <= 0 or self.fy <= 0:
            raise InvalidInputError(
                f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}"
            )
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))

    # -- conversions -----------------------------------------------------------------

    @property
    def K(self) -> np.ndarray:
        """Camera matrix, shape (3, 3): ``[[fx, γ, cx], [0, fy, cy], [0, 0, 1]]``."""
        return np.array(
            [[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]
        )

    @property
    def params(self) -> np.ndarray:
        """Parameter vector, shape (9,), in the order of :data:`INTRINSIC_NAMES`."""
        return np.array([self.fx, self.fy, self.cx, self.cy, self.skew, *self.dist])

    @classmethod
    def from_params(cls, params, image_size=(0, 0)) -> CameraModel:
        """Camera from a parameter vector ordered as :data:`INTRINSIC_NAMES`."""
        p = np.asarray(params, dtype=float)
        return cls(p[0], p[1], p[2], p[3], dist=p[5:9], skew=p[4], image_size=image_size)

    @classmethod
    def from_opencv(cls, K, dist, image_size=(0, 0)) -> CameraModel:
        """Camera from OpenCV's ``K`` (3×3) and distortion vector.

        ``dist`` may have 4 or 5 (with k3 = 0) or more terms as long as the extra ones are 0;
        higher-order terms cannot be represented and raise.
        """
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3) or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise InvalidInputError(f"K must be an upper-triangular 3×3 with K[2,2]=1, got {K}")
        d = np.asarray(dist, dtype=float).reshape(-1)
        if d.size < 4:
            d = np.concatenate([d, np.zeros(4 - d.size)])
        if d.size > 4 and np.any(d[4:] != 0):
            raise InvalidInputError(
                f"distortion terms beyond (k1, k2, p1, p2) must be 0 for this model, got {d}"
            )
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], dist=d[:4], skew=K[0, 1],
                   image_size=image_size)

    def to_opencv(self) -> tuple[np.ndarray, np.ndarray]:
        """OpenCV's ``K`` (3×3) and ``dist`` (5,) = (k1, k2, p1, p2, k3=0)."""
        return self.K, np.concatenate([self.dist, [0.0]])

    def to_dict(self) -> dict:
        return {
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "skew": self.skew,
            "dist": [float(v) for v in self.dist], "dist_order": "k1 k2 p1 p2",
            "image_size": list(self.image_size),
        }

    @classmethod
    def from_dict(cls, d: dict) -> CameraModel:
        return cls(d["fx"], d["fy"], d["cx"], d["cy"], dist=d["dist"], skew=d.get("skew", 0.0),
                   image_size=tuple(d.get("image_size", (0, 0))))

    # -- mapping ---------------------------------------------------------------------

    def pixels_from_distorted(self, xy_d: np.ndarray) -> np.ndarray:
        """Eq. (6): distorted normalized coordinates (..., 2) to pixels (..., 2)."""
        u = self.fx * xy_d[..., 0] + self.skew * xy_d[..., 1] + self.cx
        v = self.fy * xy_d[..., 1] + self.cy
        return np.stack([u, v], axis=-1)

    def distorted_from_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Inverse of eq. (6): pixels (..., 2) to distorted normalized coordinates (..., 2)."""
        yd = (uv[..., 1] - self.cy) / self.fy
        xd = (uv[..., 0] - self.cx - self.skew * yd) / self.fx
        return np.stack([xd, yd], axis=-1)

    def project(self, X_cam: np.ndarray) -> np.ndarray:
        """Pixels of points given in the camera frame, eqs. (4)–(7).

        Parameters
        ----------
        X_cam : array, shape (..., 3)
            Points in the camera frame, z > 0.

        Returns
        -------
        uv : array, shape (..., 2)
        """
        X_cam = _as_float_array("X_cam", X_cam, 3)
        xy = X_cam[..., :2] / X_cam[..., 2:3]
        return self.pixels_from_distorted(distort(xy, self.dist))

    def project_points(self, X_board: np.ndarray, rvec, tvec) -> np.ndarray:
        """Pixels of board points seen at pose ``(rvec, tvec)`` (``T_cam_board``).

        Parameters
        ----------
        X_board : array, shape (N, 3)
        rvec, tvec : array, shape (3,)

        Returns
        -------
        uv : array, shape (N, 2)
        """
        R = rotation_from_rvec(np.asarray(rvec, dtype=float))
        X_cam = np.asarray(X_board, dtype=float) @ R.T + np.asarray(tvec, dtype=float)
        return self.project(X_cam)

    def undistort_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Ideal normalized coordinates ``(X/Z, Y/Z)`` of observed pixels.

        Parameters
        ----------
        uv : array, shape (..., 2)

        Returns
        -------
        xy : array, shape (..., 2)
        """
        uv = _as_float_array("uv", uv, 2)
        return undistort_normalized_points(self.distorted_from_pixels(uv), self.dist)

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """Ideal (distortion-free) pixels of observed pixels, with the same ``K``.

        Parameters
        ----------
        uv : array, shape (..., 2)

        Returns
        -------
        uv_ideal : array, shape (..., 2)
        """
        xy = self.undistort_normalized(uv)
        u = self.fx * xy[..., 0] + self.skew * xy[..., 1] + self.cx
        v = self.fy * xy[..., 1] + self.cy
        return np.stack([u, v], axis=-1)

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit viewing rays in the camera frame, shape (..., 3), of pixels (..., 2)."""
        xy = self.undistort_normalized(uv)
        d = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def summary(self) -> str:
        k1, k2, p1, p2 = self.dist
        return (
            f"fx={self.fx:.3f} fy={self.fy:.3f} cx={self.cx:.3f} cy={self.cy:.3f} "
            f"skew={self.skew:.5f} k1={k1:.6f} k2={k2:.6f} p1={p1:.7f} p2={p2:.7f}"
        )


# --------------------------------------------------------------------------------------
# Projection of many views with analytic Jacobians (the solvers' hot path)
# --------------------------------------------------------------------------------------


def project_views(params: np.ndarray, rvecs: np.ndarray, tvecs: np.ndarray,
                  X_board: np.ndarray, jacobian: bool = False):
    """Project board points of V views at once, with Jacobians.

    Parameters
    ----------
    params : array, shape (9,)
        Intrinsics ordered as :data:`INTRINSIC_NAMES`.
    rvecs, tvecs : array, shape (V, 3)
        Board poses ``T_cam_board``.
    X_board : array, shape (V, N, 3)
        Board points of each view (pad views with fewer points and mask the residuals).
    jacobian : bool

    Returns
    -------
    uv : array, shape (V, N, 2)
    J_intr : array, shape (V, N, 2, 9)
        ``∂uv/∂params`` (only with ``jacobian=True``).
    J_pose : array, shape (V, N, 2, 6)
        ``∂uv/∂(rvec, tvec)`` of the view's own pose (only with ``jacobian=True``).
    X_cam : array, shape (V, N, 3)
        The points in the camera frame (to check that they lie in front).
    """
    fx, fy, cx, cy, sk = params[:5]
    dist = params[5:9]
    R = rotation_from_rvec(rvecs)  # (V, 3, 3)
    X_rot = X_board @ R.transpose(0, 2, 1)
    X_cam = X_rot + tvecs[:, None, :]
    z = X_cam[..., 2]
    inv_z = 1.0 / z
    xy = X_cam[..., :2] * inv_z[..., None]
    if not jacobian:
        xy_d = distort(xy, dist)
        u = fx * xy_d[..., 0] + sk * xy_d[..., 1] + cx
        v = fy * xy_d[..., 1] + cy
        return np.stack([u, v], axis=-1), X_cam
    xy_d, d_xy, d_dist = distort(xy, dist, jacobian=True)
    u = fx * xy_d[..., 0] + sk * xy_d[..., 1] + cx
    v = fy * xy_d[..., 1] + cy
    uv = np.stack([u, v], axis=-1)
    shape = xy.shape[:-1]
    # ∂uv/∂xy_d = [[fx, γ], [0, fy]] applied by hand: numpy's batched 2×2 products are slow
    J_intr = np.zeros(shape + (2, 9))
    J_intr[..., 0, 0] = xy_d[..., 0]
    J_intr[..., 1, 1] = xy_d[..., 1]
    J_intr[..., 0, 2] = 1.0
    J_intr[..., 1, 3] = 1.0
    J_intr[..., 0, 4] = xy_d[..., 1]
    J_intr[..., 0, 5:9] = fx * d_dist[..., 0, :] + sk * d_dist[..., 1, :]
    J_intr[..., 1, 5:9] = fy * d_dist[..., 1, :]
    # G = ∂uv/∂xy = [[fx, γ], [0, fy]] @ d_xy
    g00 = fx * d_xy[..., 0, 0] + sk * d_xy[..., 1, 0]
    g01 = fx * d_xy[..., 0, 1] + sk * d_xy[..., 1, 1]
    g10 = fy * d_xy[..., 1, 0]
    g11 = fy * d_xy[..., 1, 1]
    # ∂xy/∂X_cam = [[1/z, 0, -x/z], [0, 1/z, -y/z]]
    x, y = xy[..., 0], xy[..., 1]
    J_X = np.empty(shape + (2, 3))  # ∂uv/∂X_cam = ∂uv/∂tvec
    J_X[..., 0, 0] = g00 * inv_z
    J_X[..., 0, 1] = g01 * inv_z
    J_X[..., 0, 2] = -(g00 * x + g01 * y) * inv_z
    J_X[..., 1, 0] = g10 * inv_z
    J_X[..., 1, 1] = g11 * inv_z
    J_X[..., 1, 2] = -(g10 * x + g11 * y) * inv_z
    # ∂(R X)/∂r = −[R X]_x J_l(r): fold J_l into ∂uv/∂(R X) first, one 3×3 per view
    Jl = left_jacobian_so3(rvecs)  # (V, 3, 3)
    # J_X @ (−[X_rot]_x) row by row: aᵀ(−[X]_x) = (X × a)ᵀ for each row a of J_X
    X0, X1, X2 = X_rot[..., None, 0], X_rot[..., None, 1], X_rot[..., None, 2]
    a0, a1, a2 = J_X[..., 0], J_X[..., 1], J_X[..., 2]
    Jx_skew = np.stack([X1 * a2 - X2 * a1, X2 * a0 - X0 * a2, X0 * a1 - X1 * a0], axis=-1)
    V, N = X_rot.shape[:2]
    J_r = (Jx_skew.reshape(V, 2 * N, 3) @ Jl).reshape(V, N, 2, 3)
    J_pose = np.concatenate([J_r, J_X], axis=-1)
    return uv, J_intr, J_pose, X_cam


__all__ = [
    "CameraModel",
    "CalibrationError",
    "INTRINSIC_NAMES",
    "distort",
    "project_views",
    "undistort_normalized_points",
]
