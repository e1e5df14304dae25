"""The rig's covariance read off its own residuals, view by view (no file I/O).

``σ² (JᵀJ)⁻¹`` takes every corner's error as independent noise of one size.  A moving
board breaks that: the detector finds a blurred corner where its blurred image puts it,
not where the board was at mid-exposure, an error that is smooth over the board
(a slightly wrong apparent pose, different in the two cameras: up to 0.018 px common to a
frame's corners on the hand-held bench's fast path, against 0.001 px for its 0.006 px
noise) and smooth in time (it follows the board's motion).  The board's own rows
cannot show it (:func:`rig.detection.interpolation.spatial_noise`), but the stereo
residuals do: one pose per view serves both cameras, so what the two cameras' errors
disagree on stays in the residuals — and it is exactly that which moves the rig.

To first order the shared parameters move by ``δx = Σ_v g_v`` with
``g_v = S⁻¹ Ĵ_vᵀ e_v`` (``Ĵ_v`` the view's rows with its pose eliminated, ``S`` the Schur
complement, :mod:`rig.stereo.stereo_response`).  With the residuals ``r_v`` for ``e_v``
and errors correlated between views close in time (the interpolation's shared frames, the
motion's smoothness), the covariance is the Newey–West sum with a Bartlett kernel over the
views' times ``t_v`` (frames)

    Cov(x) = V/(V − 1) Σ_{u,v} k(t_u − t_v) g_u g_vᵀ,   k(d) = max(0, 1 − |d|/D)

(Newey & West 1987, eq. (2); the triangle's Fourier transform is non-negative, so the sum is
positive semi-definite for any spacing of the views; :func:`residual_covariance`).  It
estimates the covariance whatever the errors' structure within a view, but from one
recording's ``V`` views only: it is combined with the model's covariance by the larger of
the two along every direction (:func:`with_residual_covariance`).

What it cannot see is an error common to all the views (absorbed by the parameters, it
leaves no residual): alone, on the hand-held bench's fast path with every pair kept, it
takes the baseline's error over its 1σ from RMS 1.59 to 1.2 only (6 seeds, a kernel two
views wide); the fastest views are left out too
(:func:`rig.detection.cross_interpolation.pair_cross`).
"""

from __future__ import annotations

import numpy as np

from calibration.refine import poses_eliminated
from calibration.stereo import StereoCalibrationResult
from rig.stereo.stereo_response import stereo_problem, with_covariance

__all__ = ["baseline_std", "residual_covariance", "view_influences",
           "with_residual_covariance"]


def view_influences(result: StereoCalibrationResult, object_points, left_points,
                    right_points, errors=None) -> np.ndarray:
    """``g_v`` (V, m): how far each view's residuals pull the shared parameters (module
    doc), in the order of ``result.covariance_names``.

    ``errors`` (V, 4, N), optional: the views' corner errors (observed − true; left u v,
    right u v, padded like :meth:`calibration.stereo.StereoProblem.jacobian_rows`) in place
    of the residuals: ``Σ_v g_v`` is then the first-order error of the shared parameters,
    view by view (against a synthetic rig's truth)."""
    problem, x = stereo_problem(result, object_points, left_points, right_points)
    _, A, B, C, _, _ = problem.normal_blocks(x)
    r, J = problem.jacobian_rows(x)  # (V, 4, N), (V, m + 6, 4, N); 0 where masked
    m = A.shape[0]
    S, Cinv, _ = poses_eliminated(A, B, C)
    Js = np.moveaxis(J[:, :m], 1, -1)  # (V, 4, N, m)
    Jp = np.moveaxis(J[:, m:], 1, -1)
    J_hat = Js - np.einsum("vcnp,vpq,vaq->vcna", Jp, Cinv, B)
    # residuals model − observed: the observed errors are −r (the sign drops in g gᵀ)
    e = -r if errors is None else np.asarray(errors, float)
    return np.linalg.solve(S, np.einsum("vcna,vcn->va", J_hat, e).T).T


def residual_covariance(g: np.ndarray, times, width: float) -> np.ndarray:
    """Newey–West covariance (m, m) of ``Σ_v g_v`` from the views' influences ``g`` (V, m)
    at ``times`` (V,) (frames; NaN: correlated with no other view), Bartlett kernel of
    half-width ``width`` frames (module doc)."""
    g = np.asarray(g, float)
    t = np.asarray(times, float)
    V = len(g)
    d = np.abs(t[:, None] - t[None, :])
    K = np.where(np.isfinite(d), np.maximum(0.0, 1.0 - d / float(width)), 0.0)
    np.fill_diagonal(K, 1.0)
    return (g.T @ K @ g) * V / max(V - 1.0, 1.0)


def with_residual_covariance(result: StereoCalibrationResult, object_points, left_points,
                             right_points, times, width: float):
    """``result`` with its covariance raised to the residuals' along every direction where
    that is larger (module doc).

    Returns
    -------
    (StereoCalibrationResult, dict)
        The result with ``covariance`` and ``std`` changed; and ``{"baseline_std_before",
        "baseline_std_after"}`` (m, the 1σ of |T|).
    """
    g = view_influences(result, object_points, left_points, right_points)
    cov_r = residual_covariance(g, times, width)
    cov = np.asarray(result.covariance, float)
    # in the model covariance's whitened frame, eigenvalues above 1 are where the residuals
    # say more: the larger of the two along every direction
    w, U = np.linalg.eigh(0.5 * (cov + cov.T))
    keep = w > 1e-12 * max(float(w.max()), 1e-300)
    Wh = U[:, keep] / np.sqrt(w[keep])
    lam, Q = np.linalg.eigh(Wh.T @ cov_r @ Wh)
    L = (U[:, keep] * np.sqrt(w[keep])) @ Q
    raised = cov + (L * np.maximum(lam - 1.0, 0.0)) @ L.T
    out = with_covariance(result, 0.5 * (raised + raised.T))
    info = {"baseline_std_before": baseline_std(cov, result.T),
            "baseline_std_after": baseline_std(out.covariance, result.T),
            "width_frames": float(width)}
    return out, info


def baseline_std(cov: np.ndarray, T) -> float:
    """The 1σ (m) of the baseline ``|T|`` from a rig's covariance (its last three rows and
    columns are ``T``'s, :attr:`calibration.stereo.StereoCalibrationResult.covariance`)."""
    T = np.asarray(T, float).reshape(3)
    u = T / np.linalg.norm(T)
    return float(np.sqrt(u @ np.asarray(cov, float)[-3:, -3:] @ u))
