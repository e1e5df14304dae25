"""Rotations and rigid transforms: Rodrigues vectors, SO(3) projection, 4×4 poses, validation.

Conventions
-----------
- ``T_a_b`` (4, 4) maps coordinates in frame b into frame a: ``X_a = R @ X_b + t`` with
  ``R = T_a_b[:3, :3]`` and ``t = T_a_b[:3, 3]`` (metres).
- A rotation vector ``rvec`` (3,) is the axis times the angle (radians), as OpenCV's
  ``cv2.Rodrigues``; a board pose ``(rvec, tvec)`` is ``T_cam_board``.
- Stereo extrinsics ``(R, T)`` map the left camera into the right: ``X_right = R X_left + T``.

Every transform that enters the application from a file, a config or a caller is checked by
:func:`check_transform` (or :func:`check_rotation` for a bare 3×3 rotation), one rule with one
tolerance, :data:`RIGID_TOLERANCE`.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidInputError

#: Largest ``|RᵀR − I|`` (max-abs entry) accepted for a rotation: 1e-6, i.e. about 1e-6 of
#: scale or shear. Rotations written as text with 8+ significant digits pass; anything that
#: moves a point at 1 m by more than ~1 µm does not.
RIGID_TOLERANCE = 1e-6

_FIX = "write a proper rigid transform (rotation with det +1, translation in metres)"


# --------------------------------------------------------------------------------------
# Rotations
# --------------------------------------------------------------------------------------


def skew_matrix(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]_x``.

    Parameters
    ----------
    v : array, shape (..., 3)

    Returns
    -------
    S : array, shape (..., 3, 3)
        ``S @ w == np.cross(v, w)``.
    """
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def _rotation_coefficients(theta: np.ndarray):
    """``sin θ/θ``, ``(1 − cos θ)/θ²`` and ``(θ − sin θ)/θ³`` with Taylor series near 0."""
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (t - np.sin(t)) / (t * t * t))
    return a, b, c


def rotation_from_rvec(rvec: np.ndarray) -> np.ndarray:
    """Rotation matrices from rotation vectors (Rodrigues).

    Parameters
    ----------
    rvec : array, shape (..., 3)
        Axis times angle (radians).

    Returns
    -------
    R : array, shape (..., 3, 3)
    """
    rvec = np.asarray(rvec, dtype=float)
    theta = np.linalg.norm(rvec, axis=-1)
    a, b, _ = _rotation_coefficients(theta)
    K = skew_matrix(rvec)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def rvec_from_rotation(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices (inverse of :func:`rotation_from_rvec`).

    Parameters
    ----------
    R : array, shape (..., 3, 3)
        Proper rotations.

    Returns
    -------
    rvec : array, shape (..., 3)
        Angle in [0, π].
    """
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    out = Rotation.from_matrix(flat).as_rotvec()
    return out.reshape(R.shape[:-2] + (3,))


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """Nearest rotation in the Frobenius norm (SVD projection onto SO(3)).

    Parameters
    ----------
    M : array, shape (..., 3, 3)

    Returns
    -------
    R : array, shape (..., 3, 3)
        ``U diag(1, 1, det(U Vᵀ)) Vᵀ``.
    """
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros(M.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return U @ D @ Vt


def left_jacobian_so3(rvec: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3), ``J_l = I + (1 − cos θ)/θ² [r]_x + (θ − sin θ)/θ³ [r]_x²``.

    Parameters
    ----------
    rvec : array, shape (..., 3)

    Returns
    -------
    J_l : array, shape (..., 3, 3)
        ``δ(R(r) X) = −[R X]_x J_l(r) δr``.
    """
    rvec = np.asarray(rvec, dtype=float)
    _, b, c = _rotation_coefficients(np.linalg.norm(rvec, axis=-1))
    K = skew_matrix(rvec)
    return np.eye(3) + b[..., None, None] * K + c[..., None, None] * (K @ K)


# --------------------------------------------------------------------------------------
# Rigid transforms
# --------------------------------------------------------------------------------------


def transform_from_rt(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Compose a homogeneous transform from its rotation and translation.

    Parameters
    ----------
    R : array, shape (..., 3, 3)
        Rotations (not checked: pass what :func:`check_rotation` accepted or built).
    t : array, shape (..., 3)
        Translations (metres).

    Returns
    -------
    T : array, shape (..., 4, 4)
        ``[[R, t], [0, 0, 0, 1]]``.
    """
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    lead = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(lead + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def transform_from_rvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """``T_cam_board`` (..., 4, 4) of Rodrigues poses ``(rvec, tvec)`` (rad, metres)."""
    return transform_from_rt(rotation_from_rvec(rvec), tvec)


def invert_transform(T_a_b: np.ndarray) -> np.ndarray:
    """``T_b_a`` of rigid transforms ``T_a_b`` (..., 4, 4): ``[[Rᵀ, −Rᵀ t], [0, 1]]``.

    Exact for rigid transforms (no matrix inverse, so no rounding from one); the input is
    assumed rigid — validate it with :func:`check_transform` where it comes from outside.
    """
    T_a_b = np.asarray(T_a_b, dtype=float)
    Rt = np.swapaxes(T_a_b[..., :3, :3], -1, -2)
    return transform_from_rt(Rt, -(Rt @ T_a_b[..., :3, 3, None])[..., 0])


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``T_world_cam`` of a camera at ``position`` whose optical axis points at ``target``.

    Camera frame: z forward, x right, y down, with x horizontal in a Z-up world (the image
    upright). ``target − position`` must not be vertical (no horizontal x is defined then).

    Parameters
    ----------
    position, target : array, shape (3,)
        World coordinates (metres).

    Returns
    -------
    T_world_cam : array, shape (4, 4)
    """
    position = np.asarray(position, dtype=float)
    z = np.asarray(target, dtype=float) - position
    z /= np.linalg.norm(z)
    # x = (0, 0, -1) × z and y = z × x written out: np.cross of two 3-vectors costs ~20 µs,
    # and the demo's scenario places its sheets by trying thousands of poses
    x = np.array([z[1], -z[0], 0.0])
    x /= np.linalg.norm(x)
    y = np.array([z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2],
                  z[0] * x[1] - z[1] * x[0]])
    return transform_from_rt(np.column_stack([x, y, z]), position)


def stereo_right_pose(T_world_left, R, T) -> np.ndarray:
    """``T_world_right`` (4, 4) from the left pose and stereo extrinsics ``X_right = R X_left + T``.

    Both inputs are validated with :func:`check_transform` (names ``T_world_left`` and
    ``[R | T]``).
    """
    T_world_left = check_transform(T_world_left, name="T_world_left")
    T_right_left = check_transform(
        transform_from_rt(np.asarray(R, dtype=float), np.asarray(T, dtype=float).reshape(3)),
        name="[R | T]")
    return T_world_left @ invert_transform(T_right_left)


# --------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------


def _rotation_defect(R: np.ndarray, tol: float) -> str | None:
    """What is wrong with a finite 3×3 block as a rotation, None if it is one within ``tol``."""
    with np.errstate(over="ignore", invalid="ignore"):  # entries of 1e300: an inf defect
        err = float(np.max(np.abs(R.T @ R - np.eye(3))))
        det = float(np.linalg.det(R))
    if err <= tol:
        return None if det > 0 else f"is a reflection (det = {det:+.3f}), not a rotation"
    s = np.linalg.svd(R, compute_uv=False)
    if s[0] <= tol:
        return "is a zero rotation block (all entries 0)"
    reflected = " and a reflection" if det < 0 else ""
    if s[0] - s[2] <= tol * s[0]:
        return f"is scaled by {s.mean():.6g}{reflected} (|RᵀR − I| = {err:.1e})"
    return (f"is not orthonormal{reflected} (|RᵀR − I| = {err:.1e}, singular values "
            f"{np.array2string(s, precision=4)})")


def check_rotation(R, name: str = "R", tol: float = RIGID_TOLERANCE,
                   fix: str = "project it with calibration.poses.nearest_rotation or pass a "
                   "rotation vector through calibration.poses.rotation_from_rvec") -> np.ndarray:
    """Validate a rotation matrix: finite, (3, 3), ``|RᵀR − I| ≤ tol`` (max-abs), det = +1.

    Parameters
    ----------
    R : array_like, shape (3, 3)
    name : str
        What ``R`` is, for the message (a parameter, or ``"FILE: key"``).
    tol : float
        Largest accepted max-abs entry of ``RᵀR − I``; default :data:`RIGID_TOLERANCE` (1e-6).
    fix : str
        What to do, appended to the message.

    Returns
    -------
    R : ndarray, shape (3, 3), float

    Raises
    ------
    InvalidInputError
        One line naming ``name``, what is wrong (shape, NaN/inf, zero block, scale,
        reflection, shear) and ``fix``.
    """
    try:
        R = np.asarray(R, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} is not a 3×3 array of numbers; {fix}") from None
    if R.shape != (3, 3):
        raise InvalidInputError(f"{name} must be a 3×3 rotation matrix, got shape {R.shape}; "
                                f"{fix}")
    if not np.all(np.isfinite(R)):
        raise InvalidInputError(f"{name} contains NaN or inf; {fix}")
    defect = _rotation_defect(R, tol)
    if defect is not None:
        raise InvalidInputError(f"{name} {defect}; {fix}")
    return R


def check_transform(T, name: str = "T", tol: float = RIGID_TOLERANCE,
                    fix: str = _FIX) -> np.ndarray:
    """Validate a rigid transform (after pytransform3d's ``check_transform``).

    Accepted: a finite (4, 4) array whose last row is exactly (0, 0, 0, 1) and whose
    rotation block ``R`` is orthonormal, ``max |RᵀR − I| ≤ tol``, with ``det R = +1``.

    Parameters
    ----------
    T : array_like, shape (4, 4)
        ``T_a_b`` (translation in metres).
    name : str
        What ``T`` is, for the message: a parameter (``"T_world_cam"``) or a file and key
        (``"registration.json: T_base_cam"``).
    tol : float
        Largest accepted max-abs entry of ``RᵀR − I``; default :data:`RIGID_TOLERANCE` (1e-6).
        The same rule and tolerance guard the goals and tool of :class:`guidance.Puma560`.
    fix : str
        What to do, appended to the message.

    Returns
    -------
    T : ndarray, shape (4, 4), float

    Raises
    ------
    InvalidInputError
        One line naming ``name``, what is wrong (shape, NaN/inf, last row, zero rotation,
        scale, reflection, shear) and ``fix``.
    """
    try:
        T = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} is not a 4x4 array of numbers; {fix}") from None
    if T.shape != (4, 4):
        raise InvalidInputError(f"{name} must be a 4x4 homogeneous transform, got shape "
                                f"{T.shape}; {fix}")
    if not np.all(np.isfinite(T)):
        raise InvalidInputError(f"{name} contains NaN or inf; {fix}")
    if np.any(T[3] != (0.0, 0.0, 0.0, 1.0)):
        raise InvalidInputError(f"{name} has last row {T[3].tolist()}, not (0, 0, 0, 1) "
                                f"(projective or scaled); {fix}")
    defect = _rotation_defect(T[:3, :3], tol)
    if defect is not None:
        raise InvalidInputError(f"{name}: the rotation block {defect}; {fix}")
    return T


__all__ = [
    "RIGID_TOLERANCE",
    "check_rotation",
    "check_transform",
    "invert_transform",
    "left_jacobian_so3",
    "look_at",
    "nearest_rotation",
    "rotation_from_rvec",
    "rvec_from_rotation",
    "skew_matrix",
    "stereo_right_pose",
    "transform_from_rt",
    "transform_from_rvec",
]
