"""The corners' noise as it is: a level per view and a correlation between neighbours.

The textbook covariance of a bundle's estimate, ``σ² (JᵀJ)⁻¹``, assumes every corner
coordinate carries independent noise of one σ.  Real corners do not: the residuals of a
view are a smooth field over its board (neighbouring corners share image content, blur and
the lens's and the board's small unmodelled errors; measured on real sets the residuals of
adjacent corners correlate by +0.5 to +0.6) and their level differs from view to view by a
factor 3 to 8 (blur, distance, light).  Independent noise of one pooled σ then understates
the spread of the estimate 2–3×, which the two halves of a real set show (their |z| of 5–7).

This module estimates both from the residuals and gives the covariance of the (unchanged,
least-squares) estimate under that noise, the sandwich

    Cov θ̂ = H⁻¹ M H⁻¹,   H = Σ_v J_vᵀ J_v,   M = Σ_v J_vᵀ Σ_v J_v,          (1)

with ``Σ_v`` the noise covariance of view v's corners: no constant factor, and exactly
``σ² H⁻¹`` when the noise is independent with one σ (``Σ_v = σ² I``), so the Cramér–Rao
bound of correctly modelled synthetic data still holds.  Views are independent of each
other (``M`` is an arrowhead, as ``H``).

The model of ``Σ_v``: coordinate c (u, v of each camera) of corners i, j of view v at board
distance ``d_ij``, independent between coordinates,

    Cov(e_vic, e_vjc) = s_vk² ((1 − a_c) δ_ij + a_c κ(d_ij / ℓ))                    (2)

with ``s_vk`` the level of view v in camera k (c's camera), ``a_c`` the correlated share of
coordinate c and ``κ`` a correlation kernel (squared exponential or exponential) of length
ℓ, all positive semi-definite by construction.  The residuals are not the noise: each
view's pose takes up its smoothest part (a shift, a tilt), so that
``E[r_v r_vᵀ] = (I − P_v) Σ_v (I − P_v)`` with ``P_v`` the projection onto the pose's six
Jacobian columns.  The parameters are fitted to exactly that, by moments:

- ``a_c`` and ℓ: least squares ``Σ_v ‖z_v z_vᵀ − (I − P_v) R (I − P_v)‖²_F`` of the
  level-normalized residuals z (linear in the two weights of each coordinate for a given
  kernel and ℓ, which are searched over :data:`LENGTHS`: up to 3 spacings, as a longer
  field is mostly a change of the pose, which the residuals cannot show); a coordinate
  whose residuals do not show correlation by :data:`SIGNIFICANCE` standard deviations
  keeps ``a_c = 0``;
- ``s_vk² = Σ_c∈k ‖r_vc‖² / Σ_c∈k tr((I − P_v) R_c)``, eq. (3) (for independent noise the
  degrees of freedom ``n_v − 6``).

Residuals come with their Jacobian as ``(V, N, C)`` and ``(V, N, C, K)``: C coordinates per
corner (2, u v, for one camera; 4, left u v then right u v, for a rig), K = m shared
parameters then the view's 6 pose parameters (:func:`calibration.refine.arrowhead_blocks`'s
column order).  Pixels; board distances in board units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .refine import arrowhead_inverse

#: Kernel lengths searched, in board point spacings.
LENGTHS = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
#: A coordinate's noise is modelled as correlated only where the residuals show it by this
#: many standard deviations (a score test of independent noise, 1 in 740 one-sided): on
#: independent noise the covariance stays σ² (JᵀJ)⁻¹.
SIGNIFICANCE = 3.0
#: The correlation kernels κ(d / ℓ) searched.
KERNELS = {"squared-exponential": lambda t: np.exp(-0.5 * t * t),
           "exponential": lambda t: np.exp(-t)}


@dataclass
class NoiseModel:
    """The corners' noise of a calibration, eq. (2).

    Attributes
    ----------
    levels : array, shape (V, n_cameras)
        ``s_vk`` of each view in each camera (px per coordinate).
    weights : array, shape (C,)
        ``a_c``: the correlated share of each coordinate's variance.
    kernel : str
        A key of :data:`KERNELS`.
    length : float
        ℓ (board units).
    spacing : float
        The board's point spacing (board units): the median distance to the nearest point.
    pooled_sigma : float
        The single σ (px) that independent noise of one level would have.
    """

    levels: np.ndarray
    weights: np.ndarray
    kernel: str
    length: float
    spacing: float
    pooled_sigma: float

    def correlation(self, d: np.ndarray, c: int) -> np.ndarray:
        """Correlation of coordinate c's noise at board distances d (board units)."""
        d = np.asarray(d, float)
        k = KERNELS[self.kernel](d / self.length)
        return np.where(d == 0, 1.0, self.weights[c] * k)

    def neighbour_correlation(self) -> float:
        """Mean over the coordinates of the noise's correlation at one board spacing."""
        return float(np.mean([self.correlation(self.spacing, c)
                              for c in range(len(self.weights))]))

    def to_dict(self) -> dict:
        return {"per_view_sigma_px": self.levels.tolist(), "spacing": self.spacing,
                "pooled_sigma_px": self.pooled_sigma, "kernel": self.kernel,
                "length": self.length, "correlated_share": self.weights.tolist(),
                "neighbour_correlation": self.neighbour_correlation()}


def board_spacing(X: np.ndarray, mask: np.ndarray) -> float:
    """Median distance from each board point to its nearest neighbour (board units).

    Parameters
    ----------
    X : array, shape (V, N, 2 or 3)
    mask : bool array, shape (V, N)
    """
    v = int(np.argmax(mask.sum(axis=1)))
    P = X[v][mask[v], :2]
    if len(P) < 2:
        return 1.0
    D = np.linalg.norm(P[:, None] - P[None], axis=-1)
    np.fill_diagonal(D, np.inf)
    s = float(np.median(D.min(axis=1)))
    return s if s > 0 else 1.0


#: Most entries of the views' (N, N) matrices stacked at once: the views are taken in
#: batches of at most this many (32 MB of float64), all of them for a board of up to 300
#: points and 40 views.
BATCH_ENTRIES = 4_000_000


def _batches(V: int, N: int) -> list[slice]:
    """The views in batches whose stacked (N, N) matrices hold ≤ :data:`BATCH_ENTRIES`."""
    step = max(1, BATCH_ENTRIES // max(N * N, 1))
    return [slice(a, min(a + step, V)) for a in range(0, V, step)]


def _distances(X: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Board distances (B, N, N) between the observed points of each view (0 elsewhere)."""
    P = X[..., :2]
    return np.linalg.norm(P[:, :, None] - P[:, None], axis=-1) * (w[:, :, None] * w[:, None])


def _masked(R: np.ndarray, w: np.ndarray) -> np.ndarray:
    """A correlation (B, N, N) restricted to each view's observed points (0 elsewhere)."""
    return R * (w[:, :, None] * w[:, None])


@dataclass
class _Batch:
    """What the fit needs of a batch of B views, padded to the board's N points (0 where a
    view did not observe a point): board distances D (B, N, N), the observed points w
    (B, N, 0/1), residuals r (B, N, C), an orthonormal basis of each view's pose columns
    per coordinate Q (B, C, N, 6) with its Gram blocks QᵀQ (B, C, 6, 6), the corner counts
    n (B,)."""

    D: np.ndarray
    w: np.ndarray
    r: np.ndarray
    Q: np.ndarray
    QIQ: np.ndarray
    n: np.ndarray


def _views(X, mask, r, J, m) -> list[_Batch]:
    V, N, C = r.shape
    out = []
    for sl in _batches(V, N):
        w = mask[sl].astype(float)
        B = len(w)
        # the QR of the observed rows: the padded rows are 0 in Q (Q = A R⁻¹), set exactly
        Jp = (J[sl][..., m:] * w[:, :, None, None]).reshape(B, N * C, -1)
        Q = (np.linalg.qr(Jp)[0].reshape(B, N, C, -1) * w[:, :, None, None]).transpose(0, 2, 1, 3)
        out.append(_Batch(_distances(X[sl], w), w, r[sl] * w[..., None], Q,
                          Q.transpose(0, 1, 3, 2) @ Q, w.sum(axis=1)))
    return out


def _levels(views, R_of, cameras, n_cam: int, m: int, n_total: int) -> np.ndarray:
    """``s_vk`` of eq. (3): each view-camera's squared residuals over their expectation for
    unit level, with the view's share ``m n_v / n`` of the shared parameters' dof.
    ``R_of(D, c)``: coordinate c's correlation at board distances D (B, N, N), or None for
    independent noise."""
    out = []
    for b in views:
        expect = np.zeros((len(b.n), n_cam))
        ss = np.zeros((len(b.n), n_cam))
        for c in range(b.r.shape[2]):
            R = R_of(b.D, c)
            Qc = b.Q[:, c]
            # tr(Q_cᵀ R Q_c); for independent noise tr(Q_cᵀ Q_c)
            tr = np.trace(b.QIQ[:, c], axis1=1, axis2=2) if R is None \
                else np.sum((_masked(R, b.w) @ Qc) * Qc, axis=(1, 2))
            expect[:, cameras[c]] += b.n - tr
            ss[:, cameras[c]] += np.sum(b.r[:, :, c] ** 2, axis=1)
        expect -= m * b.n[:, None] * np.bincount(cameras, minlength=n_cam) / n_total
        lv = np.sqrt(ss / np.maximum(expect, 1e-9))
        lv[b.n == 0] = 0.0
        out.append(lv)
    return np.concatenate(out) if out else np.zeros((0, n_cam))


def _independent_terms(views, levels, cameras) -> tuple:
    """The kernel's weights' fit terms that do not depend on the kernel (module, first
    bullet): ``G[:, 0, 0]`` and ``h[:, 0]`` per coordinate, each view's
    level-normalized residuals Z (B, N, C) and which of its coordinates have a level."""
    C = len(cameras)
    g00, h0, zs = np.zeros(C), np.zeros(C), []
    start = 0
    for b in views:
        s = levels[start:start + len(b.n)][:, cameras]  # (B, C)
        start += len(b.n)
        ok = (s > 0).astype(float)
        Z = b.r / np.where(s > 0, s, 1.0)[:, None, :]
        g00 += np.sum(ok * (b.n[:, None] - 2 * np.trace(b.QIQ, axis1=2, axis2=3)
                            + np.sum(b.QIQ * b.QIQ, axis=(2, 3))), axis=0)
        h0 += np.sum(ok * np.sum(Z * Z, axis=1), axis=0)
        zs.append((Z, ok))
    return g00, h0, zs


def _fit_weights(views, terms, kernel, length: float):
    """Least-squares weights (b_c, g_c) of ``b I + g K`` per coordinate (module, first
    bullet) and the fit's objective (lower is better); ``terms``:
    :func:`_independent_terms`."""
    g00, h0, zs = terms
    C = len(g00)
    G = np.zeros((C, 2, 2))
    h = np.zeros((C, 2))
    G[:, 0, 0], h[:, 0] = g00, h0
    for b, (Z, ok) in zip(views, zs, strict=True):
        K = _masked(KERNELS[kernel](b.D / length), b.w)
        idx = np.arange(K.shape[1])
        K[:, idx, idx] = b.w
        KQ = K[:, None] @ b.Q  # (B, C, N, 6)
        QKQ = b.Q.transpose(0, 1, 3, 2) @ KQ
        # tr((I−P)A(I−P)B) = tr(AB) − 2 tr(QᵀABQ) + tr(QᵀAQ QᵀBQ), each coordinate's block
        # of P being Q_c Q_cᵀ (the cross-coordinate blocks of P are left out); QᵀKKQ = (KQ)ᵀKQ
        G[:, 0, 1] += np.sum(ok * (b.n[:, None] - 2 * np.trace(QKQ, axis1=2, axis2=3)
                                   + np.sum(b.QIQ * QKQ, axis=(2, 3))), axis=0)
        G[:, 1, 1] += np.sum(ok * (np.sum(K * K, axis=(1, 2))[:, None]
                                   - 2 * np.sum(KQ * KQ, axis=(2, 3))
                                   + np.sum(QKQ * QKQ, axis=(2, 3))), axis=0)
        h[:, 1] += np.sum(ok * np.sum(Z * (K @ Z), axis=1), axis=0)
    G[:, 1, 0] = G[:, 0, 1]
    weights = np.zeros((C, 2))
    objective = 0.0
    # the score test of independent noise: zᵀKz beyond its expectation under it, in units
    # of its standard deviation √(2 tr(X_K²)) (a Gaussian quadratic form)
    b0 = h[:, 0] / np.maximum(G[:, 0, 0], 1e-300)
    score = (h[:, 1] - b0 * G[:, 0, 1]) / np.sqrt(np.maximum(2 * G[:, 1, 1], 1e-300))
    for c in range(C):
        if score[c] < SIGNIFICANCE:  # no evidence of correlation: independent noise
            weights[c] = (max(b0[c], 0.0), 0.0)
            objective += weights[c] @ G[c] @ weights[c] - 2 * weights[c] @ h[c]
            continue
        try:
            bg = np.linalg.solve(G[c], h[c])
        except np.linalg.LinAlgError:
            bg = np.array([h[c, 0] / max(G[c, 0, 0], 1e-300), 0.0])
        if bg[1] < 0 or bg[0] < 0:  # on the boundary: the one-weight fit
            only = [h[c, 0] / max(G[c, 0, 0], 1e-300), 0.0]
            corr = [0.0, h[c, 1] / max(G[c, 1, 1], 1e-300)]
            cand = [np.maximum(x, 0.0) for x in (only, corr)]
            bg = min(cand, key=lambda x: x @ G[c] @ x - 2 * x @ h[c])
        weights[c] = bg
        objective += bg @ G[c] @ bg - 2 * bg @ h[c]
    return weights, objective


def estimate_noise(X: np.ndarray, mask: np.ndarray, r: np.ndarray, J: np.ndarray, m: int,
                   cameras=None) -> NoiseModel:
    """The :class:`NoiseModel` of residuals ``r`` (V, N, C) with Jacobian J (V, N, C, m + 6)
    of board points ``X`` (V, N, ≥2), fitted as the module says.

    Parameters
    ----------
    X : array, shape (V, N, 2 or 3)
        Board points (board frame).
    mask : bool array, shape (V, N)
        Observed corners.
    r : array, shape (V, N, C)
        Residuals (px) at the optimum.
    J : array, shape (V, N, C, m + 6)
        Their Jacobian: m shared parameters, then the view's pose.
    m : int
    cameras : int array, shape (C,), optional
        The camera of each coordinate (default: two coordinates per camera).
    """
    V, N, C = r.shape
    cameras = np.arange(C) // 2 if cameras is None else np.asarray(cameras, int)
    n_cam = int(cameras.max()) + 1
    spacing = board_spacing(X, mask)
    views = _views(X, mask, r, J, m)
    n_total = max(int(mask.sum()), 1)
    iid = _levels(views, lambda D, c: None, cameras, n_cam, m, n_total)
    terms = _independent_terms(views, iid, cameras)
    best = None
    for kernel in KERNELS:
        for t in LENGTHS:
            bg, obj = _fit_weights(views, terms, kernel, t * spacing)
            if best is None or obj < best[0]:
                best = (obj, kernel, t * spacing, bg)
    _, kernel, length, bg = best
    total = bg.sum(axis=1)
    weights = np.where(total > 0, bg[:, 1] / np.where(total > 0, total, 1.0), 0.0)
    model = NoiseModel(iid, weights, kernel, length, spacing, 0.0)
    model.levels = _levels(views, lambda D, c: model.correlation(D, c), cameras, n_cam, m,
                           n_total)
    dof = max(n_total * C - m - 6 * V, 1)
    model.pooled_sigma = float(np.sqrt(np.where(mask[..., None], r * r, 0.0).sum() / dof))
    return model


def meat_blocks(noise: NoiseModel, X: np.ndarray, mask: np.ndarray, J: np.ndarray, m: int,
                cameras=None, J_extra: np.ndarray | None = None) -> tuple:
    """``M = Σ_v J_vᵀ Σ_v J_v`` of eq. (1) by arrowhead blocks (px² × H's units).

    Parameters
    ----------
    J : array, shape (V, N, C, m + 6)
        Jacobian of the residuals (0 where masked).
    J_extra : array, shape (V, N, C, m + 6), optional
        The rows ``L`` of a second noise of the residuals, ``Lᵀ ε`` with ``ε`` of the
        corners' covariance ``Σ_v`` and independent of theirs (a rolling shutter's measured
        velocities, :meth:`calibration.rolling_shutter.RollingShutter.velocity_error_rows`):
        ``M`` takes ``L_vᵀ Σ_v L_v`` too.

    Returns
    -------
    MA (m, m), MB (V, m, 6), MC (V, 6, 6)
    """
    V, N, C, K = J.shape
    cameras = np.arange(C) // 2 if cameras is None else np.asarray(cameras, int)
    MA = np.zeros((m, m))
    MB = np.zeros((V, m, 6))
    MC = np.zeros((V, 6, 6))
    for sl in _batches(V, N):
        w = mask[sl].astype(float)
        D = _distances(X[sl], w)
        Mv = np.zeros((len(w), K, K))
        for c in range(C):
            R = _masked(noise.correlation(D, c), w)
            level2 = (noise.levels[sl, cameras[c]] ** 2)[:, None, None]
            Jc = J[sl][:, :, c, :] * w[..., None]  # (B, N, K)
            Mv += level2 * (Jc.transpose(0, 2, 1) @ (R @ Jc))
            if J_extra is not None:
                Lc = J_extra[sl][:, :, c, :] * w[..., None]
                Mv += level2 * (Lc.transpose(0, 2, 1) @ (R @ Lc))
        MA += Mv[:, :m, :m].sum(axis=0)
        MB[sl] = Mv[:, :m, m:]
        MC[sl] = Mv[:, m:, m:]
    return MA, MB, MC


def sandwich_propagated(normal: tuple, meat: tuple, a: np.ndarray, b: np.ndarray
                        ) -> np.ndarray:
    """Covariance ``g H⁻¹ M H⁻¹ gᵀ`` of quantities with Jacobian ``g = [a | b]``, eq. (1).

    With ``u = H⁻¹ gᵀ`` by blocks (``u_a = S⁻¹ eᵀ``, ``e = a − Σ_v b_v C_v⁻¹ B_vᵀ``,
    ``u_v = C_v⁻¹ (b_vᵀ − B_vᵀ u_a)``), ``uᵀ M u`` over M's arrowhead blocks, O(V) per
    quantity.  With ``M = σ² H`` it is ``σ² g H⁻¹ gᵀ``.

    Parameters
    ----------
    normal : (A (m, m), B (V, m, 6), C (V, 6, 6))
        H, for unit noise.
    meat : (MA, MB, MC)
        M of :func:`meat_blocks`.
    a : array, shape (N, k, m)
    b : array, shape (N, k, V, 6)

    Returns
    -------
    cov : array, shape (N, k, k)
    """
    A, B, C = normal
    MA, MB, MC = meat
    S_inv, C_inv, BC_v = arrowhead_inverse(A, B, C)  # names a singular block if there is one
    N, k, V = b.shape[0], b.shape[1], b.shape[2]
    m = A.shape[0]
    # Every sum over (v, i) as one matrix product on the (V·6) axis: BLAS, not einsum's loops
    # (a 64×48 map through 40 views: 0.63 s → a few tens of ms)
    b_flat = b.reshape(N * k, V * 6)
    BC = BC_v.transpose(1, 0, 2).reshape(m, V * 6)  # columns (v, j) of B_v C_v⁻¹
    e = a.reshape(N * k, m) - b_flat @ BC.T
    u_a = e @ S_inv  # rows are u_aᵀ, (N·k, m)
    # u_v = C_v⁻¹ (b_vᵀ − B_vᵀ u_a), rows: (b_v − u_aᵀ B_v) C_v⁻¹, per view
    r = (b_flat - u_a @ B.transpose(1, 0, 2).reshape(m, V * 6)).reshape(N * k, V, 6)
    u_p = np.matmul(r.transpose(1, 0, 2), C_inv).transpose(1, 0, 2).reshape(N * k, V * 6)
    u_pC = np.matmul(u_p.reshape(N * k, V, 6).transpose(1, 0, 2), MC)  # (V, N·k, 6)
    u_pC = u_pC.transpose(1, 0, 2).reshape(N, k, V * 6)
    u_a3, u_p3 = u_a.reshape(N, k, m), u_p.reshape(N, k, V * 6)
    cross = (u_a @ MB.transpose(1, 0, 2).reshape(m, V * 6)).reshape(N, k, V * 6) \
        @ u_p3.transpose(0, 2, 1)  # Σ_v u_aᵀ MB_v u_v
    cov = (u_a3 @ MA @ u_a3.transpose(0, 2, 1) + cross + cross.transpose(0, 2, 1)
           + u_pC @ u_p3.transpose(0, 2, 1))
    return 0.5 * (cov + cov.transpose(0, 2, 1))


def sandwich_covariance(normal: tuple, meat: tuple) -> tuple[np.ndarray, np.ndarray]:
    """``H⁻¹ M H⁻¹`` of eq. (1): the shared block and each pose's 1σ.

    Returns
    -------
    cov_shared : array, shape (m, m)
    std_pose : array, shape (V, 6)
    """
    A, B, C = normal
    m, V = A.shape[0], len(C)
    a = np.eye(m)[None]
    cov_shared = sandwich_propagated(normal, meat, a, np.zeros((1, m, V, 6)))[0]
    b = np.zeros((V, 6, V, 6))
    b[np.arange(V), :, np.arange(V), :] = np.eye(6)
    cov_pose = sandwich_propagated(normal, meat, np.zeros((V, 6, m)), b)
    std_pose = np.sqrt(np.maximum(np.diagonal(cov_pose, axis1=1, axis2=2), 0.0))
    return cov_shared, std_pose


@dataclass
class HonestCovariance:
    """What :func:`honest_covariance` found: ``cov`` (m, m) of the shared parameters,
    ``std_pose`` (V, 6), ``meat`` (MA, MB, MC) of eq. (1) and the ``noise`` model."""

    cov: np.ndarray
    std_pose: np.ndarray
    meat: tuple
    noise: NoiseModel


def dense_meat(meat: tuple) -> np.ndarray:
    """M of eq. (1) as one (m + 6V, m + 6V) matrix from its arrowhead blocks."""
    MA, MB, MC = meat
    m, V = MA.shape[0], len(MC)
    M = np.zeros((m + 6 * V, m + 6 * V))
    M[:m, :m] = MA
    for v in range(V):
        sl = slice(m + 6 * v, m + 6 * v + 6)
        M[:m, sl] = MB[v]
        M[sl, :m] = MB[v].T
        M[sl, sl] = MC[v]
    return M


def honest_covariance(X: np.ndarray, mask: np.ndarray, r: np.ndarray, J: np.ndarray,
                      normal: tuple, cameras=None, H_inv: np.ndarray | None = None,
                      J_extra: np.ndarray | None = None) -> HonestCovariance:
    """The covariance of a least-squares bundle's estimate under the noise of its residuals
    (per-view levels, correlated neighbours; the module's eqs. (1)–(3)).

    Parameters
    ----------
    X : array, shape (V, N, 2 or 3)
        Board points.
    mask : bool array, shape (V, N)
    r : array, shape (V, N, C)
        Residuals at the optimum.
    J : array, shape (V, N, C, m + 6)
        Their Jacobian (m shared parameters, then the view's pose).
    normal : (A, B, C)
        ``JᵀJ`` by blocks (:func:`calibration.refine.arrowhead_blocks`).
    cameras : int array, shape (C,), optional
        The camera of each coordinate (default two per camera).
    H_inv : array, shape (m + 6V, m + 6V), optional
        ``(JᵀJ)⁻¹`` computed densely (where the Schur complement of ``normal`` loses its
        digits): the sandwich is then taken with it.
    J_extra : array, shape (V, N, C, m + 6), optional
        A second noise's rows (:func:`meat_blocks`).
    """
    m = normal[0].shape[0]
    noise = estimate_noise(X, mask, r, J, m, cameras)
    meat = meat_blocks(noise, X, mask, J, m, cameras, J_extra)
    if H_inv is None:
        cov, std_pose = sandwich_covariance(normal, meat)
    else:
        full = H_inv @ dense_meat(meat) @ H_inv
        cov = full[:m, :m]
        std_pose = np.sqrt(np.maximum(np.diag(full)[m:], 0.0)).reshape(-1, 6)
    return HonestCovariance(cov, std_pose, meat, noise)


def bundle_covariance(problem, x: np.ndarray, normal: tuple,
                      H_inv: np.ndarray | None = None) -> HonestCovariance:
    """:func:`honest_covariance` of a :class:`calibration.refine.BundleProblem` (or any problem
    whose ``jacobian_rows(x)`` gives residuals (V, C, N) and Jacobian (V, K, C, N)) at ``x``,
    with the noise of its measured image velocities where it has them
    (``problem.velocity_error_rows(x, J)``, :mod:`calibration.rolling_shutter`'s eq. (5))."""
    r, J = problem.jacobian_rows(x)
    J = J.transpose(0, 3, 2, 1)
    rows = getattr(problem, "velocity_error_rows", None)
    return honest_covariance(problem.obs.X, problem.obs.mask, r.transpose(0, 2, 1), J,
                             normal, H_inv=H_inv, J_extra=None if rows is None else rows(x, J))


__all__ = ["HonestCovariance", "KERNELS", "LENGTHS", "NoiseModel", "board_spacing",
           "bundle_covariance", "dense_meat", "estimate_noise",
           "honest_covariance", "meat_blocks", "sandwich_covariance", "sandwich_propagated"]
