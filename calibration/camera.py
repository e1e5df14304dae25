"""Camera model, eqs. (4)–(7) of Mao, Zou & Zhu (2004), with OpenCV's lenses.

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

- Lenses (:data:`LENSES`, ``CameraModel.lens``): ``"k1k2p1p2"`` is eq. (5) above (the
  default); ``"k1k2p1p2k3"`` adds OpenCV's k3 r⁶ to the radial factor; ``"rational"`` is
  OpenCV's eight ``(k1, k2, p1, p2, k3, k4, k5, k6)``, radial factor
  ``(1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)``; ``"fisheye"`` is
  Kannala–Brandt as ``cv2.fisheye``, ``(k1, k2, k3, k4)``: θ = atan r,
  ``θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)``, ``(x_d, y_d) = (θ_d / r) (x, y)``.
  Parameter vectors are ``intrinsic_names(lens)``: the five of eq. (6), then ``dist``.

Each lens's distortion and its derivatives are written once, in the kernel that
:func:`calibration.lenses.distortion_into` chooses by the lens (:mod:`calibration.lenses`,
with its inverse and the region where it can be inverted); :func:`projection_rows`, the
stereo triangulation and the renderer all call it.

Every function broadcasts over leading dimensions: points are ``(..., 3)`` or ``(..., 2)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import splined
from .errors import CalibrationError, InvalidInputError
from .lenses import DISTORT_SCRATCH, distort, distortion_into, undistort_normalized_points
from .poses import left_jacobian_so3, rotation_from_rvec

#: The lens models: OpenCV's pinhole models with 4, 5 and 8 coefficients and its fisheye.
LENSES = ("k1k2p1p2", "k1k2p1p2k3", "rational", "fisheye")
#: Names of each lens's distortion coefficients, in OpenCV's order (that of
#: ``CameraModel.dist`` and of :func:`distortion_into`).
LENS_DISTORTION_NAMES = {
    "k1k2p1p2": ("k1", "k2", "p1", "p2"),
    "k1k2p1p2k3": ("k1", "k2", "p1", "p2", "k3"),
    "rational": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
    "fisheye": ("k1", "k2", "k3", "k4"),
}
#: The paper's distortion coefficients (the default lens).
DISTORTION_NAMES = LENS_DISTORTION_NAMES["k1k2p1p2"]


def valid_lens(lens) -> bool:
    """Whether ``lens`` is one of :data:`LENSES` or names a splined lens
    (:mod:`calibration.splined`: ``"splined"``, ``"splined-NxM[-fovAxB]"``)."""
    return lens in LENSES or splined.is_splined(lens)


def distortion_names(lens: str = "k1k2p1p2") -> tuple[str, ...]:
    """Names of a lens's coefficients (``dist``), :data:`LENS_DISTORTION_NAMES` or a splined
    lens's control points (:func:`calibration.splined.coefficient_names`)."""
    if lens in LENS_DISTORTION_NAMES:
        return LENS_DISTORTION_NAMES[lens]
    try:
        return splined.coefficient_names(lens)
    except ValueError as exc:
        raise InvalidInputError(f"lens must be one of {LENSES} or splined-NxM, got {lens!r}"
                                f" ({exc})") from None


def intrinsic_names(lens: str = "k1k2p1p2") -> tuple[str, ...]:
    """Names of a lens's intrinsics, the order of its parameter vectors (5 + n_dist)."""
    return ("fx", "fy", "cx", "cy", "skew") + distortion_names(lens)


#: Names of the 9 intrinsic parameters of the paper's lens, in the order of its parameter
#: vectors.
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "skew") + DISTORTION_NAMES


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
    dist : array, shape (n_dist,)
        The lens's coefficients in OpenCV's order (:data:`LENS_DISTORTION_NAMES`); for the
        paper's lens ``(k1, k2, p1, p2)`` (the paper's k1, k2, k3, k4).  Zeros of the
        default length 4 are padded to the lens's length.
    skew : float
        Zhang's γ (pixels); 0 for the mao2004 model.  (``cv2.fisheye``'s α is γ / fx.)
    image_size : (int, int)
        ``(width, height)`` in pixels.
    lens : str
        One of :data:`LENSES`.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    dist: np.ndarray = field(default_factory=lambda: np.zeros(4))
    skew: float = 0.0
    image_size: tuple[int, int] = (0, 0)
    lens: str = "k1k2p1p2"

    def __post_init__(self):
        self.fx, self.fy, self.cx, self.cy, self.skew = (
            float(v) for v in (self.fx, self.fy, self.cx, self.cy, self.skew)
        )
        names = intrinsic_names(self.lens)[5:]
        self.dist = np.asarray(self.dist, dtype=float).reshape(-1)
        if self.dist.size < len(names) and not np.any(self.dist):
            self.dist = np.zeros(len(names))
        if self.dist.shape != (len(names),):
            if self.lens == "k1k2p1p2" and self.dist.shape == (5,) and self.dist[4] == 0.0:
                self.dist = self.dist[:4].copy()
            else:
                raise InvalidInputError(
                    f"dist must be ({', '.join(names)}) for lens {self.lens!r}, got "
                    f"{self.dist.size} values; pass the lens that has that many "
                    f"coefficients ({', '.join(LENSES)})"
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
        """Parameter vector, shape (5 + n_dist,), ordered as :func:`intrinsic_names`."""
        return np.array([self.fx, self.fy, self.cx, self.cy, self.skew, *self.dist])

    @property
    def spline_field_px(self) -> float:
        """A splined lens's largest correction (px): its largest control point (normalized
        units) times the longer focal length (0 without control points)."""
        return float(np.abs(self.dist).max(initial=0.0)) * max(self.fx, self.fy)

    @classmethod
    def from_params(cls, params, image_size=(0, 0), lens: str = "k1k2p1p2") -> CameraModel:
        """Camera from a parameter vector ordered as :func:`intrinsic_names` of ``lens``."""
        p = np.asarray(params, dtype=float)
        return cls(p[0], p[1], p[2], p[3], dist=p[5:], skew=p[4], image_size=image_size,
                   lens=lens)

    @classmethod
    def from_opencv(cls, K, dist, image_size=(0, 0), lens: str | None = None) -> CameraModel:
        """Camera from OpenCV's ``K`` (3×3) and distortion vector.

        With ``lens`` given, ``dist`` has that lens's coefficients (4 for ``fisheye``, as
        ``cv2.fisheye`` takes them; 4 or 5 for ``k1k2p1p2k3``, 8 for ``rational``).  Without
        it, the paper's lens: ``dist`` may have 4 or 5 (with k3 = 0) or more terms as long
        as the extra ones are 0; other higher-order terms raise.
        """
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3) or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise InvalidInputError(f"K must be an upper-triangular 3×3 with K[2,2]=1, got {K}")
        d = np.asarray(dist, dtype=float).reshape(-1)
        n = len(intrinsic_names(lens or "k1k2p1p2")) - 5
        if d.size < n:
            d = np.concatenate([d, np.zeros(n - d.size)])
        if d.size > n and np.any(d[n:] != 0):
            raise InvalidInputError(
                f"distortion terms beyond ({', '.join(intrinsic_names(lens or 'k1k2p1p2')[5:])})"
                f" must be 0 for lens {lens or 'k1k2p1p2'!r}, got {d}; pass the lens that "
                "has them (k1k2p1p2k3 for 5 coefficients, rational for 8)"
            )
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], dist=d[:n], skew=K[0, 1],
                   image_size=image_size, lens=lens or "k1k2p1p2")

    def to_opencv(self) -> tuple[np.ndarray, np.ndarray]:
        """OpenCV's ``K`` (3×3) and ``dist`` as OpenCV's functions for the lens take it.

        ``(k1, k2, p1, p2, k3=0)`` for the paper's lens, the 5 or 8 coefficients of
        ``k1k2p1p2k3`` and ``rational``, and ``cv2.fisheye``'s 4 for ``fisheye`` (whose
        functions take the skew as ``alpha = K[0, 1] / fx``).
        """
        if self.lens == "k1k2p1p2":
            return self.K, np.concatenate([self.dist, [0.0]])
        if splined.is_splined(self.lens):
            raise InvalidInputError(
                f"lens {self.lens!r} has no OpenCV form; use the project's projection (or "
                "calibration.lens_fit.nearest_parametric for a parametric stand-in)")
        return self.K, self.dist.copy()

    def to_dict(self) -> dict:
        return {
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "skew": self.skew,
            "lens": self.lens, "dist": [float(v) for v in self.dist],
            "dist_order": " ".join(distortion_names(self.lens)),
            "image_size": list(self.image_size),
        }

    @classmethod
    def from_dict(cls, d: dict) -> CameraModel:
        return cls(d["fx"], d["fy"], d["cx"], d["cy"], dist=d["dist"], skew=d.get("skew", 0.0),
                   image_size=tuple(d.get("image_size", (0, 0))),
                   lens=d.get("lens", "k1k2p1p2"))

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
        return self.pixels_from_distorted(distort(xy, self.dist, lens=self.lens))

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
        return undistort_normalized_points(self.distorted_from_pixels(uv), self.dist,
                                           lens=self.lens)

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
        if splined.is_splined(self.lens):
            return (f"lens={self.lens} fx={self.fx:.3f} fy={self.fy:.3f} cx={self.cx:.3f} "
                    f"cy={self.cy:.3f} skew={self.skew:.5f} field up to "
                    f"{self.spline_field_px:.2f} px")
        names = LENS_DISTORTION_NAMES[self.lens]
        coeffs = " ".join(f"{n}={v:.{7 if n[0] == 'p' else 6}f}"
                          for n, v in zip(names, self.dist, strict=True))
        lens = "" if self.lens == "k1k2p1p2" else f"lens={self.lens} "
        return (
            f"{lens}fx={self.fx:.3f} fy={self.fy:.3f} cx={self.cx:.3f} cy={self.cy:.3f} "
            f"skew={self.skew:.5f} {coeffs}"
        )


# --------------------------------------------------------------------------------------
# Projection of many views with analytic Jacobians (the solvers' hot path)
# --------------------------------------------------------------------------------------


def projection_rows(params: np.ndarray, rvecs: np.ndarray, tvecs: np.ndarray,
                    X_board: np.ndarray, jacobian: bool = False, free=None,
                    lens: str = "k1k2p1p2"):
    """Project board points of V views at once, with the Jacobian, one row per quantity.

    The solvers' hot path: every intermediate is a contiguous (V, N) row, so that the cost of
    a few-view problem is a few dozen numpy operations.

    Parameters
    ----------
    params : array, shape (5 + n_dist,)
        Intrinsics ordered as :func:`intrinsic_names` of ``lens`` (9 for the paper's).
    rvecs, tvecs : array, shape (V, 3)
        Board poses ``T_cam_board``.
    X_board : array, shape (V, N, 3)
        Board points of each view (pad views with fewer points and mask the residuals).
    jacobian : bool
    free : array of bool, shape (5 + n_dist,), optional
        The intrinsics whose columns the Jacobian holds (all by default).
    lens : str
        One of :data:`LENSES`.

    Returns
    -------
    uv : array, shape (V, 2, N)
        Pixels: ``uv[:, 0]`` the u row, ``uv[:, 1]`` the v row of each view.
    X_cam : array, shape (V, 3, N)
        The points in the camera frame (to check that they lie in front).
    J : array, shape (V, m + 6, 2, N)
        Only with ``jacobian=True``: ``∂(u, v)/∂(free intrinsics, rvec, tvec)`` of each
        view's points (m = number of free intrinsics; the pose is the view's own).
    """
    params = np.asarray(params, dtype=float)
    fx, fy, cx, cy, sk = (float(v) for v in params[:5])
    dist = params[5:]
    if len(dist) != len(distortion_names(lens)):
        raise InvalidInputError(f"lens {lens!r} takes {5 + len(distortion_names(lens))} "
                                f"intrinsics, got {len(params)}")
    R = rotation_from_rvec(rvecs)  # (V, 3, 3)
    X_rot = R @ X_board.transpose(0, 2, 1)  # (V, 3, N)
    X_cam = X_rot + tvecs[:, :, None]
    inv_z = 1.0 / X_cam[:, 2]
    x = X_cam[:, 0] * inv_z
    y = X_cam[:, 1] * inv_z
    V, N = x.shape
    d_dist = None
    cols = np.arange(len(params)) if free is None else np.flatnonzero(free)
    col = dict(zip(cols.tolist(), range(len(cols)), strict=True))  # intrinsic -> column
    if jacobian and any(5 + k in col for k in range(len(dist))):
        d_dist = np.empty((2, len(dist), V, N))
    rows = distortion_into(x, y, dist, np.empty((DISTORT_SCRATCH, V, N)), jacobian, d_dist,
                           lens)
    xd, yd = rows[0], rows[1]
    uv = np.empty((V, 2, N))
    u, v = uv[:, 0], uv[:, 1]
    # eq. (6): u = fx x_d + γ y_d + cx, v = fy y_d + cy
    np.multiply(xd, fx, out=u)
    if sk:
        u += sk * yd
    u += cx
    np.multiply(yd, fy, out=v)
    v += cy
    if not jacobian:
        return uv, X_cam
    d00, d01, d10, d11 = rows[2:]
    m = len(cols)
    J = np.zeros((V, m + 6, 2, N))
    for i, c in col.items():
        if i == 0:
            J[:, c, 0] = xd
        elif i == 1:
            J[:, c, 1] = yd
        elif i == 2:
            J[:, c, 0] = 1.0
        elif i == 3:
            J[:, c, 1] = 1.0
        elif i == 4:
            J[:, c, 0] = yd
        else:  # ∂uv/∂xy_d = [[fx, γ], [0, fy]] times ∂xy_d/∂coefficient
            np.multiply(d_dist[0, i - 5], fx, out=J[:, c, 0])
            if sk:
                J[:, c, 0] += sk * d_dist[1, i - 5]
            np.multiply(d_dist[1, i - 5], fy, out=J[:, c, 1])
    # G = ∂uv/∂xy = [[fx, γ], [0, fy]] ∂xy_d/∂xy, then ∂xy/∂X_cam = [[1/z, 0, −x/z],
    # [0, 1/z, −y/z]]: ∂uv/∂X_cam = ∂uv/∂tvec, written into the tvec columns
    g00, g01 = fx * d00, fx * d01
    if sk:
        g00 += sk * d10
        g01 += sk * d11
    J_X = J[:, m + 3:]  # (V, 3, 2, N)
    for i, (gi0, gi1) in enumerate(((g00, g01), (fy * d10, fy * d11))):
        np.multiply(gi0, inv_z, out=J_X[:, 0, i])
        np.multiply(gi1, inv_z, out=J_X[:, 1, i])
        np.multiply(gi0, x, out=J_X[:, 2, i])
        gi1 *= y
        J_X[:, 2, i] += gi1
        J_X[:, 2, i] *= -inv_z
    # ∂(R X)/∂r = −[R X]_x J_l(r): each row a of ∂uv/∂X_cam gives aᵀ(−[X_rot]_x) =
    # (X_rot × a)ᵀ, then J_l(r) on the right, one 3×3 per view
    X0, X1, X2 = X_rot[:, 0, None], X_rot[:, 1, None], X_rot[:, 2, None]  # (V, 1, N)
    a0, a1, a2 = J_X[:, 0], J_X[:, 1], J_X[:, 2]  # (V, 2, N)
    cross = np.empty((V, 3, 2, N))
    np.multiply(X1, a2, out=cross[:, 0])
    cross[:, 0] -= X2 * a1
    np.multiply(X2, a0, out=cross[:, 1])
    cross[:, 1] -= X0 * a2
    np.multiply(X0, a1, out=cross[:, 2])
    cross[:, 2] -= X1 * a0
    Jl = left_jacobian_so3(rvecs)  # (V, 3, 3)
    J[:, m:m + 3] = (Jl.transpose(0, 2, 1) @ cross.reshape(V, 3, 2 * N)).reshape(V, 3, 2, N)
    return uv, X_cam, J


def project_views(params: np.ndarray, rvecs: np.ndarray, tvecs: np.ndarray,
                  X_board: np.ndarray, jacobian: bool = False, lens: str = "k1k2p1p2"):
    """Project board points of V views at once, with Jacobians (:func:`projection_rows`).

    Parameters
    ----------
    params : array, shape (5 + n_dist,)
        Intrinsics ordered as :func:`intrinsic_names` of ``lens``.
    rvecs, tvecs : array, shape (V, 3)
        Board poses ``T_cam_board``.
    X_board : array, shape (V, N, 3)
        Board points of each view (pad views with fewer points and mask the residuals).
    jacobian : bool
    lens : str
        One of :data:`LENSES`.

    Returns
    -------
    uv : array, shape (V, N, 2)
    J_intr : array, shape (V, N, 2, 5 + n_dist)
        ``∂uv/∂params`` (only with ``jacobian=True``).
    J_pose : array, shape (V, N, 2, 6)
        ``∂uv/∂(rvec, tvec)`` of the view's own pose (only with ``jacobian=True``).
    X_cam : array, shape (V, N, 3)
        The points in the camera frame (to check that they lie in front).

    The arrays are transposed views of :func:`projection_rows`' rows.
    """
    out = projection_rows(params, rvecs, tvecs, X_board, jacobian, lens=lens)
    uv, X_cam = out[0].transpose(0, 2, 1), out[1].transpose(0, 2, 1)
    if not jacobian:
        return uv, X_cam
    J = out[2].transpose(0, 3, 2, 1)  # (V, N, 2, n + 6)
    n = len(params)
    return uv, J[..., :n], J[..., n:], X_cam


__all__ = [
    "CameraModel",
    "CalibrationError",
    "INTRINSIC_NAMES",
    "DISTORTION_NAMES",
    "LENSES",
    "LENS_DISTORTION_NAMES",
    "distortion_names",
    "intrinsic_names",
    "project_views",
    "projection_rows",
    "valid_lens",
]
