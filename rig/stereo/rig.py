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

from dataclasses import dataclass, field

import cv2
import numpy as np

from calibration.camera import CameraModel, distort
from calibration.errors import InvalidInputError
from calibration.poses import check_rotation, invert_transform, skew_matrix, transform_from_rt

#: Triangulation stops refining a point when its step is below this (relative) size.
_XTOL = 1e-10
#: ... or when its squared reprojection error decreases by less than this fraction.
_FTOL = 1e-14
#: Normalized coordinates are clipped to this magnitude so that nothing overflows.
_XY_LIMIT = 1e6
#: Newton steps of the undistortion giving the triangulation's starting point.
_START_UNDISTORT_ITERATIONS = 3
#: Points triangulated together: the rows of a block stay in the cache.
_BLOCK = 8192
#: Step halvings tried where a Gauss–Newton step would increase the error.
_HALVINGS = 0.5 ** np.arange(1, 9)
#: Scratch rows of one camera's projection and of one evaluation of both.
_PROJECT_SCRATCH = 12
_EVALUATE_SCRATCH = 9 + _PROJECT_SCRATCH
_UNDISTORT_SCRATCH = 14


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
        X_left = _points("X_left", X_left, 3)
        return self.left.project(X_left), self.right.project(X_left @ self.R.T + self.T)

    # -- triangulation ---------------------------------------------------------------
    #
    # The hot path works on (K, m) arrays of m points, one contiguous row per quantity, in
    # blocks of _BLOCK points so that the rows stay in the cache.  Every 2×2 and 3×3
    # product is written out entry by entry.

    def _midpoint(self, xl: np.ndarray, yl: np.ndarray, xr: np.ndarray, yr: np.ndarray,
                  out: np.ndarray) -> None:
        """Midpoint of the common perpendicular of the two rays, left frame, into out (3, m).

        ``xl, yl`` and ``xr, yr`` are the ideal normalized coordinates of each camera: the
        rays are ``d1 = (xl, yl, 1)`` from the left centre and ``d2 = Rᵀ (xr, yr, 1)`` from
        the right centre ``c2 = −Rᵀ T``.
        """
        Rt = self.R.T
        c2 = -Rt @ self.T
        dr = np.empty((3, xl.shape[0]))
        dr[0] = xr
        dr[1] = yr
        dr[2] = 1.0
        d2 = Rt @ dr
        d20, d21, d22 = d2
        a = xl * xl
        a += yl * yl
        a += 1.0
        b = xl * d20
        b += yl * d21
        b += d22
        c = d20 * d20
        c += d21 * d21
        c += d22 * d22
        d = c2[0] * xl
        d += c2[1] * yl
        d += c2[2]
        e = c2[0] * d20
        e += c2[1] * d21
        e += c2[2] * d22
        ac = a * c
        den = ac - b * b
        np.maximum(den, 1e-15 * ac, out=den)  # parallel rays: a far point, refined below
        half = 0.5 / den
        s = d * c
        s -= b * e
        s *= half
        t = b * d
        t -= a * e
        t *= half
        # X = ½ (s d1 + c2 + t d2), the ½ being in s and t.
        np.multiply(s, xl, out=out[0])
        np.multiply(s, yl, out=out[1])
        np.copyto(out[2], s)
        for k in range(3):
            out[k] += t * d2[k]
            out[k] += 0.5 * c2[k]

    def _evaluate(self, X: np.ndarray, obs: np.ndarray, out: np.ndarray,
                  J: np.ndarray, work: np.ndarray) -> None:
        """Residuals and normal equations of both projections at left-frame points X (3, m).

        ``obs`` (4, m) holds the observed pixels minus the principal points (left u, v,
        right u, v).  Writes into ``out`` (14, m): the residuals (4: left u, v, right u, v,
        pixels), ``JᵀJ`` (6: xx, xy, xz, yy, yz, zz), the cost ``rᵀr`` and ``Jᵀr`` (3);
        ``J`` (4, 3, m) and ``work`` (_EVALUATE_SCRATCH, ≥ m) are scratch, ``J`` receiving
        the Jacobian ``∂r/∂X_left``.  With ``J`` None only the residuals and the cost are
        written.
        """
        m = X.shape[1]
        if work.shape[1] < m:
            work = np.empty((_EVALUATE_SCRATCH, m))
        w = work[:, :m]
        r = out[0:4]
        t = w[9:]
        _project_jacobian(_camera_constants(self.left), X[0], X[1], X[2], obs[0], obs[1],
                          r[0], r[1], None if J is None else J[0:2], t)
        X_right = w[0:3]
        np.matmul(self.R, X, out=X_right)
        X_right += self.T[:, None]
        J_right = None if J is None else w[3:9].reshape(2, 3, m)
        _project_jacobian(_camera_constants(self.right), X_right[0], X_right[1], X_right[2],
                          obs[2], obs[3], r[2], r[3], J_right, t)
        if J is None:
            np.einsum("km,km->m", r, r, out=out[10])
            return
        # ∂X_right/∂X_left = R: each Jacobian row j becomes j R, i.e. Rᵀ jᵀ for the (3, m) rows.
        for k in range(2):
            np.matmul(self.R.T, J_right[k], out=J[2 + k])
        for q, (i, j) in enumerate(_SYM3):
            np.einsum("km,km->m", J[:, i], J[:, j], out=out[4 + q])
        np.einsum("km,km->m", r, r, out=out[10])
        for i in range(3):
            np.einsum("km,km->m", J[:, i], r, out=out[11 + i])

    def _triangulate_block(self, uv_l: np.ndarray, uv_r: np.ndarray, max_iterations: int
                           ) -> tuple[np.ndarray, np.ndarray, int]:
        """Gauss–Newton of one block of m points (see :meth:`triangulate`).

        Returns the state at the optimum, shape (13, m): ``X_left`` (3), the residuals (4)
        and ``JᵀJ`` (6) there; which points stopped with a well-conditioned step (the others
        hit ``max_iterations`` or a singular ``JᵀJ``); the iterations run.

        The points still iterating are kept together (the others are moved to the result
        as they stop), so that each iteration evaluates only those.
        """
        m = uv_l.shape[0]
        cl, cr = _camera_constants(self.left), _camera_constants(self.right)
        obs = np.empty((4, m))
        np.subtract(uv_l[:, 0], cl[3], out=obs[0])
        np.subtract(uv_l[:, 1], cl[4], out=obs[1])
        np.subtract(uv_r[:, 0], cr[3], out=obs[2])
        np.subtract(uv_r[:, 1], cr[4], out=obs[3])
        # A few Newton steps of the undistortion suffice for the start: the refinement
        # works on the observed pixels through the distortion.
        work = np.empty((_EVALUATE_SCRATCH, m))
        xy = np.empty((4, m))
        for k, c in enumerate((cl, cr)):
            _undistort_start(c, obs[2 * k], obs[2 * k + 1], _START_UNDISTORT_ITERATIONS,
                             xy[2 * k], xy[2 * k + 1], work[:_UNDISTORT_SCRATCH])
        # State rows: X (0–2), residuals (3–6), JᵀJ (7–12), cost (13), Jᵀr (14–16).
        S = np.empty((17, m))
        self._midpoint(*xy, S[0:3])
        J = np.empty((4, 3, m))
        self._evaluate(S[0:3], obs, S[3:17], J, work)
        final = np.empty((13, m))  # the state of the finished points
        ok = np.ones(m, dtype=bool)
        idx = np.arange(m)  # block indices of the points of S
        carry = None  # points of S that stopped at the previous iteration's evaluation
        j_stale = None
        iterations = 0
        while True:
            if carry is not None and carry.all():
                break
            if iterations >= max_iterations:  # those still iterating have not converged
                ok[idx if carry is None else idx[~carry]] = False
                break
            iterations += 1
            n_act = S.shape[1]
            a, b, c, d, e, f = S[7:13]
            A00, A01, A02, A11, A12, A22, det = _adjugate_sym3(
                a, b, c, d, e, f, work[:7, :n_act], work[7, :n_act])
            good = _well_conditioned(a, d, f, det)
            good &= np.isfinite(S[13])
            # Newton step δ = −(JᵀJ)⁻¹ Jᵀr by the adjugate; none where JᵀJ is singular.
            g0, g1, g2 = S[14:17]
            neg_inv_det = -1.0 / det
            D = np.empty((3, n_act))
            for k, (u0, u1, u2) in enumerate(((A00, A01, A02), (A01, A11, A12),
                                              (A02, A12, A22))):
                dk = D[k]
                np.multiply(u0, g0, out=dk)
                dk += u1 * g1
                dk += u2 * g2
                dk *= neg_inv_det
            size = np.einsum("km,km->m", D, D)
            np.sqrt(size, out=size)
            x_tol = np.einsum("km,km->m", S[0:3], S[0:3])
            np.sqrt(x_tol, out=x_tol)
            x_tol += _XTOL
            x_tol *= _XTOL
            # Finished without evaluating the step: a singular JᵀJ, or stopped at the previous
            # evaluation.  Finished after this (tiny) step: a step below the tolerance.
            small = size <= x_tol
            stop = carry if carry is not None else np.zeros(n_act, dtype=bool)
            if not good.all():
                ok[idx[~good & ~stop]] = False
                stop = stop | ~good
            small &= ~stop
            if j_stale is not None:
                small &= ~j_stale
            if small.any() or stop.any():
                sm = np.flatnonzero(small)
                if sm.size:
                    # The tiny step is taken with the residuals updated to first order,
                    # r + J δ (exact to O(|δ|²), δ being below the tolerance), instead of
                    # projecting again; JᵀJ stays that of the point before the step.
                    U = np.empty((7, n_act))  # X + δ, r + J δ (all points: cheaper than
                    np.add(S[0:3], D, out=U[0:3])  # gathering the rows first)
                    for k in range(4):
                        np.einsum("im,im->m", J[k], D, out=U[3 + k])
                        U[3 + k] += S[3 + k]
                    at = idx[sm]
                    _scatter(final[0:7], at, U, sm)
                    _scatter(final[7:13], at, S[7:13], sm)
                fin = np.flatnonzero(stop)
                if fin.size:
                    _scatter(final, idx[fin], S, fin)
                left = np.flatnonzero(~(small | stop))
                if not left.size:
                    return final, ok, iterations
                idx = idx[left]
                S = np.take(S, left, axis=1)
                obs = np.take(obs, left, axis=1)
                D = np.take(D, left, axis=1)
                j_stale = None
                size = size[left]
                x_tol = x_tol[left]
                n_act = left.size
                J = np.empty((4, 3, n_act))
            T, worse, w, step_w = self._try_step(S, D, obs, J, work)
            # Done: no decrease of the error left, a halved step below the tolerance, or no
            # step that does not increase the error (at the optimum to rounding: the point
            # stays).
            c0, c_try = S[13], T[13]
            carry = c0 - c_try <= _FTOL * c0
            j_stale = None  # where J is not the Jacobian at the new state (halved steps)
            if w is not None:
                j_stale = np.zeros(n_act, dtype=bool)
                j_stale[w] = True
                carry[w] |= step_w * size[w] <= x_tol[w]
                kept = np.flatnonzero(worse)
                T[:, kept] = S[:, kept]
                carry |= worse
            S = T
        _scatter(final, idx, S, None)
        return final, ok, iterations

    def _try_step(self, S: np.ndarray, D: np.ndarray, obs: np.ndarray, J: np.ndarray | None,
                  work: np.ndarray):
        """The state (17, m) at ``X + D`` of the states S (17, m), halving the step where the
        error would grow (the 8 halvings 1/2 … 1/256 of each such point in one evaluation,
        the first that does not increase the error being taken).

        With ``J`` None only the residuals and the cost are evaluated, the other rows being
        copied from S.  Returns the new state, which points increase the error at every
        halving (their rows are the last halving's), the indices of the halved points (None
        if none) and their step factors.
        """
        T = np.empty((17, S.shape[1])) if J is not None else S.copy()
        np.add(S[0:3], D, out=T[0:3])
        self._evaluate(T[0:3], obs, T[3:17], J, work)
        c0 = S[13]
        worse = ~(T[13] <= c0 * (1.0 + 1e-10) + 1e-30)
        if not worse.any():
            return T, worse, None, None
        w = np.flatnonzero(worse)
        nw = w.size
        h = _HALVINGS.size
        Tw = np.empty((17, h, nw))
        if J is None:
            Tw[:] = S[:, None, w]
        np.multiply(_HALVINGS[:, None], D[:, None, w], out=Tw[0:3])
        Tw[0:3] += S[0:3, None, w]
        self._evaluate(Tw[0:3].reshape(3, -1), np.tile(obs[:, w], (1, h)),
                       Tw[3:17].reshape(14, -1),
                       None if J is None else np.empty((4, 3, h * nw)), work)
        better = Tw[13] <= c0[w]  # (halvings, nw)
        found = better.any(axis=0)
        first = np.where(found, np.argmax(better, axis=0), h - 1)
        T[:, w] = Tw[:, first, np.arange(nw)]
        worse[w] = ~found
        return T, worse, w, _HALVINGS[first]

    def triangulate(self, uv_left, uv_right, pixel_sigma: float = 0.3,
                    max_iterations: int = 20) -> Triangulation:
        """Optimal (minimum reprojection error) triangulation of correspondences.

        The pixels are undistorted, the midpoint of the two rays gives a first estimate,
        then Gauss–Newton on the 3 coordinates of each point minimizes the squared
        reprojection error in both images (analytic Jacobians through the distortion,
        3×3 normal equations solved in closed form, step halving where the error would
        grow).  A point stops when the error no longer decreases (by a fraction 1e-14) or
        its step is below 1e-10 of its norm; that last step is taken with the residuals
        updated to first order (exact to O(|δ|²)) rather than projected again.  The
        covariance of each point is ``pixel_sigma² (JᵀJ)⁻¹`` of the 4×3 Jacobian at the
        optimum (before that last step: a relative difference ≤ 1e-10).

        The points are processed in blocks of a few thousand, row-wise (one contiguous row
        per coordinate), so that the arrays stay in the cache.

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
        max_iterations = int(max_iterations)
        n = uv_l.shape[0]
        X = np.empty((n, 3))
        error_left = np.empty(n)
        error_right = np.empty(n)
        cov = np.empty((n, 3, 3))
        converged = np.empty(n, dtype=bool)
        iterations = 0
        var = pixel_sigma**2
        size = -(-n // max(1, -(-n // _BLOCK)))  # blocks of equal size, at most _BLOCK
        # Degenerate points (singular JᵀJ, z = 0, overflow) are flagged, not warned about.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for lo in range(0, n, max(size, 1)):
                hi = min(lo + size, n)
                F, ok, its = self._triangulate_block(uv_l[lo:hi], uv_r[lo:hi], max_iterations)
                iterations = max(iterations, its)
                X[lo:hi] = F[0:3].T
                for err, (ru, rv) in ((error_left, F[3:5]), (error_right, F[5:7])):
                    e2 = ru * ru
                    e2 += rv * rv
                    np.sqrt(e2, out=err[lo:hi])
                # Covariance at the optimum (the state is evaluated there): σ² (JᵀJ)⁻¹.
                a, b, c, d, e, f = F[7:13]
                A00, A01, A02, A11, A12, A22, det = _adjugate_sym3(
                    a, b, c, d, e, f, np.empty((7, hi - lo)), np.empty(hi - lo))
                invertible = _well_conditioned(a, d, f, det)
                scale = var / det
                C = cov[lo:hi]
                for (i, j), A in zip(_SYM3, (A00, A01, A02, A11, A12, A22), strict=True):
                    np.multiply(A, scale, out=C[:, i, j])
                    if i != j:
                        C[:, j, i] = C[:, i, j]
                if not invertible.all():
                    C[~invertible] = np.nan
                np.logical_and(ok, invertible, out=converged[lo:hi])
        z_right = X @ self.R[2] + self.T[2]
        return Triangulation(
            X_left=X,
            error_left=error_left,
            error_right=error_right,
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


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------


#: Upper-triangle entries (i, j) of a symmetric 3×3 matrix, in the order of its 6 rows.
_SYM3 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _camera_constants(cam: CameraModel) -> tuple[float, ...]:
    """``(fx, fy, skew, cx, cy, k1, k2, p1, p2)`` of a camera, as Python floats."""
    k1, k2, p1, p2 = (float(v) for v in cam.dist)
    return cam.fx, cam.fy, cam.skew, cam.cx, cam.cy, k1, k2, p1, p2


def _distortion_terms(x, y, k1, k2, p1, p2, x2, y2, xy, r2, radial, ra, tmp) -> None:
    """In place, on rows: ``x², y², xy, r²``, ``radial = 1 + k1 r² + k2 r⁴`` and
    ``ra = radial + 2 p1 y + 2 p2 x``, so that :func:`calibration.camera.distort` reads
    ``x_d = x ra + p2 r²``, ``y_d = y ra + p1 r²``.  ``tmp`` is scratch."""
    np.multiply(x, x, out=x2)
    np.multiply(y, y, out=y2)
    np.multiply(x, y, out=xy)
    np.add(x2, y2, out=r2)
    np.multiply(r2, k2, out=radial)
    radial += k1
    radial *= r2
    radial += 1.0
    np.multiply(y, 2.0 * p1, out=ra)
    np.multiply(x, 2.0 * p2, out=tmp)
    ra += tmp
    ra += radial


def _distortion_derivatives(x, y, k1, k2, p1, p2, x2, y2, xy, r2, ra, dr, d00, d11, d01,
                            tmp) -> None:
    """In place: ``∂xy_d/∂xy = [[d00, d01], [d01, d11]]`` from the terms of
    :func:`_distortion_terms` (``dr`` gets ``∂radial/∂x / x``).  Each of ``dr, d00, d11,
    d01`` may reuse a buffer of a term no longer needed, as long as ``dr`` is not ``r2`` and
    the outputs are not ``x2, y2, xy, ra`` before they are read."""
    np.multiply(r2, 4.0 * k2, out=dr)
    dr += 2.0 * k1
    np.multiply(x2, dr, out=d00)
    d00 += ra
    np.multiply(x, 4.0 * p2, out=tmp)
    d00 += tmp
    np.multiply(y2, dr, out=d11)
    d11 += ra
    np.multiply(y, 4.0 * p1, out=tmp)
    d11 += tmp
    np.multiply(xy, dr, out=d01)
    np.multiply(x, 2.0 * p1, out=tmp)
    d01 += tmp
    np.multiply(y, 2.0 * p2, out=tmp)
    d01 += tmp


def _undistort_start(c: tuple[float, ...], du: np.ndarray, dv: np.ndarray, iterations: int,
                     x: np.ndarray, y: np.ndarray, t: np.ndarray) -> None:
    """Ideal normalized coordinates, into ``x, y``, of pixels minus the principal point.

    Newton's method on :func:`calibration.camera.distort`, as
    :func:`calibration.camera.undistort_normalized_points` (same damping), for a fixed
    number of iterations, with the formulas written out on the rows; ``t``
    (_UNDISTORT_SCRATCH, m) is scratch.
    """
    fx, fy, sk, _, _, k1, k2, p1, p2 = c
    xd, yd, x2, y2, xy, r2, radial, ra, ex, ey, tmp, d00, d11, d01 = t
    np.divide(dv, fy, out=yd)
    if sk:
        np.multiply(yd, sk, out=xd)
        np.subtract(du, xd, out=xd)
    else:
        np.copyto(xd, du)
    xd /= fx
    np.copyto(x, xd)
    np.copyto(y, yd)
    if not (k1 or k2 or p1 or p2):
        return
    for _ in range(iterations):
        _distortion_terms(x, y, k1, k2, p1, p2, x2, y2, xy, r2, radial, ra, tmp)
        np.multiply(x, ra, out=ex)
        np.multiply(r2, p2, out=tmp)
        ex += tmp
        ex -= xd
        np.multiply(y, ra, out=ey)
        np.multiply(r2, p1, out=tmp)
        ey += tmp
        ey -= yd
        _distortion_derivatives(x, y, k1, k2, p1, p2, x2, y2, xy, r2, ra, radial, d00, d11,
                                d01, tmp)
        det = r2
        np.multiply(d00, d11, out=det)
        np.multiply(d01, d01, out=tmp)
        det -= tmp
        np.abs(det, out=tmp)
        if not tmp.min() >= 1e-12:
            det[tmp < 1e-12] = 1e-12
        dx, dy = x2, y2
        np.multiply(d11, ex, out=dx)
        np.multiply(d01, ey, out=tmp)
        dx -= tmp
        dx /= det
        np.multiply(d00, ey, out=dy)
        np.multiply(d01, ex, out=tmp)
        dy -= tmp
        dy /= det
        # Damp steps that would leave the region where the polynomial is monotonic.
        n2 = xy
        np.multiply(dx, dx, out=n2)
        np.multiply(dy, dy, out=tmp)
        n2 += tmp
        if (n2 > 0.25).any():
            scale = np.minimum(1.0, 0.5 / np.maximum(np.sqrt(n2), 1e-300))
            dx *= scale
            dy *= scale
        x -= dx
        y -= dy


def _project_jacobian(c: tuple[float, ...], X0: np.ndarray, X1: np.ndarray, X2: np.ndarray,
                      du: np.ndarray, dv: np.ndarray, ru: np.ndarray, rv: np.ndarray,
                      J: np.ndarray | None, t: np.ndarray) -> None:
    """Residuals of one camera and their Jacobian, in one pass over the rows.

    ``X0, X1, X2``: points in the camera frame; ``du, dv``: observed pixels minus the
    principal point.  Writes the residuals (projection − observation, pixels) into
    ``ru, rv`` and ``∂(u, v)/∂X_cam`` into ``J`` (2, 3, m; not computed if None); ``t``
    (_PROJECT_SCRATCH, m) is scratch: every temporary lives there, so that the few rows stay
    in the cache.
    """
    fx, fy, sk, _, _, k1, k2, p1, p2 = c
    iz, x, y, x2, y2, xy, r2, radial, ra, tmp, yd, tmp2 = t
    np.divide(1.0, X2, out=iz)
    if not (iz.max() <= 1e300 and iz.min() >= -1e300):  # z ≈ 0 (or NaN): as z = 1e-300
        np.divide(1.0, np.where(np.abs(X2) < 1e-300, 1e-300, X2), out=iz)
    np.multiply(X0, iz, out=x)
    np.multiply(X1, iz, out=y)
    np.clip(x, -_XY_LIMIT, _XY_LIMIT, out=x)
    np.clip(y, -_XY_LIMIT, _XY_LIMIT, out=y)
    _distortion_terms(x, y, k1, k2, p1, p2, x2, y2, xy, r2, radial, ra, tmp)
    xd = radial  # radial is not needed any more
    np.multiply(x, ra, out=xd)
    np.multiply(r2, p2, out=tmp)
    xd += tmp
    np.multiply(y, ra, out=yd)
    np.multiply(r2, p1, out=tmp)
    yd += tmp
    # Pixels: u = fx x_d + γ y_d + cx, v = fy y_d + cy.
    np.multiply(xd, fx, out=ru)
    if sk:
        np.multiply(yd, sk, out=tmp)
        ru += tmp
    ru -= du
    np.multiply(yd, fy, out=rv)
    rv -= dv
    if J is None:
        return
    # ∂xy_d/∂xy, in the buffers of x_d, y_d, x², y² (x² and y² are read before they are
    # overwritten: d11 after d00 has read x², d01 after d11 has read y²)
    d00, d11, d01 = yd, x2, y2
    _distortion_derivatives(x, y, k1, k2, p1, p2, x2, y2, xy, r2, ra, xd, d00, d11, d01, tmp)
    # ∂uv/∂X = [[fx, γ], [0, fy]] ∂xy_d/∂xy [[1/z, 0, −x/z], [0, 1/z, −y/z]].
    fiz = xy
    np.multiply(iz, fx, out=fiz)
    np.multiply(d00, fiz, out=J[0, 0])
    np.multiply(d01, fiz, out=J[0, 1])
    if sk:
        np.multiply(iz, sk, out=fiz)
        np.multiply(d01, fiz, out=tmp)
        J[0, 0] += tmp
        np.multiply(d11, fiz, out=tmp)
        J[0, 1] += tmp
    np.multiply(iz, fy, out=fiz)
    np.multiply(d01, fiz, out=J[1, 0])
    np.multiply(d11, fiz, out=J[1, 1])
    for row in (J[0], J[1]):
        np.multiply(row[0], x, out=row[2])
        np.multiply(row[1], y, out=tmp)
        row[2] += tmp
        np.negative(row[2], out=row[2])


def _scatter(dst: np.ndarray, at: np.ndarray, src: np.ndarray, of: np.ndarray | None) -> None:
    """``dst[:, at] = src[:len(dst), of]`` (all of ``src``'s columns if ``of`` is None), row
    by row, which numpy does much faster than the 2-D fancy assignment (``dst`` may be a
    view of rows)."""
    for k in range(dst.shape[0]):
        dst[k][at] = src[k] if of is None else src[k].take(of)


def _adjugate_sym3(a, b, c, d, e, f, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """Adjugate entries (00, 01, 02, 11, 12, 22) and determinant, into the rows of ``out``
    (7, m), of the symmetric 3×3 matrices ``[[a, b, c], [b, d, e], [c, e, f]]`` given
    entry-wise (rows of points); ``tmp`` (m,) is scratch."""
    A00, A01, A02, A11, A12, A22, det = out
    for A, (p, q), (s, u) in ((A00, (d, f), (e, e)), (A01, (c, e), (b, f)),
                              (A02, (b, e), (c, d)), (A11, (a, f), (c, c)),
                              (A12, (b, c), (a, e)), (A22, (a, d), (b, b))):
        np.multiply(p, q, out=A)
        np.multiply(s, u, out=tmp)
        A -= tmp
    np.multiply(a, A00, out=det)
    np.multiply(b, A01, out=tmp)
    det += tmp
    np.multiply(c, A02, out=tmp)
    det += tmp
    return out


def _well_conditioned(a, d, f, det) -> np.ndarray:
    """Which symmetric 3×3 matrices (diagonal a, d, f and determinant given entry-wise) are
    finite and safely invertible: ``tr > 0`` and ``det > 1e-30 tr³``."""
    tr = a + d
    tr += f
    ok = np.isfinite(det)
    ok &= tr > 0
    t3 = tr * tr
    t3 *= tr
    t3 *= 1e-30
    ok &= det > t3
    return ok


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
