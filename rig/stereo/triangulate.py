"""Optimal triangulation of stereo correspondences, with the covariance of each point.

Each point minimizes its squared reprojection error in both images by Gauss–Newton on its
three coordinates, through the distortion of :func:`calibration.lenses.distortion_into`.

Conventions
-----------
- Extrinsics as OpenCV's ``stereoCalibrate``: ``X_right = R @ X_left + T``, i.e. ``(R, T)``
  is ``T_right_left``.  Metres, radians, pixels.
- Triangulated points are returned in the LEFT camera frame (``X_left``).

The hot path works on (K, m) arrays of m points, one contiguous row per quantity, in blocks
of ``_BLOCK`` points so that the rows stay in the cache.  Every 2×2 and 3×3 product is
written out entry by entry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from calibration.camera import CameraModel
from calibration.errors import InvalidInputError
from calibration.lenses import (
    DISTORT_SCRATCH,
    UNDISTORT_SCRATCH,
    distortion_into,
    lens_limits,
    undistort_into,
    undistortable,
    undistortion_start_into,
)
from rig.stereo.checks import checked_correspondences

if TYPE_CHECKING:
    from rig.stereo.rig import StereoRig

#: Triangulation stops refining a point when its step is below this (relative) size.
_XTOL = 1e-10
#: ... or when its squared reprojection error decreases by less than this fraction.
_FTOL = 1e-14
#: Normalized coordinates are clipped to this magnitude so that nothing overflows.
XY_LIMIT = 1e6
#: The largest pixel noise σ (px) of a covariance: beyond any image, and σ² · (JᵀJ)⁻¹ stays
#: finite (σ = 1e200 gave infinite covariances).
MAX_PIXEL_SIGMA = 1e6
#: Newton steps of the undistortion giving the triangulation's starting point.
_START_UNDISTORT_ITERATIONS = 3
#: Points triangulated together: the rows of a block stay in the cache.
_BLOCK = 8192
#: Step halvings tried where a Gauss–Newton step would increase the error.
_HALVINGS = 0.5 ** np.arange(1, 9)
#: Scratch rows of one camera's projection and of one evaluation of both.
_PROJECT_SCRATCH = 3 + DISTORT_SCRATCH
_EVALUATE_SCRATCH = 9 + _PROJECT_SCRATCH
#: ... and of the undistortion of one camera's pixels (the distorted coordinates, then
#: Newton's scratch).
_START_SCRATCH = 2 + UNDISTORT_SCRATCH
#: Upper-triangle entries (i, j) of a symmetric 3×3 matrix, in the order of its 6 rows.
_SYM3 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


class _Geometry(NamedTuple):
    """What the kernel needs of a rig: each camera's constants, ``(R, T) = T_right_left``."""

    left: tuple
    right: tuple
    R: np.ndarray
    T: np.ndarray


@dataclass(frozen=True)
class Triangulation:
    """Points triangulated by :func:`triangulate`.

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
        The point lies in front of both cameras (z > 0 in each frame).  False where
        ``in_lens`` is.
    in_lens : array of bool, shape (N,)
        Both pixels lie inside their lens's valid region
        (:func:`calibration.lenses.undistortable`: not beyond the rational model's pole or
        fold, nor the fisheye's angle where θ_d stops increasing, or 90°) and so does the
        point's ray in each camera.  Where not, the pixels have no ray: ``X_left`` and
        ``cov_left`` are NaN, ``in_front`` and ``converged`` False.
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
    in_lens: np.ndarray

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




def triangulate(rig: StereoRig, uv_left, uv_right, pixel_sigma: float = 0.3,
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
    rig : rig.stereo.rig.StereoRig
        The cameras (``rig.left``, ``rig.right``) and ``(rig.R, rig.T) = T_right_left``.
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
    uv_l, uv_r = checked_correspondences(uv_left, uv_right)
    g = _Geometry(_camera_constants(rig.left), _camera_constants(rig.right), rig.R, rig.T)
    pixel_sigma = float(pixel_sigma)
    if not (np.isfinite(pixel_sigma) and 0 < pixel_sigma <= MAX_PIXEL_SIGMA):
        raise InvalidInputError(f"pixel_sigma must be above 0 and at most {MAX_PIXEL_SIGMA:g} "
                                f"pixels, got {pixel_sigma:.3g}")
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
            F, ok, its = _triangulate_block(g, uv_l[lo:hi], uv_r[lo:hi], max_iterations)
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
    X_right = X @ g.R.T + g.T
    in_lens = (_in_lens(g.left, uv_l, X) & _in_lens(g.right, uv_r, X_right))
    if not in_lens.all():  # no ray: no point, rather than one 1e11 m away "in front"
        X[~in_lens] = np.nan
        cov[~in_lens] = np.nan
        converged &= in_lens
    z_right = X @ g.R[2] + g.T[2]
    return Triangulation(
        X_left=X,
        error_left=error_left,
        error_right=error_right,
        cov_left=cov,
        in_front=(X[:, 2] > 0) & (z_right > 0),
        converged=converged,
        pixel_sigma=pixel_sigma,
        iterations=iterations,
        in_lens=in_lens,
    )


def _in_lens(c: tuple, uv: np.ndarray, X_cam: np.ndarray) -> np.ndarray:
    """Which observed pixels ``uv`` (N, 2) of camera ``c`` (:func:`_camera_constants`) lie
    in its lens's valid region, with the triangulated point ``X_cam`` (N, 3, this camera's
    frame) on a ray inside it (ideal radius below :func:`calibration.lenses.lens_limits`'s
    ``r_max``; a point behind the camera is ``in_front``'s to flag)."""
    fx, fy, sk, cx, cy, dist, lens = c
    yd = (uv[:, 1] - cy) / fy
    xd = (uv[:, 0] - cx - sk * yd) / fx
    ok = undistortable(xd, yd, dist, lens)
    r_max, _ = lens_limits(dist, lens)
    if np.isfinite(r_max):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            r = np.hypot(X_cam[:, 0], X_cam[:, 1]) / X_cam[:, 2]
        ok &= ~((X_cam[:, 2] > 0) & (r >= r_max))  # z ≤ 0: in_front's to flag
    return ok


def _triangulate_block(g: _Geometry, uv_l: np.ndarray, uv_r: np.ndarray,
                       max_iterations: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Gauss–Newton of one block of m points (see :meth:`triangulate`).

    Returns the state at the optimum, shape (13, m): ``X_left`` (3), the residuals (4)
    and ``JᵀJ`` (6) there; which points stopped with a well-conditioned step (the others
    hit ``max_iterations`` or a singular ``JᵀJ``); the iterations run.

    The points still iterating are kept together (the others are moved to the result
    as they stop), so that each iteration evaluates only those.  One loop over the
    iterations; it is long because its parts share a dozen row arrays that would otherwise
    travel between them.
    """
    m = uv_l.shape[0]
    cl, cr = g.left, g.right
    obs = np.empty((4, m))
    np.subtract(uv_l[:, 0], cl[3], out=obs[0])
    np.subtract(uv_l[:, 1], cl[4], out=obs[1])
    np.subtract(uv_r[:, 0], cr[3], out=obs[2])
    np.subtract(uv_r[:, 1], cr[4], out=obs[3])
    work = np.empty((max(_EVALUATE_SCRATCH, _START_SCRATCH), m))
    xy = np.empty((4, m))
    for k, c in enumerate((cl, cr)):
        _start_point(c, obs[2 * k], obs[2 * k + 1], xy[2 * k], xy[2 * k + 1],
                     work[:_START_SCRATCH])
    # State rows: X (0–2), residuals (3–6), JᵀJ (7–12), cost (13), Jᵀr (14–16).
    S = np.empty((17, m))
    _midpoint(g, *xy, S[0:3])
    J = np.empty((4, 3, m))
    _evaluate(g, S[0:3], obs, S[3:17], J, work)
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
        T, worse, w, step_w = _try_step(g, S, D, obs, J, work)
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



def _try_step(g: _Geometry, S: np.ndarray, D: np.ndarray, obs: np.ndarray,
              J: np.ndarray | None, work: np.ndarray):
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
    _evaluate(g, T[0:3], obs, T[3:17], J, work)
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
    _evaluate(g, Tw[0:3].reshape(3, -1), np.tile(obs[:, w], (1, h)),
                   Tw[3:17].reshape(14, -1),
                   None if J is None else np.empty((4, 3, h * nw)), work)
    better = Tw[13] <= c0[w]  # (halvings, nw)
    found = better.any(axis=0)
    first = np.where(found, np.argmax(better, axis=0), h - 1)
    T[:, w] = Tw[:, first, np.arange(nw)]
    worse[w] = ~found
    return T, worse, w, _HALVINGS[first]



def _midpoint(g: _Geometry, xl: np.ndarray, yl: np.ndarray, xr: np.ndarray,
              yr: np.ndarray, out: np.ndarray) -> None:
    """Midpoint of the common perpendicular of the two rays, left frame, into out (3, m).

    ``xl, yl`` and ``xr, yr`` are the ideal normalized coordinates of each camera: the
    rays are ``d1 = (xl, yl, 1)`` from the left centre and ``d2 = Rᵀ (xr, yr, 1)`` from
    the right centre ``c2 = −Rᵀ T``.
    """
    Rt = g.R.T
    c2 = -Rt @ g.T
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



def _evaluate(g: _Geometry, X: np.ndarray, obs: np.ndarray, out: np.ndarray,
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
    t = w[9:9 + _PROJECT_SCRATCH]
    _project_jacobian(g.left, X[0], X[1], X[2], obs[0], obs[1],
                      r[0], r[1], None if J is None else J[0:2], t)
    X_right = w[0:3]
    np.matmul(g.R, X, out=X_right)
    X_right += g.T[:, None]
    J_right = None if J is None else w[3:9].reshape(2, 3, m)
    _project_jacobian(g.right, X_right[0], X_right[1], X_right[2],
                      obs[2], obs[3], r[2], r[3], J_right, t)
    if J is None:
        np.einsum("km,km->m", r, r, out=out[10])
        return
    # ∂X_right/∂X_left = R: each Jacobian row j becomes j R, i.e. Rᵀ jᵀ for the (3, m) rows.
    for k in range(2):
        np.matmul(g.R.T, J_right[k], out=J[2 + k])
    for q, (i, j) in enumerate(_SYM3):
        np.einsum("km,km->m", J[:, i], J[:, j], out=out[4 + q])
    np.einsum("km,km->m", r, r, out=out[10])
    for i in range(3):
        np.einsum("km,km->m", J[:, i], r, out=out[11 + i])



#: Upper-triangle entries (i, j) of a symmetric 3×3 matrix, in the order of its 6 rows.
def _camera_constants(cam: CameraModel) -> tuple:
    """``(fx, fy, skew, cx, cy, dist, lens)`` of a camera, as Python floats (``dist`` a tuple)."""
    return (cam.fx, cam.fy, cam.skew, cam.cx, cam.cy, tuple(float(v) for v in cam.dist),
            cam.lens)


def _start_point(c: tuple, du: np.ndarray, dv: np.ndarray, x: np.ndarray, y: np.ndarray,
                 t: np.ndarray) -> None:
    """Ideal normalized coordinates, into ``x, y``, of pixels minus the principal point.

    A few Newton steps (:func:`calibration.lenses.undistort_into`) from the distorted
    coordinates suffice for the start: the refinement works on the observed pixels through
    the distortion.  ``t`` (_START_SCRATCH, m) is scratch.
    """
    fx, fy, sk, _, _, dist, lens = c
    xd, yd = t[0], t[1]
    np.divide(dv, fy, out=yd)
    if sk:
        np.multiply(yd, sk, out=xd)
        np.subtract(du, xd, out=xd)
    else:
        np.copyto(xd, du)
    xd /= fx
    undistortion_start_into(xd, yd, x, y, lens)
    if any(dist) or lens == "fisheye":
        undistort_into(xd, yd, dist, x, y, t[2:_START_SCRATCH], _START_UNDISTORT_ITERATIONS,
                       lens=lens)


def _project_jacobian(c: tuple, X0: np.ndarray, X1: np.ndarray, X2: np.ndarray,
                      du: np.ndarray, dv: np.ndarray, ru: np.ndarray, rv: np.ndarray,
                      J: np.ndarray | None, t: np.ndarray) -> None:
    """Residuals of one camera and their Jacobian, in one pass over the rows.

    ``X0, X1, X2``: points in the camera frame; ``du, dv``: observed pixels minus the
    principal point.  Writes the residuals (projection − observation, pixels) into
    ``ru, rv`` and ``∂(u, v)/∂X_cam`` into ``J`` (2, 3, m; not computed if None); ``t``
    (_PROJECT_SCRATCH, m) is scratch: every temporary lives there, so that the few rows stay
    in the cache.
    """
    fx, fy, sk, _, _, dist, lens = c
    iz, x, y = t[0], t[1], t[2]
    np.divide(1.0, X2, out=iz)
    if not (iz.max() <= 1e300 and iz.min() >= -1e300):  # z ≈ 0 (or NaN): as z = 1e-300
        np.divide(1.0, np.where(np.abs(X2) < 1e-300, 1e-300, X2), out=iz)
    np.multiply(X0, iz, out=x)
    np.multiply(X1, iz, out=y)
    np.clip(x, -XY_LIMIT, XY_LIMIT, out=x)
    np.clip(y, -XY_LIMIT, XY_LIMIT, out=y)
    rows = distortion_into(x, y, dist, t[3:_PROJECT_SCRATCH], derivatives=J is not None,
                           lens=lens)
    xd, yd = rows[0], rows[1]
    # Pixels, eq. (6): u = fx x_d + γ y_d + cx, v = fy y_d + cy.
    np.multiply(xd, fx, out=ru)
    if sk:
        np.multiply(yd, sk, out=rv)
        ru += rv
    ru -= du
    np.multiply(yd, fy, out=rv)
    rv -= dv
    if J is None:
        return
    d00, d01, d10, d11 = rows[2:]
    fiz, tmp = xd, yd  # x_d, y_d are not needed any more
    # ∂uv/∂X = [[fx, γ], [0, fy]] ∂xy_d/∂xy [[1/z, 0, −x/z], [0, 1/z, −y/z]].
    np.multiply(iz, fx, out=fiz)
    np.multiply(d00, fiz, out=J[0, 0])
    np.multiply(d01, fiz, out=J[0, 1])
    if sk:
        np.multiply(iz, sk, out=fiz)
        np.multiply(d10, fiz, out=tmp)
        J[0, 0] += tmp
        np.multiply(d11, fiz, out=tmp)
        J[0, 1] += tmp
    np.multiply(iz, fy, out=fiz)
    np.multiply(d10, fiz, out=J[1, 0])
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


__all__ = ["XY_LIMIT", "Triangulation", "triangulate"]
