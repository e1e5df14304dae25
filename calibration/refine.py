"""Non-linear refinement of intrinsics, distortion and board poses (eqs. (15), (16)).

The problem is a small bundle adjustment: each view's residuals depend on the shared
intrinsics and on the view's own six pose parameters, so the Jacobian is block-sparse
(an "arrowhead" normal matrix).  Two solvers minimize the same sum of squares:

- ``"trf"``: :func:`scipy.optimize.least_squares` with ``method="trf"``, the trust-region
  reflective method of Coleman & Li that the paper cites (refs. [11, 12]), fed the analytic
  Jacobian (dense for small problems, sparse CSR with LSMR beyond).
- ``"schur"``: a Levenberg–Marquardt trust-region method of the same family that eliminates
  the pose blocks with the Schur complement, so one iteration costs O(V) instead of
  O(V³); it reaches the same optimum (checked in the tests) and is the fast path for
  hundreds of views.

Parameter vector: ``[free intrinsics (in the order of calibration.camera.intrinsic_names of the
lens), board warp (c_x, c_y; only with ``warp``, :mod:`calibration.board_warp`), line delay
(µs/row; only with ``rolling``, :mod:`calibration.rolling_shutter`), rvec_0, tvec_0, rvec_1,
...]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from . import splined
from .board_warp import BoardWarp
from .camera import project_views, projection_rows
from .errors import ConvergenceError, DegenerateConfigurationError
from .lenses import rational_denominator_into
from .poses import rotation_from_rvec
from .rolling_shutter import RollingShutter


def robust_rho(z: np.ndarray, loss: str):
    """scipy's loss functions ρ(z) of z = (r / f_scale)² with ρ' and ρ''.

    Returns
    -------
    rho, d1, d2 : arrays shaped like ``z``
    """
    if loss == "linear":
        return z, np.ones_like(z), np.zeros_like(z)
    if loss == "huber":
        big = z > 1.0
        sz = np.sqrt(np.where(big, z, 1.0))
        return (np.where(big, 2.0 * sz - 1.0, z), np.where(big, 1.0 / sz, 1.0),
                np.where(big, -0.5 / (sz * sz * sz), 0.0))
    if loss == "soft_l1":
        t = 1.0 + z
        st = np.sqrt(t)
        return 2.0 * (st - 1.0), 1.0 / st, -0.5 / (t * st)
    if loss == "cauchy":
        t = 1.0 + z
        return np.log1p(z), 1.0 / t, -1.0 / (t * t)
    if loss == "arctan":
        t = 1.0 + z * z
        return np.arctan(z), 1.0 / t, -2.0 * z / (t * t)
    raise ValueError(f"unknown loss {loss!r}; use linear, huber, soft_l1, cauchy or arctan")


@dataclass
class Observations:
    """Point correspondences of V views, padded to the largest view.

    Attributes
    ----------
    X : array, shape (V, N, 3)
        Board points (z = 0); padding rows are copies of a valid point.
    uv : array, shape (V, N, 2)
        Observed pixels.
    mask : array of bool, shape (V, N)
        Valid (and not rejected) points.
    """

    X: np.ndarray
    uv: np.ndarray
    mask: np.ndarray

    @classmethod
    def from_lists(cls, object_points, image_points) -> Observations:
        V = len(object_points)
        n = max(len(p) for p in object_points)
        X = np.zeros((V, n, 3))
        uv = np.zeros((V, n, 2))
        mask = np.zeros((V, n), dtype=bool)
        for i, (Xi, ui) in enumerate(zip(object_points, image_points, strict=True)):
            k = len(Xi)
            X[i, :k] = Xi
            uv[i, :k] = ui
            X[i, k:] = Xi[0]
            uv[i, k:] = ui[0]
            mask[i, :k] = True
        return cls(X, uv, mask)

    def subset(self, mask: np.ndarray, compact: bool = False) -> Observations:
        """The observations where ``mask`` (V, N) is also True.

        With ``compact=True`` the kept points are packed to the front of each view and the
        padding shrinks to the largest remaining view, so that a small subset (stage 1's
        centre points) costs only its own size.
        """
        keep = self.mask & mask
        if not compact:
            return Observations(self.X, self.uv, keep)
        counts = keep.sum(axis=1)
        n = max(int(counts.max()), 1)
        order = np.argsort(~keep, axis=1, kind="stable")[:, :n]  # kept points first
        X = np.take_along_axis(self.X, order[..., None], axis=1)
        uv = np.take_along_axis(self.uv, order[..., None], axis=1)
        return Observations(X, uv, np.arange(n)[None, :] < counts[:, None])

    @property
    def n_views(self) -> int:
        return self.X.shape[0]

    @property
    def n_points(self) -> int:
        return int(self.mask.sum())


@dataclass
class RefineResult:
    """Outcome of :func:`refine`, in the manner of :class:`scipy.optimize.OptimizeResult`.

    Attributes
    ----------
    params : array, shape (5 + n_dist,)
        All intrinsics (fixed ones included), in the order of ``intrinsic_names(lens)``.
    rvecs, tvecs : array, shape (V, 3)
    x : array, shape (m + 6 V,)
        The solver's parameter vector at the optimum.
    cost : float
        ½ Σ r² (pixels²) at the optimum, before any robust loss.
    residuals : array, shape (V, N, 2)
        Observed minus modelled pixels (garbage where ``mask`` is False).
    status, message, nit, nfev, njev, success, method
        Solver diagnostics.
    """

    params: np.ndarray
    rvecs: np.ndarray
    tvecs: np.ndarray
    x: np.ndarray
    cost: float
    residuals: np.ndarray
    status: int
    message: str
    nit: int
    nfev: int
    njev: int
    success: bool
    method: str
    free: np.ndarray = field(default_factory=lambda: np.ones(9, dtype=bool))
    blocks: tuple | None = None  # (A, B, C) of JᵀJ at x, when the solver has them
    lens: str = "k1k2p1p2"
    warp: np.ndarray | None = None  # board warp (c_x, c_y) when it was estimated
    line_delay: float | None = None  # µs/row, when a rolling shutter was estimated


class BundleProblem:
    """Residuals and Jacobians of eq. (16) (or eq. (15) with distortion held at 0).

    Parameters
    ----------
    obs : Observations
    params0 : array, shape (5 + n_dist,)
        Intrinsics; the entries with ``free == False`` stay at these values.
    free : array of bool, shape (5 + n_dist,)
        Which intrinsics the solver moves.
    lens : str
        One of :data:`calibration.camera.LENSES`.
    warp : BoardWarp, optional
        Also estimate the board's warp: two shared parameters after the intrinsics.
    rolling : RollingShutter, optional
        Also estimate the line delay: one shared parameter after those.
    """

    def __init__(self, obs: Observations, params0: np.ndarray, free: np.ndarray,
                 loss: str = "linear", f_scale: float = 1.0, lens: str = "k1k2p1p2",
                 warp: BoardWarp | None = None, rolling: RollingShutter | None = None):
        self.lens = lens
        self.loss = loss
        self.f_scale = float(f_scale)
        self.obs = obs
        self.params0 = np.asarray(params0, dtype=float).copy()
        self.free = np.asarray(free, dtype=bool)
        self.warp = warp
        self.m_intr = int(self.free.sum())
        self.rolling = rolling
        self.k_rs = self.m_intr + (0 if warp is None else warp.n)  # the line delay's column
        self.m = self.k_rs + (0 if rolling is None else rolling.n)  # the shared parameters
        self.V = obs.n_views
        self.idx = np.nonzero(obs.mask)  # (view, point) of every valid observation
        self.n_res = 2 * len(self.idx[0])
        # (x, uv_model, X_cam) of the last Jacobian evaluation: the solver ends at such an
        # x, where the residuals and the in-front check need no projection again
        self.last_projection: tuple | None = None
        self.uv_rows = np.ascontiguousarray(obs.uv.transpose(0, 2, 1))  # (V, 2, N)

    def pack(self, params: np.ndarray, rvecs: np.ndarray, tvecs: np.ndarray,
             warp: np.ndarray | None = None, line_delay: float | None = None) -> np.ndarray:
        poses = np.concatenate([rvecs, tvecs], axis=1).reshape(-1)
        shared = [params[self.free]]
        if self.warp is not None:
            shared.append(np.zeros(self.warp.n) if warp is None else np.asarray(warp, float))
        if self.rolling is not None:
            shared.append([0.0 if line_delay is None else float(line_delay)])
        return np.concatenate(shared + [poses])

    def unpack(self, x: np.ndarray):
        params = self.params0.copy()
        params[self.free] = x[: self.m_intr]
        poses = x[self.m:].reshape(self.V, 6)
        return params, poses[:, :3], poses[:, 3:]

    def warp_of(self, x: np.ndarray) -> np.ndarray | None:
        """The board warp's coefficients in ``x`` (None without a warp)."""
        return None if self.warp is None else x[self.m_intr:self.k_rs].copy()

    def line_delay_of(self, x: np.ndarray) -> float | None:
        """The line delay (µs/row) in ``x`` (None without a rolling shutter)."""
        return None if self.rolling is None else float(x[self.k_rs])

    def _shifted(self, x: np.ndarray, uv_model: np.ndarray) -> np.ndarray:
        """Modelled pixels (V, 2, N) moved by the rolling shutter's eq. (2) at ``x``."""
        if self.rolling is None:
            return uv_model
        return uv_model + self.rolling.displacement(x[self.k_rs]).transpose(0, 2, 1)

    def board_points(self, x: np.ndarray) -> np.ndarray:
        """The board points (V, N, 3) at ``x``: warped when the warp is estimated."""
        if self.warp is None:
            return self.obs.X
        return self.warp.points(self.obs.X, x[self.m_intr:self.k_rs])

    def points_in_camera(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Modelled pixels (V, 2, N) and board points in the camera frame (V, 3, N) at x.

        Rows as :func:`calibration.camera.projection_rows` returns them.
        """
        last = self.last_projection
        if last is not None and np.array_equal(last[0], x):
            return last[1], last[2]
        params, rv, tv = self.unpack(x)
        uv_model, X_cam = projection_rows(params, rv, tv, self.board_points(x), lens=self.lens)
        return self._shifted(x, uv_model), X_cam

    def residual_grid(self, x: np.ndarray) -> np.ndarray:
        """Observed minus modelled pixels, shape (V, N, 2)."""
        uv_model, _ = self.points_in_camera(x)
        return self.obs.uv - uv_model.transpose(0, 2, 1)

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Model minus observed, flattened over valid points, shape (2 M,)."""
        r = -self.residual_grid(x)[self.idx].reshape(-1)
        if splined.is_splined(self.lens):  # the field's regularisation rows
            r = np.concatenate([r, splined.regularization_rows(self.unpack(x)[0], self.lens)[0]])
        return r

    def jacobian_rows(self, x: np.ndarray):
        """Residuals and Jacobian at ``x``, one row per quantity.

        Returns
        -------
        r : array, shape (V, 2, N)
            Model minus observed, u row then v row of each view (0 where masked).
        J : array, shape (V, m + 6, 2, N)
            ``∂r/∂(free intrinsics, warp, the view's rvec, tvec)`` (0 where masked).
        """
        params, rv, tv = self.unpack(x)
        uv_model, X_cam, J = projection_rows(params, rv, tv, self.board_points(x),
                                             jacobian=True, free=self.free, lens=self.lens)
        if self.warp is not None:
            J = self.warp.with_row_columns(J, rotation_from_rvec(rv), self.m_intr)
        if self.rolling is not None:
            J = self.rolling.with_row_columns(J, self.k_rs, x[self.k_rs])
        uv_model = self._shifted(x, uv_model)
        self.last_projection = (x.copy(), uv_model, X_cam)
        r = uv_model - self.uv_rows
        if not self.obs.mask.all():
            w = self.obs.mask[:, None, :].astype(float)
            r *= w
            J *= w[:, None]
        return r, J

    def velocity_error_rows(self, x: np.ndarray, J: np.ndarray) -> np.ndarray | None:
        """The rows (V, N, 2, m + 6) of the measured velocities' noise for the Jacobian ``J``
        (V, N, 2, m + 6) at ``x`` (None without them,
        :meth:`calibration.rolling_shutter.RollingShutter.velocity_error_rows`)."""
        return None if self.rolling is None else self.rolling.velocity_error_rows(
            J, x[self.k_rs])

    def sparse_jacobian(self, x: np.ndarray) -> sp.csr_matrix:
        """Jacobian of :meth:`residuals` as CSR: each row has m + 6 non-zeros."""
        params, rv, tv = self.unpack(x)
        _, J_intr, J_pose, _ = project_views(params, rv, tv, self.board_points(x),
                                             jacobian=True, lens=self.lens)
        vi, pi = self.idx
        Ji = J_intr[vi, pi][..., self.free]  # (M, 2, m)
        if self.warp is not None:
            Jw = self.warp.point_columns(J_pose[..., 3:], rotation_from_rvec(rv))
            Ji = np.concatenate([Ji, Jw[vi, pi]], axis=-1)
        if self.rolling is not None:
            Ji = np.concatenate([Ji, self.rolling.point_column(x[self.k_rs])[vi, pi][..., None]],
                                axis=-1)
        Jp = J_pose[vi, pi]  # (M, 2, 6)
        M = len(vi)
        data = np.concatenate([Ji, Jp], axis=-1).reshape(2 * M, self.m + 6)
        cols_i = np.broadcast_to(np.arange(self.m), (2 * M, self.m))
        cols_p = self.m + 6 * np.repeat(vi, 2)[:, None] + np.arange(6)
        indices = np.concatenate([cols_i, cols_p], axis=1).reshape(-1)
        indptr = np.arange(0, 2 * M * (self.m + 6) + 1, self.m + 6)
        J = sp.csr_matrix((data.reshape(-1), indices, indptr),
                          shape=(2 * M, self.m + 6 * self.V))
        if splined.is_splined(self.lens):
            J_reg = splined.regularization_rows(params, self.lens)[1][:, self.free]
            # its rows act on the intrinsics only (not the warp's columns, nor the poses')
            J = sp.vstack([J, sp.csr_matrix(np.pad(J_reg, ((0, 0), (0, self.m - self.m_intr
                                                                   + 6 * self.V))))], "csr")
        return J

    def dense_jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.sparse_jacobian(x).toarray()

    def normal_blocks(self, x: np.ndarray):
        """Blocks of JᵀJ and Jᵀr for the Schur-complement solver.

        Returns
        -------
        cost : float
        A : (m, m)  intrinsics block, B : (V, m, 6) coupling, C : (V, 6, 6) pose blocks,
        g_i : (m,), g_p : (V, 6)  gradient parts.
        """
        r, J = self.jacobian_rows(x)
        V, K = J.shape[:2]
        cost = self.cost_of(r.transpose(0, 2, 1))
        params, _, _ = self.unpack(x)
        if not lens_valid(params, self.last_projection[2], self.obs.mask, self.lens):
            cost = np.inf  # the solver rejects the step
        # arrowhead_blocks takes J as (V, R, K): the transposed view of the rows
        blocks = arrowhead_blocks(r.reshape(V, -1), J.reshape(V, K, -1).transpose(0, 2, 1),
                                  self.m, cost, self.loss, self.f_scale)
        if not splined.is_splined(self.lens):
            return blocks
        c_p, A_p, g_p = splined.prior_blocks(params, self.lens, self.free)  # its prior
        A, g = blocks[1].copy(), blocks[4].copy()
        k = self.m_intr  # on the intrinsics only (a board warp's columns follow them)
        A[:k, :k] += A_p
        g[:k] += g_p
        return (blocks[0] + c_p, A, *blocks[2:4], g, blocks[5])

    def cost(self, x: np.ndarray) -> float:
        """The (robust) cost ½ f² Σ ρ at ``x`` (with a splined lens's regularisation)."""
        prior = (splined.prior_blocks(self.unpack(x)[0], self.lens, self.free)[0]
                 if splined.is_splined(self.lens) else 0.0)
        return self.cost_of(self.residual_grid(x) * self.obs.mask[..., None]) + prior

    def cost_of(self, r: np.ndarray) -> float:
        """½ f² Σ ρ((r/f)²) of residuals r (V, N, 2) that are 0 where masked."""
        if self.loss == "linear":
            return 0.5 * float((r * r).sum())
        rho, _, _ = robust_rho((r[self.obs.mask] / self.f_scale) ** 2, self.loss)
        return 0.5 * self.f_scale**2 * float(rho.sum())


def lens_valid(params: np.ndarray, X_cam: np.ndarray, mask: np.ndarray, lens: str) -> bool:
    """Whether the lens model is valid at every observed point.

    The rational lens's denominator must stay positive out to 1.1 × the largest observed
    radius: through one of its roots the model passes a pole, and a root cancelled by the
    numerator's is a near-optimum the data cannot tell from the true lens, reached through
    steps with a near-singular Jacobian.  Checked on 257 radii (a root between two observed
    radii would escape a check at the points only).  Every other lens is valid.

    Parameters
    ----------
    params : array, shape (5 + n_dist,)
    X_cam : array, shape (V, 3, N)
        Points in the camera frame, as :func:`calibration.camera.projection_rows` returns.
    mask : array of bool, shape (V, N)
        The observed points.
    lens : str
    """
    if lens != "rational":
        return True
    r2 = (X_cam[:, 0] ** 2 + X_cam[:, 1] ** 2) / X_cam[:, 2] ** 2
    r2_grid = np.linspace(0.0, 1.21 * float(r2[mask].max(initial=0.0)), 257)
    den = rational_denominator_into(r2_grid, params[5:], np.empty_like(r2_grid))
    return bool(den.min() > 0.0)


def arrowhead_blocks(r: np.ndarray, J: np.ndarray, m: int, cost: float, loss: str = "linear",
                     f_scale: float = 1.0):
    """Blocks of the arrowhead normal matrix JᵀJ and of Jᵀr.

    Parameters
    ----------
    r : array, shape (V, R)
        Residuals of each view (0 where masked).
    J : array, shape (V, R, m + 6)
        Their Jacobian: m shared parameters, then the view's own 6.
    m : int
    cost : float
        Passed through.
    loss, f_scale
        A robust loss rescales r and J as scipy's ``least_squares`` does, giving the
        Gauss–Newton model of ½ f² Σ ρ((r/f)²).

    Returns
    -------
    cost, A (m, m), B (V, m, 6), C (V, 6, 6), g_i (m,), g_p (V, 6)
    """
    if loss != "linear":
        z = (r / f_scale) ** 2
        _, d1, d2 = robust_rho(z, loss)
        js = np.sqrt(np.maximum(d1 + 2.0 * d2 * z, 1e-15))
        r = r * (d1 / js)
        J = J * js[..., None]
    JT = J.transpose(0, 2, 1)
    if m <= 32:
        G = JT @ J  # one batched product gives all three blocks
        g = (JT @ r[..., None])[..., 0]
        return cost, G[:, :m, :m].sum(axis=0), G[:, :m, m:], G[:, m:, m:], \
            g[:, :m].sum(axis=0), g[:, m:]
    # many shared parameters (a splined lens's, each row touching a few): A as a sparse
    # product over all views' rows, not V dense (m + 6)² blocks
    Ji, Jp = J[..., :m], J[..., m:]
    Ji_rows = sp.csr_matrix(Ji.reshape(-1, m))
    A = (Ji_rows.T @ Ji_rows).toarray()
    g_p = (JT[:, m:] @ r[..., None])[..., 0]
    return (cost, A, JT[:, :m] @ Jp, JT[:, m:] @ Jp, np.tensordot(Ji, r, axes=([0, 1], [0, 1])),
            g_p)


def _check_in_front(problem: BundleProblem, x: np.ndarray) -> None:
    z = problem.points_in_camera(x)[1][:, 2]
    bad = np.nonzero((z <= 0).any(axis=1) & problem.obs.mask.any(axis=1))[0]
    if len(bad):
        raise ConvergenceError(
            f"the refinement put the board of view {int(bad[0])} behind the camera; the "
            "initial estimate was too far off — check the point correspondences of that view",
            view=int(bad[0]))


def solve_schur(problem: BundleProblem, x0: np.ndarray, max_iter: int = 200,
                ftol: float = 1e-12, xtol: float = 1e-12, gtol: float = 1e-12):
    """Levenberg–Marquardt trust-region iterations with the pose blocks eliminated.

    Each step solves ``(JᵀJ + λ D) δ = −Jᵀr`` (``D`` the diagonal of JᵀJ, Marquardt's
    scaling) by eliminating the V 6×6 pose blocks: ``S = A − Σ B_v C_v⁻¹ B_vᵀ``.
    λ is adapted from the ratio of actual to predicted reduction, as in a trust-region
    method (Nielsen's update).

    Returns
    -------
    x : array, iterations : int, evaluations : int, status : int, message : str
    """
    x = x0.copy()
    m = problem.m
    lam = 1e-5  # a good start (stage 1) makes Gauss–Newton-like first steps safe
    nu = 2.0
    cost, A, B, C, g_i, g_p = problem.normal_blocks(x)
    nfev = njev = 1
    status, message = 0, "maximum number of iterations reached"
    it = 0
    for it in range(1, max_iter + 1):
        g_norm = max(np.abs(g_i).max(initial=0.0), np.abs(g_p).max(initial=0.0))
        if g_norm < gtol * max(1.0, cost):
            status, message = 1, "gradient below gtol"
            break
        dA = np.diag(A).copy()
        dC = np.diagonal(C, axis1=1, axis2=2).copy()
        while True:
            Ad = A + lam * np.diag(np.maximum(dA, 1e-12))
            Cd = C + lam * np.einsum("vi,ij->vij", np.maximum(dC, 1e-12), np.eye(6))
            S, Cinv, BC = poses_eliminated(Ad, B, Cd)
            rhs = -g_i + np.einsum("vac,vc->a", BC, g_p)
            try:
                d_i = np.linalg.solve(S, rhs) if m else np.zeros(0)
            except np.linalg.LinAlgError:
                lam *= nu
                nu *= 2
                continue
            d_p = -np.einsum("vab,vb->va", Cinv,
                             g_p + np.einsum("vab,a->vb", B, d_i))
            delta = np.concatenate([d_i, d_p.reshape(-1)])
            # predicted reduction of the Gauss–Newton model
            g = np.concatenate([g_i, g_p.reshape(-1)])
            Jd2 = (d_i @ A @ d_i + 2 * np.einsum("a,vab,vb->", d_i, B, d_p)
                   + np.einsum("va,vab,vb->", d_p, C, d_p))
            pred = -(g @ delta + 0.5 * Jd2)
            x_new = x + delta
            # The normal blocks at the trial point give its cost too: from a good start
            # nearly every step is accepted, and then they serve the next iteration (no
            # second projection at the same point).
            nfev += 1
            njev += 1
            blocks_new = problem.normal_blocks(x_new)
            cost_new = blocks_new[0]
            rho = (cost - cost_new) / pred if pred > 0 else -1.0
            if rho > 0 and np.isfinite(cost_new):
                break
            lam *= nu
            nu *= 2
            if lam > 1e16:
                # no step decreases the cost any more: x is as good as it gets
                problem.final_blocks = (A, B, C)
                return x, it, nfev, njev, 4, "step size collapsed (no further decrease)"
        step_small = np.linalg.norm(delta) <= xtol * (xtol + np.linalg.norm(x))
        f_small = cost - cost_new <= ftol * cost
        x = x_new
        lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        nu = 2.0
        cost, A, B, C, g_i, g_p = blocks_new
        if f_small:
            status, message = 2, "relative reduction of the cost below ftol"
            break
        if step_small:
            status, message = 3, "step below xtol"
            break
    # the normal blocks at the returned x, for the covariance (saves one more evaluation)
    problem.final_blocks = (A, B, C)
    return x, it, nfev, njev, status, message


def refine(obs: Observations, params0: np.ndarray, rvecs0: np.ndarray, tvecs0: np.ndarray,
           free: np.ndarray, method: str = "auto", loss: str = "linear",
           f_scale: float = 1.0, max_nfev: int | None = None,
           ftol: float = 1e-12, lens: str = "k1k2p1p2", warp: BoardWarp | None = None,
           warp0: np.ndarray | None = None, rolling: RollingShutter | None = None,
           line_delay0: float | None = None) -> RefineResult:
    """Minimize Σ‖m̂ − m̃‖² over the free intrinsics and every pose, eq. (16).

    Parameters
    ----------
    obs : Observations
    params0 : array, shape (5 + n_dist,)
        Ordered as ``intrinsic_names(lens)``.
    rvecs0, tvecs0 : array, shape (V, 3)
    free : array of bool, shape (5 + n_dist,)
    method : {"auto", "trf", "schur"}
        ``"auto"`` is ``"schur"``: the same optimum as scipy's ``"trf"`` (checked in the
        tests), 4–5× cheaper at 10 views, and the only one of the two that converges at
        hundreds of views (scipy's LSMR steps stall there).  ``"trf"`` is the reference.
    loss : {"linear", "huber", "soft_l1", "cauchy", ...}
        scipy's names; ``f_scale`` (pixels) is the inlier scale.
    lens : str
        One of :data:`calibration.camera.LENSES`.
    warp : BoardWarp, optional
        Also estimate the board's warp (:mod:`calibration.board_warp`), from ``warp0``
        (default flat).
    rolling : RollingShutter, optional
        Also estimate the line delay (:mod:`calibration.rolling_shutter`, µs/row), from
        ``line_delay0`` (default 0: a global shutter).

    Returns
    -------
    RefineResult
    """
    problem = BundleProblem(obs, params0, free, loss=loss, f_scale=f_scale, lens=lens,
                            warp=warp, rolling=rolling)
    x0 = problem.pack(np.asarray(params0, float), np.asarray(rvecs0, float),
                      np.asarray(tvecs0, float), warp0, line_delay0)
    if method == "auto":
        method = "schur"
    if method == "trf":
        n = len(x0)
        dense = n <= 400
        jac = problem.dense_jacobian if dense else problem.sparse_jacobian
        sol = least_squares(
            problem.residuals, x0, jac=jac, method="trf", loss=loss, f_scale=f_scale,
            x_scale="jac", tr_solver="exact" if dense else "lsmr",
            ftol=1e-15, xtol=1e-15, gtol=1e-15,
            max_nfev=max_nfev or 100 * max(1, n // 50 + 1),
        )
        x, status, message = sol.x, sol.status, sol.message
        nit = sol.nfev  # TRF evaluates once per iteration
        nfev, njev = sol.nfev, sol.njev or sol.nfev
        if status < 0:
            raise ConvergenceError(f"stage-2 solver failed: {message}")
    elif method == "schur":
        # the rational lens's coefficients are nearly redundant (a root of the denominator
        # and one of the numerator can move together): its valley takes more steps
        max_iter = 1000 if lens == "rational" else 200
        x, nit, nfev, njev, status, message = solve_schur(problem, x0, max_iter=max_iter,
                                                          ftol=ftol)
        if status == 0 and nit >= max_iter:
            raise ConvergenceError(
                f"the refinement did not converge in {max_iter} iterations; check the "
                "correspondences (a wrongly ordered view is the usual cause)")
    else:
        raise ValueError(f"method must be 'auto', 'trf' or 'schur', got {method!r}")
    if not np.all(np.isfinite(x)):
        raise ConvergenceError("the refinement diverged to non-finite parameters")
    _check_in_front(problem, x)
    params, rv, tv = problem.unpack(x)
    res = problem.residual_grid(x)
    cost = 0.5 * float((res[obs.mask] ** 2).sum())
    return RefineResult(params=params, rvecs=rv.copy(), tvecs=tv.copy(), x=x, cost=cost,
                        residuals=res, status=int(status), message=str(message), nit=int(nit),
                        nfev=int(nfev), njev=int(njev), success=status > 0, method=method,
                        free=problem.free.copy(), lens=lens, warp=problem.warp_of(x),
                        line_delay=problem.line_delay_of(x),
                        blocks=getattr(problem, "final_blocks", None) if loss == "linear"
                        else None)


def covariance_blocks(obs: Observations, result: RefineResult, sigma2: float,
                      warp: BoardWarp | None = None, rolling: RollingShutter | None = None):
    """Covariance of the estimate, σ² (JᵀJ)⁻¹, by blocks (Schur complement).

    Returns
    -------
    cov_intr : array, shape (m, m)
        Covariance of the shared parameters: the free intrinsics, then the board warp when
        it was estimated (pass its ``warp`` when ``result.blocks`` is None), then the line
        delay (likewise ``rolling``).
    std_pose : array, shape (V, 6)
        1σ of each view's (rvec, tvec).
    """
    if result.blocks is not None:
        A, B, C = result.blocks
    else:
        problem = BundleProblem(obs, result.params, result.free, lens=result.lens, warp=warp,
                                rolling=rolling)
        _, A, B, C, _, _ = problem.normal_blocks(result.x)
    return arrowhead_covariance(A, B, C, sigma2)


def poses_eliminated(A: np.ndarray, B: np.ndarray, C: np.ndarray):
    """The arrowhead normal matrix with the poses eliminated: ``(S, C⁻¹, B C⁻¹)``.

    Parameters
    ----------
    A : (m, m), B : (V, m, 6), C : (V, 6, 6)
        Blocks of the normal matrix (see :func:`arrowhead_blocks`).

    Returns
    -------
    S : array, shape (m, m)
        The Schur complement ``A − Σ_v B_v C_v⁻¹ B_vᵀ``.
    C_inv : array, shape (V, 6, 6)
    BC : array, shape (V, m, 6)
        ``B_v C_v⁻¹``.

    Raises
    ------
    numpy.linalg.LinAlgError
        A singular pose block.
    """
    C_inv = np.linalg.inv(C)
    BC = B @ C_inv
    return A - np.tensordot(BC, B, axes=([0, 2], [0, 2])), C_inv, BC


def arrowhead_inverse(A: np.ndarray, B: np.ndarray, C: np.ndarray):
    """The shared block of an arrowhead normal matrix's inverse, with the poses' elimination:
    ``(S⁻¹, C⁻¹, B C⁻¹)`` (:func:`poses_eliminated`), for propagating through both blocks.

    Parameters
    ----------
    A : (m, m), B : (V, m, 6), C : (V, 6, 6)
        Blocks of JᵀJ (see :func:`arrowhead_blocks`).

    Returns
    -------
    S_inv : array, shape (m, m)
        The shared parameters' block of (JᵀJ)⁻¹.
    C_inv : array, shape (V, 6, 6)
    BC : array, shape (V, m, 6)

    Raises
    ------
    DegenerateConfigurationError
        A pose block or the reduced matrix is singular: a view whose pose, or a set of
        views whose shared parameters, the data do not determine (named).
    """
    try:
        S, Cinv, BC = poses_eliminated(A, B, C)
    except np.linalg.LinAlgError:
        bad = [v for v in range(len(C)) if np.linalg.matrix_rank(C[v]) < 6]
        raise DegenerateConfigurationError(
            f"the pose of view {bad[0] if bad else '?'} is not determined by its corners "
            "(too few, or (nearly) collinear); drop that view or detect more of its corners",
            view=bad[0] if bad else None) from None
    # inverted at unit diagonal (Jacobi scaling): the rational lens's k1…k6 are strongly
    # correlated and span 1e10 in scale, beyond what an unscaled inverse keeps positive
    d = np.sqrt(np.maximum(np.diag(S), 1e-300))
    try:
        Sinv = np.linalg.inv(S / np.outer(d, d)) / np.outer(d, d)
    except np.linalg.LinAlgError:
        raise DegenerateConfigurationError(
            "the views do not determine the camera's parameters (singular normal equations): "
            "record more views, tilted in different directions and spread over the image"
            ) from None
    return Sinv, Cinv, BC


def arrowhead_covariance(A: np.ndarray, B: np.ndarray, C: np.ndarray, sigma2: float):
    """σ² (JᵀJ)⁻¹ of an arrowhead normal matrix: the shared block and each pose's 1σ.

    Parameters
    ----------
    A : (m, m), B : (V, m, 6), C : (V, 6, 6)
        Blocks of JᵀJ (see :func:`arrowhead_blocks`).

    Returns
    -------
    cov_shared : array, shape (m, m)
    std_pose : array, shape (V, 6)

    Raises
    ------
    DegenerateConfigurationError
        As :func:`arrowhead_inverse`.
    """
    Sinv, Cinv, BC = arrowhead_inverse(A, B, C)
    # pose block of the inverse: C⁻¹ + C⁻¹ Bᵀ S⁻¹ B C⁻¹
    P = Cinv + np.einsum("vac,ab,vbd->vcd", BC, Sinv, BC)
    std_pose = np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0) * sigma2)
    return Sinv * sigma2, std_pose
