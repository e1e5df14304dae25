"""Projection uncertainty: the 1σ of a pixel's projection through the full covariance.

What a user needs to know of a calibration is how wrong its *projections* are, not its
parameters one by one.  As mrcal's ``projection_uncertainty`` (its "mean-pcam" method):

1. a pixel ``q`` of the camera is unprojected to a point at Euclidean distance ``D``
   along its ray, ``p_cam = D · ray(q)`` (at ``D = inf``: the ray's direction);
2. the point is fixed in the frames of the calibration-time boards:
   ``p_board,i = T_cam_board,i⁻¹ p_cam`` for every view i (through the camera's
   extrinsics ``T_cam_ref`` first when the boards' poses are those of another camera, the
   left one of a stereo rig);
3. with the parameters θ perturbed, the point goes back through the perturbed poses and
   their mean is projected with the perturbed intrinsics:
   ``q*(θ) = π(T_cam_ref(θ) · (1/V) Σ_i T_ref_board,i(θ) p_board,i; intrinsics(θ))``.

Its covariance is ``J Σ Jᵀ`` with ``J = ∂q*/∂θ`` (analytic, here) and ``Σ = σ² (JᵀJ)⁻¹``
the refinement's covariance of every parameter (intrinsics, extrinsics and board poses,
cross terms included), evaluated by blocks from the arrowhead normal matrix
(:func:`calibration.refine.arrowhead_blocks`) without forming the full inverse.

The map's summary per pixel is the **major semi-axis** of the 2×2 covariance's 1σ
ellipse, ``√λ_max`` (mrcal's "worst direction"), in pixels.

Conventions as :mod:`calibration.camera`: ``T_a_b`` maps frame b into frame a, poses are
``(rvec, tvec)`` with ``X_a = R(rvec) X_b + tvec``; pixels ``(u, v)``, (0, 0) the centre
of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import CameraModel, intrinsic_names, projection_rows
from .errors import InvalidInputError
from .noise_model import sandwich_propagated
from .poses import left_jacobian_so3, rotation_from_rvec, skew_matrix
from .refine import arrowhead_inverse

#: A grid pixel whose ray does not project back to it within this (px) is left out (NaN):
#: beyond the reach of the lens model (the fisheye past 90°, a polynomial past its fold).
ROUND_TRIP_PX = 1e-3


@dataclass
class CameraCovariance:
    """One camera of a calibration with what its projection uncertainty needs.

    Attributes
    ----------
    camera : CameraModel
    rvecs, tvecs : array, shape (V, 3)
        The calibration-time board poses ``T_ref_board`` (the reference frame is the camera's
        own for one camera, the left camera's for a stereo rig).
    normal : (A, B, C)
        Blocks of JᵀJ at the optimum for unit noise (:func:`calibration.refine.arrowhead_blocks`):
        A (m, m) the shared parameters, B (V, m, 6) their coupling to each pose, C (V, 6, 6)
        each pose ``(rvec, tvec)``.  ``σ² (JᵀJ)⁻¹`` is the covariance of every parameter.
    sigma : float
        The corners' noise, px (per coordinate).
    intrinsic_columns : int array, shape (5 + n_dist,)
        Column of A of each of ``camera.params`` (``intrinsic_names(lens)`` order), −1
        where the calibration held it fixed.
    extrinsics : (rvec, tvec) or None
        ``T_cam_ref``; None for the reference camera (identity).
    extrinsic_columns : int array, shape (6,), or None
        Columns of A of the extrinsics' ``(rvec, tvec)``.
    meat : (MA, MB, MC) or None
        ``Σ_v J_vᵀ Σ_v J_v`` by the blocks of ``normal`` (px²): the corners' noise of the
        calibration (:mod:`calibration.noise_model`), the covariance then the sandwich
        ``H⁻¹ M H⁻¹``; None: independent noise of ``sigma``, ``σ² H⁻¹``.
    """

    camera: CameraModel
    rvecs: np.ndarray
    tvecs: np.ndarray
    normal: tuple
    sigma: float
    intrinsic_columns: np.ndarray
    extrinsics: tuple | None = None
    extrinsic_columns: np.ndarray | None = None
    meat: tuple | None = None

    def __post_init__(self):
        self.rvecs = np.asarray(self.rvecs, float).reshape(-1, 3)
        self.tvecs = np.asarray(self.tvecs, float).reshape(-1, 3)
        A, B, C = (np.asarray(b, float) for b in self.normal)
        V = len(self.rvecs)
        m = A.shape[0] if A.ndim == 2 else -1
        if A.shape != (m, m) or B.shape != (V, m, 6) or C.shape != (V, 6, 6):
            raise InvalidInputError(
                f"the normal blocks must be A (m, m), B (V, m, 6), C (V, 6, 6) for the {V} "
                f"views, got {A.shape}, {B.shape}, {C.shape}")
        self.normal = (A, B, C)
        if self.meat is not None:
            self.meat = tuple(np.asarray(b, float) for b in self.meat)
            if tuple(b.shape for b in self.meat) != (A.shape, B.shape, C.shape):
                raise InvalidInputError(
                    f"the noise blocks must have the normal blocks' shapes {A.shape}, "
                    f"{B.shape}, {C.shape}, got {[b.shape for b in self.meat]}")
        self.intrinsic_columns = np.asarray(self.intrinsic_columns, int).reshape(-1)
        if len(self.intrinsic_columns) != len(self.camera.params):
            raise InvalidInputError(
                f"intrinsic_columns must give one column per intrinsic of lens "
                f"{self.camera.lens!r} ({len(self.camera.params)}), got "
                f"{len(self.intrinsic_columns)}")
        cols = [self.intrinsic_columns]
        if self.extrinsics is not None:
            self.extrinsics = tuple(np.asarray(v, float).reshape(3) for v in self.extrinsics)
            self.extrinsic_columns = np.asarray(self.extrinsic_columns, int).reshape(6)
            cols.append(self.extrinsic_columns)
        allc = np.concatenate(cols)
        if allc.max(initial=-1) >= m:
            raise InvalidInputError(f"a parameter column exceeds the {m} shared parameters")
        if not (np.isfinite(self.sigma) and self.sigma >= 0):
            raise InvalidInputError(f"sigma must be a finite noise level ≥ 0 px, got "
                                    f"{self.sigma!r}")

    @property
    def n_views(self) -> int:
        return len(self.rvecs)

    def extrinsic_rt(self) -> tuple[np.ndarray, np.ndarray]:
        """``(rvec, tvec)`` of ``T_cam_ref`` (zeros for the reference camera)."""
        if self.extrinsics is None:
            return np.zeros(3), np.zeros(3)
        return self.extrinsics


def camera_covariance(result) -> CameraCovariance:
    """The :class:`CameraCovariance` of a :class:`calibration.CalibrationResult`.

    Raises
    ------
    InvalidInputError
        The result carries no normal blocks (``normal_blocks`` is None).
    """
    if getattr(result, "normal_blocks", None) is None:
        raise InvalidInputError("this calibration result carries no normal blocks "
                                "(normal_blocks); calibrate again with this version")
    names = list(result.free_names)
    cols = [names.index(n) if n in names else -1 for n in intrinsic_names(result.camera.lens)]
    return CameraCovariance(result.camera, result.rvecs, result.tvecs, result.normal_blocks,
                            result.sigma, np.array(cols),
                            meat=getattr(result, "meat_blocks", None))


def stereo_camera_covariance(result, side: str) -> CameraCovariance:
    """The :class:`CameraCovariance` of one camera of a
    :class:`calibration.StereoCalibrationResult` (``side`` ``"left"`` or ``"right"``).

    The board poses are ``T_left_board``; the right camera's extrinsics are
    ``T_right_left`` (``R``, ``T``), whose 1σ counts for its projections.
    """
    if side not in ("left", "right"):
        raise InvalidInputError(f"side must be 'left' or 'right', got {side!r}")
    if getattr(result, "normal_blocks", None) is None:
        raise InvalidInputError("this stereo result carries no normal blocks "
                                "(normal_blocks); calibrate again with this version")
    return covariance_from_names(getattr(result, side), result.rvecs, result.tvecs,
                                 result.normal_blocks, result.sigma,
                                 list(result.covariance_names), side, result.rvec, result.T,
                                 meat=getattr(result, "meat_blocks", None))


def covariance_from_names(camera: CameraModel, rvecs, tvecs, normal, sigma: float,
                          names: list, side: str | None = None, rvec=None, T=None,
                          meat: tuple | None = None) -> CameraCovariance:
    """A :class:`CameraCovariance` whose shared-block columns are named.

    Parameters
    ----------
    names : list of str
        Name of each column of A: the free intrinsics (``"fx"`` …, or ``"left.fx"`` …
        with a ``side``), then for a rig ``"rvec.x" … "T.z"`` of ``T_right_left``.
    side : {None, "left", "right"}
        None: one camera (the columns are its intrinsics' names).
    rvec, T : array, shape (3,)
        ``T_right_left`` of a rig: the right camera's extrinsics.
    meat : (MA, MB, MC), optional
        The noise blocks (:class:`CameraCovariance`).
    """
    prefix = "" if side is None else side + "."
    cols = np.array([names.index(prefix + n) if prefix + n in names else -1
                     for n in intrinsic_names(camera.lens)])
    if side != "right":
        return CameraCovariance(camera, rvecs, tvecs, normal, sigma, cols, meat=meat)
    ext = [names.index(n) for n in ("rvec.x", "rvec.y", "rvec.z", "T.x", "T.y", "T.z")]
    return CameraCovariance(camera, rvecs, tvecs, normal, sigma, cols, (rvec, T),
                            np.array(ext), meat)


def image_grid(image_size, n_width: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of a regular grid over the image, its corners included.

    Returns
    -------
    u : array, shape (W,)
        From 0 to width − 1.
    v : array, shape (H,)
        From 0 to height − 1, spaced about as ``u`` (H ≥ 2).
    """
    w, h = (int(s) for s in image_size)
    if w < 2 or h < 2:
        raise InvalidInputError(f"the image size must be known (≥ 2×2 px), got {image_size!r}")
    n_h = max(2, int(round((n_width - 1) * (h - 1) / (w - 1))) + 1)
    return np.linspace(0.0, w - 1.0, n_width), np.linspace(0.0, h - 1.0, n_h)


def valid_rays(camera, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit rays (N, 3) of pixels (N, 2) and where they are valid (in front, and projecting
    back to the pixel within :data:`ROUND_TRIP_PX`); invalid rows are the optical axis.

    ``camera`` is anything with ``rays(uv)`` and ``project(X_cam)`` (a CameraModel)."""
    rays = camera.rays(uv)
    ok = np.all(np.isfinite(rays), axis=1) & (rays[:, 2] > 1e-9)
    back = np.full_like(uv, np.inf)
    if ok.any():
        back[ok] = camera.project(rays[ok])
    ok &= np.linalg.norm(back - uv, axis=1) < ROUND_TRIP_PX
    rays[~ok] = (0.0, 0.0, 1.0)
    return rays, ok


def fixed_points(cc: CameraCovariance, uv: np.ndarray, distance: float):
    """The query points in the reference frame, step 1–2 of the module's recipe.

    Returns
    -------
    p_cam, p_ref : array, shape (N, 3)
        The points (at ``distance = inf``: unit directions) in the camera's frame and in
        the reference frame.
    w : float
        1 for points, 0 for directions (translations do not move a direction).
    valid : bool array, shape (N,)
    """
    distance = float(distance)
    if not distance > 0:
        raise InvalidInputError(f"distance must be > 0 (board units) or inf, got {distance}")
    rays, valid = valid_rays(cc.camera, np.asarray(uv, float).reshape(-1, 2))
    w = 0.0 if np.isinf(distance) else 1.0
    p_cam = rays if w == 0.0 else rays * distance
    r, t = cc.extrinsic_rt()
    R = rotation_from_rvec(r)
    p_ref = (p_cam - w * t) @ R  # Rᵀ (p_cam − w t)
    return p_cam, p_ref, w, valid


def projection_jacobians(cc: CameraCovariance, p_cam: np.ndarray, p_ref: np.ndarray,
                         w: float) -> tuple[np.ndarray, np.ndarray]:
    """``∂q*/∂θ`` of step 3 at the optimum, split as the normal blocks are.

    Returns
    -------
    a : array, shape (N, 2, m)
        With respect to the shared parameters (the camera's free intrinsics and, for a
        camera that is not the reference, its extrinsics).
    b : array, shape (N, 2, V, 6)
        With respect to each view's pose ``(rvec, tvec)``.
    """
    N = len(p_cam)
    A = cc.normal[0]
    m, V = A.shape[0], cc.n_views
    # intrinsics and ∂q/∂p_cam from the solvers' projection (pose = identity)
    _, _, J = projection_rows(cc.camera.params, np.zeros((1, 3)), np.zeros((1, 3)),
                              p_cam[None], jacobian=True, lens=cc.camera.lens)
    n = len(cc.camera.params)
    J_intr = J[0, :n].transpose(2, 1, 0)  # (N, 2, n)
    M = J[0, n + 3:].transpose(2, 1, 0)  # ∂q/∂p_cam, (N, 2, 3)
    a = np.zeros((N, 2, m))
    for k, c in enumerate(cc.intrinsic_columns):
        if c >= 0:
            a[:, :, c] += J_intr[:, :, k]
    r_cr, t_cr = cc.extrinsic_rt()
    R_cr = rotation_from_rvec(r_cr)
    if cc.extrinsics is not None:
        # p_cam = R(r) p_ref + w t: ∂/∂r = −[p_cam − w t]_x J_l(r), ∂/∂t = w I
        d_r = -skew_matrix(p_cam - w * t_cr) @ left_jacobian_so3(r_cr)
        cols = cc.extrinsic_columns
        a[:, :, cols[:3]] += M @ d_r
        a[:, :, cols[3:]] += w * M
    # p_ref = (1/V) Σ_i (R_i p_board,i + w t_i), R_i p_board,i = p_ref − w t_i
    MR = M @ R_cr / V  # (N, 2, 3)
    arm = p_ref[:, None, :] - w * cc.tvecs[None]  # (N, V, 3)
    d_ri = -skew_matrix(arm) @ left_jacobian_so3(cc.rvecs)[None]  # (N, V, 3, 3)
    b = np.empty((N, 2, V, 6))
    b[..., :3] = np.einsum("nkj,nvjl->nkvl", MR, d_ri)
    b[..., 3:] = w * MR[:, :, None, :]
    return a, b


def propagated_covariance(normal: tuple, sigma: float, a: np.ndarray, b: np.ndarray,
                          meat: tuple | None = None) -> np.ndarray:
    """``σ² J (JᵀJ)⁻¹ Jᵀ`` of quantities with Jacobian ``J = [a | b]``, by blocks (with
    ``meat``: the sandwich of :func:`calibration.noise_model.sandwich_propagated`).

    With ``H = [[A, B], [Bᵀ, C]]`` (C block-diagonal over the views) and
    ``S = A − Σ_v B_v C_v⁻¹ B_vᵀ``: ``J H⁻¹ Jᵀ = e S⁻¹ eᵀ + Σ_v b_v C_v⁻¹ b_vᵀ`` with
    ``e = a − Σ_v b_v C_v⁻¹ B_vᵀ``, exact, in O(V) per quantity.

    Parameters
    ----------
    normal : (A (m, m), B (V, m, 6), C (V, 6, 6))
    a : array, shape (N, k, m)
    b : array, shape (N, k, V, 6)

    Returns
    -------
    cov : array, shape (N, k, k)
    """
    if meat is not None:
        return sandwich_propagated(normal, meat, a, b)
    A, B, C = normal
    S_inv, C_inv, BC = arrowhead_inverse(A, B, C)  # names a singular block if there is one
    e = a - np.einsum("nkvj,vaj->nka", b, BC)
    bC = np.einsum("nkvi,vij->nkvj", b, C_inv)
    cov = e @ S_inv @ e.transpose(0, 2, 1) + np.einsum("nkvj,nlvj->nkl", bC, b)
    return sigma**2 * cov


def projection_covariance(cc: CameraCovariance, uv, distance: float) -> np.ndarray:
    """2×2 covariance (px²) of the projection of the point at ``distance`` behind each pixel.

    Parameters
    ----------
    cc : CameraCovariance
    uv : array, shape (N, 2)
        Pixels of the camera.
    distance : float
        Euclidean distance from the camera (board units), or ``inf``.

    Returns
    -------
    cov : array, shape (N, 2, 2)
        NaN where the pixel's ray is beyond the lens model's reach.
    """
    p_cam, p_ref, w, valid = fixed_points(cc, uv, distance)
    cov = np.full((len(p_cam), 2, 2), np.nan)
    if valid.any():
        a, b = projection_jacobians(cc, p_cam[valid], p_ref[valid], w)
        cov[valid] = propagated_covariance(cc.normal, cc.sigma, a, b, cc.meat)
    return cov


def major_semi_axis(cov: np.ndarray) -> np.ndarray:
    """``√λ_max`` of 2×2 covariances (N, 2, 2): the 1σ ellipse's major semi-axis, (N,)."""
    a, b, d = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    lam = 0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + b * b)
    return np.sqrt(np.maximum(lam, 0.0))


def projection_uncertainty(cc: CameraCovariance, uv, distance: float) -> np.ndarray:
    """1σ (px) of the projection of the point at ``distance`` behind each pixel: the major
    semi-axis of :func:`projection_covariance` (mrcal's worst direction).

    Returns
    -------
    sigma : array, shape (N,)
        NaN where the ray is beyond the lens model's reach.
    """
    return major_semi_axis(projection_covariance(cc, uv, distance))


def boards_median_distance(cc: CameraCovariance, board_points) -> float:
    """Median over the views of the distance from this camera to the board's centre.

    Parameters
    ----------
    board_points : list of arrays, shape (N_i, 2 or 3)
        The board points each view saw (board frame, z = 0); the centre is their mean.
    """
    if len(board_points) != cc.n_views:
        raise InvalidInputError(f"{len(board_points)} views of board points for "
                                f"{cc.n_views} poses; pass one array per view")
    centres = np.array([np.append(np.asarray(X, float)[:, :2].mean(axis=0), 0.0)
                        for X in board_points])
    R = rotation_from_rvec(cc.rvecs)
    p_ref = np.einsum("vij,vj->vi", R, centres) + cc.tvecs
    r, t = cc.extrinsic_rt()
    p_cam = p_ref @ rotation_from_rvec(r).T + t
    return float(np.median(np.linalg.norm(p_cam, axis=1)))


__all__ = [
    "CameraCovariance",
    "ROUND_TRIP_PX",
    "boards_median_distance",
    "camera_covariance",
    "covariance_from_names",
    "fixed_points",
    "image_grid",
    "major_semi_axis",
    "projection_covariance",
    "projection_jacobians",
    "projection_uncertainty",
    "propagated_covariance",
    "stereo_camera_covariance",
    "valid_rays",
]
