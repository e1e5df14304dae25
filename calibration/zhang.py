"""Zhang's closed-form initialization (Zhang 2000, §3.1 and §3.3), the baseline.

From the homographies of all points, the image of the absolute conic B = A⁻ᵀA⁻¹ (with skew
γ) is the null vector of the stacked constraints v₁₂ᵀb = 0, (v₁₁ − v₂₂)ᵀb = 0; the
intrinsics follow in closed form, the extrinsics from r₁ = λA⁻¹h₁, r₂ = λA⁻¹h₂, t = λA⁻¹h₃,
and the radial coefficients k1, k2 by linear least squares (Zhang's eq. (13)).  With two
views γ is fixed to 0 by the extra row [0, 1, 0, 0, 0, 0]b = 0.
"""

from __future__ import annotations

import numpy as np

from .errors import DegenerateConfigurationError
from .homography import fit_homography
from .poses import nearest_rotation, rotation_from_rvec, rvec_from_rotation


def _v(H: np.ndarray, i: int, j: int) -> np.ndarray:
    hi, hj = H[:, i], H[:, j]
    return np.array([
        hi[0] * hj[0],
        hi[0] * hj[1] + hi[1] * hj[0],
        hi[1] * hj[1],
        hi[2] * hj[0] + hi[0] * hj[2],
        hi[2] * hj[1] + hi[1] * hj[2],
        hi[2] * hj[2],
    ])


def intrinsics_from_homographies(Hs: np.ndarray, zero_skew: bool = False) -> np.ndarray:
    """Zhang's closed form: ``K`` (3×3) from V ≥ 2 (3 with skew) homographies.

    Parameters
    ----------
    Hs : array, shape (V, 3, 3)
    zero_skew : bool
        Add the constraint γ = 0 (needed with two views).
    """
    rows = []
    for H in Hs:
        H = H / np.linalg.norm(H)
        rows.append(_v(H, 0, 1))
        rows.append(_v(H, 0, 0) - _v(H, 1, 1))
    if zero_skew:
        rows.append(np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    Vm = np.array(rows)
    # precondition the columns: B's entries differ by orders of magnitude
    scale = np.linalg.norm(Vm, axis=0)
    scale[scale == 0] = 1.0
    _, s, Vt = np.linalg.svd(Vm / scale)
    b = Vt[-1] / scale
    B11, B12, B22, B13, B23, B33 = b
    den = B11 * B22 - B12**2
    if abs(den) < 1e-300 or B11 == 0:
        raise DegenerateConfigurationError(
            "Zhang's closed form is singular: the board poses do not determine the intrinsics "
            "— use views with the board tilted about different axes")
    v0 = (B12 * B13 - B11 * B23) / den
    lam = B33 - (B13**2 + v0 * (B12 * B13 - B11 * B23)) / B11
    alpha2 = lam / B11
    beta2 = lam * B11 / den
    if alpha2 <= 0 or beta2 <= 0:
        raise DegenerateConfigurationError(
            "Zhang's closed form gave an imaginary focal length: the views are degenerate "
            "(e.g. all boards parallel to the image plane) — tilt the board in several views")
    alpha = np.sqrt(alpha2)
    beta = np.sqrt(beta2)
    gamma = -B12 * alpha**2 * beta / lam
    u0 = gamma * v0 / beta - B13 * alpha**2 / lam
    return np.array([[alpha, gamma, u0], [0.0, beta, v0], [0.0, 0.0, 1.0]])


def extrinsics_from_homography(H: np.ndarray, K: np.ndarray):
    """r₁ = λA⁻¹h₁, r₂ = λA⁻¹h₂, t = λA⁻¹h₃, R projected onto SO(3)."""
    Kinv = np.linalg.inv(K)
    M = Kinv @ H
    lam = 1.0 / np.linalg.norm(M[:, 0])
    if M[2, 2] * lam < 0:  # the board must lie in front of the camera
        lam = -lam
    r1, r2, t = lam * M[:, 0], lam * M[:, 1], lam * M[:, 2]
    R = nearest_rotation(np.column_stack([r1, r2, np.cross(r1, r2)]))
    return R, t


def radial_from_poses(K, rvecs, tvecs, object_points, image_points) -> np.ndarray:
    """Zhang's eq. (13): k1, k2 by linear least squares with the other parameters fixed."""
    u0, v0 = K[0, 2], K[1, 2]
    rows, rhs = [], []
    for rv, tv, X, uv in zip(rvecs, tvecs, object_points, image_points, strict=True):
        Xc = X @ rotation_from_rvec(rv).T + tv
        xy = Xc[:, :2] / Xc[:, 2:3]
        r2 = (xy**2).sum(axis=1)
        u = K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + u0
        v = K[1, 1] * xy[:, 1] + v0
        rows.append(np.column_stack([(u - u0) * r2, (u - u0) * r2**2]))
        rows.append(np.column_stack([(v - v0) * r2, (v - v0) * r2**2]))
        rhs.append(uv[:, 0] - u)
        rhs.append(uv[:, 1] - v)
    k, *_ = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)
    return k


def initial_estimate(object_points, image_points):
    """Zhang's full initialization.

    Returns
    -------
    params : array, shape (9,)
        fx, fy, cx, cy, γ, k1, k2 and p1 = p2 = 0.
    params_linear : array, shape (9,)
        The closed form before the radial least squares (k1 = k2 = 0).
    rvecs, tvecs : array, shape (V, 3)
    """
    Hs = np.array([fit_homography(X[:, :2], uv, view=i)
                   for i, (X, uv) in enumerate(zip(object_points, image_points, strict=True))])
    K = intrinsics_from_homographies(Hs, zero_skew=len(Hs) < 3)
    rvecs, tvecs = [], []
    for H in Hs:
        R, t = extrinsics_from_homography(H, K)
        rvecs.append(rvec_from_rotation(R))
        tvecs.append(t)
    rvecs, tvecs = np.array(rvecs), np.array(tvecs)
    k = radial_from_poses(K, rvecs, tvecs, object_points, image_points)
    lin = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1], 0.0, 0.0, 0.0, 0.0])
    params = lin.copy()
    params[5:7] = k
    return params, lin, rvecs, tvecs
