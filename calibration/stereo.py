"""Stereo extrinsics: ``calibrate_stereo`` refines both cameras and their relative pose.

Conventions: the rig frame is the left camera's; ``X_right = R @ X_left + T`` (``T_right_left``);
board poses ``(rvec_v, tvec_v)`` are ``T_left_board`` of each view.  Residuals are observed
minus modelled pixels in both images.

Steps
-----
1. Each camera alone with :func:`calibration.calibrate_camera` (mao2004 by default).
2. The initial ``T_right_left`` from the per-view board poses,
   ``T_right_left,v = T_right_board,v · T_left_board,v⁻¹``: rotation by a robust average
   (geodesic L1 mean on SO(3), Weiszfeld iterations from the chordal mean), translation by
   the component-wise median.
3. A joint trust-region refinement (Schur complement over the board poses, as in
   :mod:`calibration.refine`) of both cameras' intrinsics and distortion, the relative
   pose and every board pose, with the analytic block-sparse Jacobian.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import splined
from .board_warp import WARP_NAMES, BoardWarp, WarpEstimate, warp_estimate, warp_start
from .calibrate import (
    CalibrationResult,
    calibrate_camera,
    free_parameters,
    model_parameters,
    validated_views,
)
from .camera import LENSES, CameraModel, intrinsic_names, project_views, valid_lens
from .errors import ConvergenceError, InvalidInputError, TooFewViewsError
from .noise_model import bundle_covariance
from .poses import (
    left_jacobian_so3,
    nearest_rotation,
    rotation_from_rvec,
    rvec_from_rotation,
    skew_matrix,
)
from .refine import (
    Observations,
    arrowhead_blocks,
    arrowhead_covariance,
    lens_valid,
    solve_schur,
)
from .rolling_shutter import LINE_DELAY_NAME, LineDelayEstimate, RollingShutter, line_delay_estimate


def average_rotation(R: np.ndarray, iterations: int = 20) -> np.ndarray:
    """Geodesic L1 mean of rotations (robust to outlier views), shape (3, 3).

    Starts at the chordal L2 mean (SVD projection of ΣRᵢ) and runs Weiszfeld iterations in
    the tangent space.

    Parameters
    ----------
    R : array, shape (V, 3, 3)
    """
    M = nearest_rotation(R.sum(axis=0))
    for _ in range(iterations):
        v = rvec_from_rotation(M.T @ R)  # (V, 3) residual rotations in M's tangent space
        d = np.linalg.norm(v, axis=1)
        w = 1.0 / np.maximum(d, 1e-9)
        step = (w[:, None] * v).sum(axis=0) / w.sum()
        M = M @ rotation_from_rvec(step)
        if np.linalg.norm(step) < 1e-12:
            break
    return M


class StereoProblem:
    """Residuals and Jacobian of the joint stereo refinement.

    Parameter vector: ``[left free intrinsics, right free intrinsics, board warp (with
    ``warp``), left and right line delays (µs/row, with ``rolling``), rvec_rl, T_rl, rvec_0,
    tvec_0, …]``; both cameras carry the same ``lens``.  ``rolling`` is the two cameras'
    :class:`calibration.rolling_shutter.RollingShutter`, each with its own delay.
    """

    def __init__(self, obs_l: Observations, uv_r: np.ndarray, params_l, params_r, free_l,
                 free_r, lens: str = "k1k2p1p2", warp: BoardWarp | None = None,
                 rolling: tuple | None = None):
        self.lens = lens
        self.obs = obs_l
        self.uv_r = uv_r
        self.params_l0 = np.asarray(params_l, float).copy()
        self.params_r0 = np.asarray(params_r, float).copy()
        self.free_l = np.asarray(free_l, bool)
        self.free_r = np.asarray(free_r, bool)
        self.ml = int(self.free_l.sum())
        self.mr = int(self.free_r.sum())
        self.warp = warp
        self.nw = 0 if warp is None else warp.n
        self.rolling = rolling
        self.nrs = 0 if rolling is None else len(rolling)
        self.m = self.ml + self.mr + self.nw + self.nrs + 6
        self.V = obs_l.n_views
        self.loss = "linear"

    def pack(self, pl, pr, r_rl, t_rl, rvecs, tvecs, warp=None, line_delays=None):
        c = np.zeros(self.nw) if warp is None else np.asarray(warp, float)[: self.nw]
        d = np.zeros(self.nrs) if line_delays is None else np.asarray(line_delays, float)
        return np.concatenate([pl[self.free_l], pr[self.free_r], c, d[: self.nrs], r_rl, t_rl,
                               np.concatenate([rvecs, tvecs], axis=1).reshape(-1)])

    def unpack(self, x):
        pl = self.params_l0.copy()
        pr = self.params_r0.copy()
        pl[self.free_l] = x[: self.ml]
        pr[self.free_r] = x[self.ml: self.ml + self.mr]
        k = self.ml + self.mr + self.nw + self.nrs
        r_rl, t_rl = x[k: k + 3], x[k + 3: k + 6]
        poses = x[self.m:].reshape(self.V, 6)
        return pl, pr, r_rl, t_rl, poses[:, :3], poses[:, 3:]

    def warp_of(self, x) -> np.ndarray | None:
        """The board warp's coefficients in ``x`` (None without a warp)."""
        k = self.ml + self.mr
        return None if self.warp is None else x[k:k + self.nw].copy()

    def line_delays_of(self, x) -> np.ndarray | None:
        """The left and right line delays (µs/row) in ``x`` (None without ``rolling``)."""
        k = self.ml + self.mr + self.nw
        return None if self.rolling is None else x[k:k + self.nrs].copy()

    def _shifted(self, x, uv_l, uv_r):
        """Modelled pixels (V, N, 2) of both cameras moved by their rolling shutters."""
        if self.rolling is None:
            return uv_l, uv_r
        d = self.line_delays_of(x)
        lead = d[0] * self.rolling[0].reference  # the left camera's reference instant
        return (uv_l + self.rolling[0].displacement(d[0]),
                uv_r + self.rolling[1].displacement(d[1], lead))

    def board_points(self, x) -> np.ndarray:
        """The board points (V, N, 3) at ``x``: warped when the warp is estimated."""
        return self.obs.X if self.warp is None else self.warp.points(self.obs.X,
                                                                      self.warp_of(x))

    def _right_poses(self, r_rl, t_rl, rvecs, tvecs):
        R_rl = rotation_from_rvec(r_rl)
        R_lb = rotation_from_rvec(rvecs)
        R_rb = R_rl @ R_lb
        return R_rl, R_lb, rvec_from_rotation(R_rb), tvecs @ R_rl.T + t_rl

    def residual_grids(self, x):
        """Observed minus modelled pixels of both cameras, each (V, N, 2)."""
        pl, pr, r_rl, t_rl, rv, tv = self.unpack(x)
        X = self.board_points(x)
        uv_l, _ = project_views(pl, rv, tv, X, lens=self.lens)
        _, _, rv_r, tv_r = self._right_poses(r_rl, t_rl, rv, tv)
        uv_r, _ = project_views(pr, rv_r, tv_r, X, lens=self.lens)
        uv_l, uv_r = self._shifted(x, uv_l, uv_r)
        return self.obs.uv - uv_l, self.uv_r - uv_r

    def cost(self, x) -> float:
        rl, rr = self.residual_grids(x)
        mk = self.obs.mask
        return 0.5 * float((rl[mk] ** 2).sum() + (rr[mk] ** 2).sum()) + self.prior(x)[0]

    def prior(self, x):
        """A splined lens's regularisation of both cameras (:func:`calibration.splined.
        prior_blocks`) on the shared block: ``(cost, A (m, m), g (m,))``, zeros otherwise."""
        A, g = np.zeros((self.m, self.m)), np.zeros(self.m)
        if not splined.is_splined(self.lens):
            return 0.0, A, g
        pl, pr = self.unpack(x)[:2]
        cost = 0.0
        for p, free, sl in ((pl, self.free_l, slice(0, self.ml)),
                            (pr, self.free_r, slice(self.ml, self.ml + self.mr))):
            c, A_p, g_p = splined.prior_blocks(p, self.lens, free)
            cost += c
            A[sl, sl] += A_p
            g[sl] += g_p
        return cost, A, g

    def normal_blocks(self, x):
        r, J, cost = self._rows(x)
        V, N, _, K = J.shape
        blocks = arrowhead_blocks(r.reshape(V, -1), J.reshape(V, -1, K), self.m, cost)
        if not splined.is_splined(self.lens):
            return blocks
        c_p, A_p, g_p = self.prior(x)
        return (blocks[0] + c_p, blocks[1] + A_p, *blocks[2:4], blocks[4] + g_p, blocks[5])

    def velocity_error_rows(self, x, J: np.ndarray) -> np.ndarray | None:
        """The rows (V, N, 4, m + 6) of both cameras' measured velocities' noise for the
        Jacobian ``J`` (V, N, 4, m + 6) at ``x`` (None without them; each camera's
        :meth:`calibration.rolling_shutter.RollingShutter.velocity_error_rows`)."""
        if self.rolling is None or self.rolling[0].noise is None:
            return None
        d = self.line_delays_of(x)
        lead = d[0] * self.rolling[0].reference
        return np.concatenate([self.rolling[0].velocity_error_rows(J[:, :, :2], d[0]),
                               self.rolling[1].velocity_error_rows(J[:, :, 2:], d[1], lead)],
                              axis=2)

    def jacobian_rows(self, x):
        """Residuals (V, 4, N) — model minus observed, left u v then right u v — and their
        Jacobian (V, m + 6, 4, N), 0 where masked (as
        :meth:`calibration.refine.BundleProblem.jacobian_rows`)."""
        r, J, _ = self._rows(x)
        return r.transpose(0, 2, 1), J.transpose(0, 3, 2, 1)

    def _rows(self, x):
        pl, pr, r_rl, t_rl, rv, tv = self.unpack(x)
        X = self.board_points(x)
        V, N = X.shape[:2]
        w = self.obs.mask[..., None].astype(float)
        uv_l, Ji_l, Jp_l, _ = project_views(pl, rv, tv, X, jacobian=True, lens=self.lens)
        R_rl, R_lb, rv_r, tv_r = self._right_poses(r_rl, t_rl, rv, tv)
        uv_r, Ji_r, Jp_r, X_r = project_views(pr, rv_r, tv_r, X, jacobian=True,
                                              lens=self.lens)
        J_Xr = Jp_r[..., 3:]  # ∂uv_r/∂X_right, (V, N, 2, 3)
        # X_right = R_rl (R_lb X + t_lb) + T:
        Y = X_r - t_rl  # R_rl · X_left
        J_rrl = J_Xr @ (-skew_matrix(Y) @ left_jacobian_so3(r_rl))  # ∂/∂r_rl
        J_trl = J_Xr  # ∂/∂T
        J_tlb = J_Xr @ R_rl  # ∂/∂t_lb
        X_rot = np.einsum("vij,vnj->vni", R_lb, X)
        dXl_drlb = -skew_matrix(X_rot) @ left_jacobian_so3(rv)[:, None]  # (V, N, 3, 3)
        J_rlb = J_tlb @ dXl_drlb
        ml, mr, nw = self.ml, self.mr, self.nw
        g = self.m
        k = ml + mr + nw + self.nrs  # the extrinsics' first column
        J = np.zeros((V, N, 4, g + 6))
        J[:, :, :2, :ml] = Ji_l[..., self.free_l]
        J[:, :, :2, g:] = Jp_l
        J[:, :, 2:, ml:ml + mr] = Ji_r[..., self.free_r]
        if self.warp is not None:  # the board's normal: R_lb e_z in the left camera
            J[:, :, :2, ml + mr:ml + mr + nw] = self.warp.point_columns(Jp_l[..., 3:], R_lb)
            J[:, :, 2:, ml + mr:ml + mr + nw] = self.warp.point_columns(J_tlb, R_lb)
        if self.rolling is not None:  # the frames start together: one reference instant,
            d = self.line_delays_of(x)  # the left camera's, at d_l v_ref,l after row 0
            rs_l, rs_r = self.rolling
            J[:, :, :2, k - 2] = rs_l.point_column(d[0])
            J[:, :, 2:, k - 2] = rs_r.lead_column(d[1], d[0] * rs_l.reference) * rs_l.reference
            J[:, :, 2:, k - 1] = rs_r.delay_column(d[1], d[0] * rs_l.reference)
            uv_l, uv_r = self._shifted(x, uv_l, uv_r)
        J[:, :, 2:, k:k + 3] = J_rrl
        J[:, :, 2:, k + 3:g] = J_trl
        J[:, :, 2:, g:g + 3] = J_rlb
        J[:, :, 2:, g + 3:] = J_tlb
        J *= w[..., None]
        r = np.concatenate([(uv_l - self.obs.uv) * w, (uv_r - self.uv_r) * w], axis=-1)
        cost = 0.5 * float((r * r).sum())
        if self.lens == "rational":  # a pole of the lens among the points: step rejected
            X_l = np.einsum("vij,vnj->vin", R_lb, X) + tv[:, :, None]
            if not (lens_valid(pl, X_l, self.obs.mask, self.lens)
                    and lens_valid(pr, X_r.transpose(0, 2, 1), self.obs.mask, self.lens)):
                cost = np.inf
        return r, J, cost


@dataclass
class StereoCalibrationResult:
    """Everything :func:`calibrate_stereo` found.

    Attributes
    ----------
    left, right : CameraModel
    R : array, shape (3, 3)
    T : array, shape (3,)
        ``X_right = R @ X_left + T`` (units of the board points).
    E, F : arrays, shape (3, 3)
        Essential matrix ``[T]_x R`` and fundamental matrix ``K_r⁻ᵀ E K_l⁻¹`` (for
        undistorted pixels).
    rvecs, tvecs : arrays, shape (V, 3)
        Board poses ``T_left_board``.
    rms, rms_left, rms_right : float
        Pixels, over all points of both / one camera.
    per_view_rms : array, shape (V, 2)
        Left and right RMS of each view.
    residuals_left, residuals_right : lists of (N_i, 2) arrays
    epipolar : dict
        Distance (px) of the undistorted right points to the epipolar lines of their left
        partners: ``mean``, ``rms``, ``max``.
    baseline : float
    std : dict
        1σ of every parameter: ``left.fx`` …, ``right.fx`` …, ``rvec`` (3,), ``T`` (3,).
    std_rvecs, std_tvecs : arrays, shape (V, 3)
    sigma : float
        Residual standard deviation per coordinate.
    mono_left, mono_right : CalibrationResult
        The single-camera calibrations it started from (their covariance ``σ² (JᵀJ)⁻¹``:
        the rig's, under the residuals' own noise, is this result's).
    R0, T0 : the robust initial relative pose.
    nit, nfev, status, message : solver diagnostics.
    normal_blocks : (A, B, C) or None
        JᵀJ of the joint refinement at the optimum for unit noise, by blocks: A over the
        parameters of ``covariance_names``, B (V, m, 6) and C (V, 6, 6) over the board poses
        ``T_left_board``; ``sigma² (JᵀJ)⁻¹`` is the covariance of every parameter
        (:mod:`calibration.projection_uncertainty`).
    meat_blocks : (MA, MB, MC) or None
        ``Σ_v J_vᵀ Σ_v J_v`` by the same blocks (px²), the corners' noise: the covariance of
        every parameter is ``H⁻¹ M H⁻¹`` (:mod:`calibration.noise_model`).
    noise : calibration.noise_model.NoiseModel
        The corners' noise (per view and camera, and its correlogram) the covariance assumes.
    board_warp : WarpEstimate or None
        The board's deviation from a plane, shared by both cameras' views
        (:mod:`calibration.board_warp`; its parameters are ``warp.x``, ``warp.y`` of
        ``covariance_names``); None when the board was held flat.
    rolling_shutter_left, rolling_shutter_right : LineDelayEstimate or None
        Each camera's line delay (:mod:`calibration.rolling_shutter`), when
        ``image_velocities`` were given.
    """

    left: CameraModel
    right: CameraModel
    R: np.ndarray
    T: np.ndarray
    E: np.ndarray
    F: np.ndarray
    rvecs: np.ndarray
    tvecs: np.ndarray
    rms: float
    rms_left: float
    rms_right: float
    per_view_rms: np.ndarray
    residuals_left: list
    residuals_right: list
    epipolar: dict
    baseline: float
    std: dict
    std_rvecs: np.ndarray
    std_tvecs: np.ndarray
    sigma: float
    mono_left: CalibrationResult
    mono_right: CalibrationResult
    R0: np.ndarray
    T0: np.ndarray
    model: str
    nit: int
    nfev: int
    status: int
    message: str
    elapsed: float = 0.0
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    covariance_names: tuple = ()
    normal_blocks: tuple | None = None
    meat_blocks: tuple | None = None
    noise: object = None
    board_warp: WarpEstimate | None = None
    rolling_shutter_left: LineDelayEstimate | None = None
    rolling_shutter_right: LineDelayEstimate | None = None

    @property
    def rvec(self) -> np.ndarray:
        return rvec_from_rotation(self.R)

    def summary(self, views: bool = True, board_unit: tuple = (1.0, "board units")) -> str:
        """A readable table of the result; ``views=False`` leaves out the worst views by
        index (for a caller that names its frames); ``board_unit`` (scale, name) is the
        unit of the board warp (``(1000, "mm")`` for a board in metres)."""
        lines = [f"stereo ({self.model}): {len(self.rvecs)} views, rms {self.rms:.4f} px "
                 f"(left {self.rms_left:.4f}, right {self.rms_right:.4f}), {self.nit} "
                 f"iterations — {self.message}",
                 f"{'param':>6} {'left':>14} {'±1σ':>10} {'right':>14} {'±1σ':>10}"
                 "   (f, c, skew in px)"]
        for k, name in model_parameters(self.model, self.left.lens):
            if k >= 5 and splined.is_splined(self.left.lens):  # hundreds of control points
                for side, cam in (("left", self.left), ("right", self.right)):
                    lines.append(f"{side} {cam.lens}: field up to {cam.spline_field_px:.2f}"
                                 f" px over {len(cam.dist)} control points")
                if self.mono_left.spline_weight is not None:  # the left's, used by both
                    lines.append(self.mono_left.spline_weight.line())
                break
            fmt = ".4f" if k < 5 else ".7f"
            lines.append(f"{name:>6} {self.left.params[k]:>14{fmt}} "
                         f"{self.std.get('left.' + name, 0):>10.2g} "
                         f"{self.right.params[k]:>14{fmt}} "
                         f"{self.std.get('right.' + name, 0):>10.2g}")
        rv = np.rad2deg(self.rvec)
        srv = np.rad2deg(self.std["rvec"])
        lines.append("R (rotation vector, deg): " + "  ".join(
            f"{a:+.4f}±{s:.2g}" for a, s in zip(rv, srv, strict=True)))
        lines.append("T (m): " + "  ".join(
            f"{a:+.6f}±{s:.2g}" for a, s in zip(self.T, self.std["T"], strict=True))
            + f"   baseline {self.baseline:.6f} m")
        e = self.epipolar
        lines.append(f"epipolar distance: mean {e['mean']:.4f} px, rms {e['rms']:.4f}, "
                     f"max {e['max']:.4f}")
        if self.board_warp is not None:
            lines.append(self.board_warp.line(*board_unit))
        for side in ("left", "right"):
            est = getattr(self, f"rolling_shutter_{side}")
            if est is not None:
                lines.append(f"{side} " + est.line())
        if not views:
            return "\n".join(lines)
        worst = np.argsort(self.per_view_rms.max(axis=1))[::-1][:3]
        lines.append("worst views (rms left/right px): " + ", ".join(
            f"{int(v)}: {self.per_view_rms[v, 0]:.3f}/{self.per_view_rms[v, 1]:.3f}"
            for v in worst))
        return "\n".join(lines)


def essential_fundamental(left: CameraModel, right: CameraModel, R, T):
    """``E = [T]_x R`` and ``F = K_r⁻ᵀ E K_l⁻¹``, each (3, 3)."""
    E = skew_matrix(np.asarray(T, float)) @ np.asarray(R, float)
    F = np.linalg.inv(right.K).T @ E @ np.linalg.inv(left.K)
    return E, F


def epipolar_distances(left: CameraModel, right: CameraModel, R, T, uv_l, uv_r) -> np.ndarray:
    """Distance (px) of each undistorted right point to the epipolar line of its left partner.

    Parameters
    ----------
    uv_l, uv_r : arrays, shape (N, 2)

    Returns
    -------
    d : array, shape (N,)
    """
    _, F = essential_fundamental(left, right, R, T)
    pl = np.column_stack([left.undistort(uv_l), np.ones(len(uv_l))])
    pr = np.column_stack([right.undistort(uv_r), np.ones(len(uv_r))])
    lines_r = pl @ F.T
    return np.abs((pr * lines_r).sum(axis=1)) / np.linalg.norm(lines_r[:, :2], axis=1)


def _check_boards_in_front(rvecs, tvecs, R, T, obs: Observations) -> None:
    """Every view's board must lie in front of both cameras after the refinement."""
    R_lb = rotation_from_rvec(rvecs)
    X_l = np.einsum("vij,vnj->vni", R_lb, obs.X) + tvecs[:, None, :]
    X_r = X_l @ R.T + T
    for name, X in (("left", X_l), ("right", X_r)):
        bad = np.nonzero(((X[..., 2] <= 0) & obs.mask).any(axis=1))[0]
        if len(bad):
            raise ConvergenceError(
                f"the stereo refinement put the board of view {int(bad[0])} behind the "
                f"{name} camera; check that view's correspondences", view=int(bad[0]))


def calibrate_stereo(object_points, left_points, right_points, image_size,
                     model: str = "mao2004", right_image_size=None, loss: str = "linear",
                     f_scale: float = 1.0, lens: str = "k1k2p1p2",
                     flat_board: bool = False, image_velocities=None
                     ) -> StereoCalibrationResult:
    """Calibrate a stereo rig from views of a planar target seen by both cameras.

    Parameters
    ----------
    object_points : list of arrays, shape (N_i, 3)
        Board points of each view (z = 0), the same for both cameras.
    left_points, right_points : lists of arrays, shape (N_i, 2)
        The corresponding pixels in each image.
    image_size : (width, height)
        Of the left camera (and the right one unless ``right_image_size`` is given).
    model : {"mao2004", "zhang2000"}
    loss, f_scale
        Robust loss of the single-camera stage (outlier corners rejected there are dropped
        from the joint refinement in both images).
    lens : {"k1k2p1p2", "k1k2p1p2k3", "rational", "fisheye"}
        The distortion model of both cameras (:data:`calibration.camera.LENSES`).
    flat_board : bool
        Hold the board flat; by default its warp (:mod:`calibration.board_warp`) is
        estimated with everything else, one warp for the views of both cameras.
    image_velocities : (list, list), optional
        The left and the right corners' image velocities (px/s, one (N_i, 2) array per
        view, as :func:`calibration.calibrate_camera` takes them): each camera's rolling
        shutter line delay is then estimated with the rest (``rolling_shutter_left`` and
        ``_right``; ``left.line_delay_us``, ``right.line_delay_us`` of
        ``covariance_names``).

    Returns
    -------
    StereoCalibrationResult
    """
    t0 = time.perf_counter()
    right_image_size = right_image_size or image_size
    if not valid_lens(lens):
        raise InvalidInputError(f"lens must be one of {LENSES} or splined[-NxM], got {lens!r}")
    if not (len(object_points) == len(left_points) == len(right_points)):
        raise InvalidInputError(
            f"{len(object_points)} views of object points, {len(left_points)} left and "
            f"{len(right_points)} right; pass one array of each per view")
    if len(object_points) < 3:
        raise TooFewViewsError(
            f"stereo calibration needs at least 3 views seen by both cameras, got "
            f"{len(object_points)}; record more board positions")
    objs, lefts, size_l = validated_views(object_points, left_points, image_size, model, 3)
    _, rights, size_r = validated_views(object_points, right_points, right_image_size, model, 3)
    vel_l, vel_r = (None, None) if image_velocities is None else image_velocities
    # each camera's own covariance is not this result's (the joint one is): σ² (JᵀJ)⁻¹ there
    mono = dict(model=model, loss=loss, f_scale=f_scale, flat_board=flat_board, noise_model=False)
    mono_l = calibrate_camera(objs, lefts, size_l, lens=lens, image_velocities=vel_l, **mono)
    if splined.is_splined(lens):  # one grid for both cameras: the left's
        lens = mono_l.camera.lens
    mono_r = calibrate_camera(objs, rights, size_r, lens=lens, image_velocities=vel_r, **mono)
    R0, T0 = _initial_extrinsics(mono_l, mono_r)
    obs = Observations.from_lists(objs, lefts)
    uv_r = Observations.from_lists(objs, rights).uv
    for rej in mono_l.rejected + mono_r.rejected:
        obs.mask[rej.view, rej.index] = False
    free_l = free_parameters(model, lens)
    free_r = free_parameters(model, lens)
    warp = None if flat_board else BoardWarp.of(obs.X, obs.mask)
    rolling, delays0 = _rolling_shutters(obs.uv, uv_r, image_velocities, mono_l, mono_r)
    problem = StereoProblem(obs, uv_r, mono_l.camera.params, mono_r.camera.params, free_l,
                            free_r, lens, warp=warp, rolling=rolling)
    x0 = problem.pack(mono_l.camera.params, mono_r.camera.params, rvec_from_rotation(R0), T0,
                      mono_l.rvecs, mono_l.tvecs,
                      warp_start(mono_l.board_warp, mono_r.board_warp), delays0)
    x, nit, nfev, njev, status, message = solve_schur(problem, x0)
    if not np.all(np.isfinite(x)):
        raise ConvergenceError("the stereo refinement diverged to non-finite parameters")
    if status == 0:
        raise ConvergenceError(
            f"the stereo refinement did not converge in {nit} iterations; check that the "
            "left and right corners of every view correspond (same board, same order)")
    pl, pr, r_rl, t_rl, rv, tv = problem.unpack(x)
    _check_boards_in_front(rv, tv, rotation_from_rvec(r_rl), t_rl, obs)
    left = CameraModel.from_params(pl, image_size=size_l, lens=lens)
    right = CameraModel.from_params(pr, image_size=size_r, lens=lens)
    R = rotation_from_rvec(r_rl)
    res_l, res_r = problem.residual_grids(x)
    mk = obs.mask
    d_l = np.linalg.norm(res_l, axis=-1)
    d_r = np.linalg.norm(res_r, axis=-1)
    n = int(mk.sum())
    rms_l = float(np.sqrt((d_l[mk] ** 2).mean()))
    rms_r = float(np.sqrt((d_r[mk] ** 2).mean()))
    per_view = np.stack([
        np.sqrt(np.where(mk, d_l**2, 0).sum(axis=1) / np.maximum(mk.sum(axis=1), 1)),
        np.sqrt(np.where(mk, d_r**2, 0).sum(axis=1) / np.maximum(mk.sum(axis=1), 1))], axis=1)
    sigma, cov, std_pose, std, names, honest = _uncertainty(problem, x, n, lens, free_l,
                                                            free_r)
    E, F = essential_fundamental(left, right, R, t_rl)
    uv_l_all = np.concatenate([u for u in lefts])
    uv_r_all = np.concatenate([u for u in rights])
    valid = np.concatenate([mk[i, : len(u)] for i, u in enumerate(lefts)])
    ep = epipolar_distances(left, right, R, t_rl, uv_l_all[valid], uv_r_all[valid])
    return StereoCalibrationResult(
        left=left, right=right, R=R, T=t_rl.copy(), E=E, F=F, rvecs=rv.copy(),
        tvecs=tv.copy(), rms=float(np.sqrt((rms_l**2 + rms_r**2) / 2)), rms_left=rms_l,
        rms_right=rms_r, per_view_rms=per_view,
        residuals_left=[res_l[i, : len(u)].copy() for i, u in enumerate(lefts)],
        residuals_right=[res_r[i, : len(u)].copy() for i, u in enumerate(rights)],
        epipolar={"mean": float(ep.mean()), "rms": float(np.sqrt((ep**2).mean())),
                  "max": float(ep.max())},
        baseline=float(np.linalg.norm(t_rl)), std=std, std_rvecs=std_pose[:, :3],
        std_tvecs=std_pose[:, 3:], sigma=sigma, mono_left=mono_l, mono_right=mono_r, R0=R0,
        T0=T0, model=model, nit=nit, nfev=nfev, status=status, message=message,
        elapsed=time.perf_counter() - t0, covariance=cov, covariance_names=tuple(names),
        normal_blocks=problem.final_blocks, meat_blocks=honest.meat, noise=honest.noise,
        board_warp=warp_estimate(warp, problem.warp_of(x), cov, problem.ml + problem.mr),
        **_line_delays(problem, x, cov, (size_l[1], size_r[1])))


def _rolling_shutters(uv_l, uv_r, velocities, mono_l, mono_r):
    """Both cameras' :class:`RollingShutter` and the line delays their own calibrations
    found (the joint solve's start), or ``(None, None)`` without ``velocities``."""
    if velocities is None:
        return None, None
    monos = (mono_l, mono_r)
    return (tuple(RollingShutter.of(uv, v, m.camera.image_size[1])
                  for uv, v, m in zip((uv_l, uv_r), velocities, monos, strict=True)),
            [m.rolling_shutter.line_delay for m in monos])


def _line_delays(problem: StereoProblem, x: np.ndarray, cov: np.ndarray, heights) -> dict:
    """``rolling_shutter_left`` / ``_right`` of a :class:`StereoCalibrationResult` (none
    without rolling shutters)."""
    if problem.rolling is None:
        return {}
    k = problem.ml + problem.mr + problem.nw
    d = problem.line_delays_of(x)
    return {f"rolling_shutter_{side}": line_delay_estimate(
        problem.rolling[i], d[i], cov, k + i, heights[i], problem.obs.mask)
        for i, side in enumerate(("left", "right"))}


def _initial_extrinsics(mono_l, mono_r) -> tuple[np.ndarray, np.ndarray]:
    """Robust start ``(R, T)`` of ``T_right_left`` from the per-view poses of the two
    single-camera calibrations: the geodesic L1 average of ``R_r,i R_l,iᵀ`` and the median
    of the matching translations."""
    R_l = rotation_from_rvec(mono_l.rvecs)
    R_r = rotation_from_rvec(mono_r.rvecs)
    R_i = R_r @ R_l.transpose(0, 2, 1)
    t_i = mono_r.tvecs - np.einsum("vij,vj->vi", R_i, mono_l.tvecs)
    return average_rotation(R_i), np.median(t_i, axis=0)


def _uncertainty(problem: StereoProblem, x: np.ndarray, n: int, lens: str, free_l, free_r):
    """``(σ, covariance, pose 1σ (V, 6), 1σ by name, covariance names)`` at the optimum.

    σ² = 2·cost / (4n − (m + 6V)) over the ``n`` corners seen in both images; the covariance
    of the free intrinsics of both cameras, the board warp (when estimated), then rvec and T
    of ``T_right_left``, under the residuals' own noise (:mod:`calibration.noise_model`;
    ``σ²(JᵀJ)⁻¹`` for independent noise of one level); its noise model and blocks are
    ``honest``.
    """
    n_params = problem.m + 6 * problem.V
    if splined.is_splined(problem.lens):  # regularised coefficients are not all free
        A, B, C = problem.final_blocks
        n_params = splined.effective_parameters(n_params, arrowhead_covariance(A, B, C, 1.0)[0],
                                                problem.prior(x)[1])
    dof = max(4 * n - n_params, 1)
    sigma = float(np.sqrt((2 * (problem.cost(x) - problem.prior(x)[0])) / dof))
    honest = bundle_covariance(problem, x, problem.final_blocks)
    cov, std_pose = honest.cov, honest.std_pose
    sd = np.sqrt(np.maximum(np.diag(cov), 0))
    lens_names = intrinsic_names(lens)
    names = ([f"left.{k}" for k, f in zip(lens_names, free_l, strict=True) if f]
             + [f"right.{k}" for k, f in zip(lens_names, free_r, strict=True) if f]
             + list(WARP_NAMES[: problem.nw])
             + [f"{side}.{LINE_DELAY_NAME}" for side in ("left", "right")][: problem.nrs]
             + ["rvec.x", "rvec.y", "rvec.z", "T.x", "T.y", "T.z"])
    std = {f"{side}.{k}": 0.0 for side in ("left", "right") for k in lens_names}
    std.update({k: float(v) for k, v in zip(names[:-6], sd[:-6], strict=True)})
    std["rvec"] = sd[-6:-3].copy()
    std["T"] = sd[-3:].copy()
    return sigma, cov, std_pose, std, names, honest
