"""The noise the interpolation shares between views, in a free-running rig's covariance.

The corners of a free-running pair are weighted sums of frames around its instant
(:mod:`rig.detection.cross_interpolation`: ``uv_v = Σ_f W_vf uv_f`` over each camera's own
frames, plus the other camera's mapped ones).  Views a few frames apart share frames, so
their noise is correlated, ``Cov(uv_v, uv_u) = σ² Σ_f W_vf W_uf`` per corner and
coordinate, where the refinement's covariance ``σ² (JᵀJ)⁻¹`` takes every view's noise as
its own.  To first order the shared parameters move by ``δx = S⁻¹ Σ_v Ĵ_vᵀ Δ_v`` for
errors ``Δ_v`` of the views' corners (``Ĵ_v = J_v − J_pose,v C_v⁻¹ B_vᵀ`` with the view's
pose eliminated, ``S`` the Schur complement, as in :mod:`rig.stereo.stereo_response`), so
the sandwich

    Cov(x) = Σ_{camera, coordinate, corner} M Mᵀ σ²,   M = Σ_v S⁻¹ Ĵ_vᵀ[row] W_v·

(``M`` is m × frames) replaces the part the views' independent noise contributes
(``Σ_v |W_v·|² S⁻¹ Ĵ_vᵀ Ĵ_v S⁻¹ σ²``): the difference is added to the covariance.  The
mapped frames' noise (averaged over the board by PnP) is left out.  ``σ`` is each camera's
detection noise (:func:`rig.detection.interpolation.spatial_noise`, from the board's rows).

A moving board's corners carry errors besides that noise, smooth over the board and in
time (motion blur, :mod:`rig.detection.cross_interpolation`), which no interpolation
averages out: :func:`with_interpolation_noise` then raises the covariance to what the
views' own residuals say wherever that is larger
(:func:`rig.stereo.residual_covariance.with_residual_covariance`, the views correlated over
``RESIDUAL_WIDTH`` frames: two windows that share a frame).
"""

from __future__ import annotations

import numpy as np

from calibration.refine import poses_eliminated
from calibration.stereo import StereoCalibrationResult
from rig.stereo.residual_covariance import baseline_std, with_residual_covariance
from rig.stereo.stereo_response import stereo_problem, with_covariance

__all__ = ["RESIDUAL_WIDTH", "interpolation_covariance", "with_interpolation_noise"]

#: Half-width (frames) of the residuals' kernel: two six-frame windows sharing a frame.
RESIDUAL_WIDTH = 12.0


def interpolation_covariance(result: StereoCalibrationResult, object_points, left_points,
                             right_points, ids, weights, noise_px) -> tuple:
    """``(correlated, independent)`` covariances (m, m) of the shared parameters (module doc).

    Parameters
    ----------
    result : StereoCalibrationResult
        Of these views.
    object_points, left_points, right_points : lists of arrays
        The views it was calibrated from, shapes (N_v, 3), (N_v, 2), (N_v, 2).
    ids : list of arrays, shape (N_v,)
        The views' corner ids (the same corner of two views shares its frames' noise).
    weights : list of ((frames (n,), w (n,)), (frames (n,), w (n,))) or None
        Per view, the left and the right own frames and their weights
        (:attr:`rig.detection.cross_interpolation.CrossPairs.weights`); None: a view of
        its own (no frame shared).
    noise_px : (float, float)
        The left and right cameras' detection noise σ (px per coordinate).
    """
    problem, x = stereo_problem(result, object_points, left_points, right_points)
    _, A, B, C, _, _ = problem.normal_blocks(x)
    _, J = problem.jacobian_rows(x)  # (V, m + 6, 4, N), 0 where masked
    m = A.shape[0]
    S, Cinv, _ = poses_eliminated(A, B, C)
    Sinv = np.linalg.inv(S)
    V = len(ids)
    # G[v, c, n] = S⁻¹ Ĵ_vᵀ at the view's row (coordinate c, slot n): (V, 4, N, m)
    Js = np.moveaxis(J[:, :m], 1, -1)
    Jp = np.moveaxis(J[:, m:], 1, -1)
    J_hat = Js - np.einsum("vcnp,vpq,vaq->vcna", Jp, Cinv, B)
    G = J_hat @ Sinv
    n_ids = 1 + max(int(np.max(i)) for i in ids if len(i))
    corr, indep = np.zeros((m, m)), np.zeros((m, m))
    for cam in (0, 1):
        frames = sorted({int(f) for w in weights if w is not None for f in w[cam][0]})
        col = {f: j for j, f in enumerate(frames)}
        W = np.zeros((V, len(frames)))
        for v, w in enumerate(weights):
            if w is not None:
                W[v, [col[int(f)] for f in w[cam][0]]] = w[cam][1]
        shared = W.any(axis=1)
        # a[i, v] = G of corner id i in view v (zero where the view lacks it)
        for c in (2 * cam, 2 * cam + 1):
            a = np.zeros((n_ids, V, m))
            for v in np.nonzero(shared)[0]:
                a[ids[v], v] = G[v, c, :len(ids[v])]
            M = np.einsum("ivm,vf->imf", a, W)
            corr += noise_px[cam] ** 2 * np.einsum("imf,inf->mn", M, M)
            indep += noise_px[cam] ** 2 * np.einsum("ivm,ivn,v->mn", a, a,
                                                    np.sum(W ** 2, axis=1))
    return corr, indep


def with_interpolation_noise(result: StereoCalibrationResult, object_points, left_points,
                             right_points, ids, weights, noise_px, residuals: bool = True):
    """``result`` with the interpolation's shared noise in its covariance (module doc), and
    (``residuals``) raised to what the views' residuals say where that is larger.

    Returns
    -------
    (StereoCalibrationResult, dict)
        The result with ``covariance`` and ``std`` changed; and ``{"rotation_deg": 1σ of
        the rotation before, "rotation_deg_after", "baseline_std_before",
        "baseline_std_after" (m, the 1σ of |T| before and after the residuals' part)}``.
    """
    corr, indep = interpolation_covariance(result, object_points, left_points, right_points,
                                           ids, weights, noise_px)
    cov = np.asarray(result.covariance) + corr - indep
    # the difference can be negative along some directions; never below the correlated part
    w, U = np.linalg.eigh(0.5 * (cov + cov.T))
    cov = (U * np.maximum(w, 0.0)) @ U.T
    widened = with_covariance(result, cov)
    # the views' times: the mean of their left own frames (NaN: a view of its own)
    times = [float(np.mean(wv[0][0])) if wv is not None and len(wv[0][0]) else np.nan
             for wv in weights]
    if residuals:
        widened, raised = with_residual_covariance(widened, object_points, left_points,
                                                   right_points, times, RESIDUAL_WIDTH)
    else:
        sd = baseline_std(widened.covariance, result.T)
        raised = {"baseline_std_before": sd, "baseline_std_after": sd}
    info = {"rotation_deg": float(np.degrees(np.linalg.norm(result.std["rvec"]))),
            "rotation_deg_after": float(np.degrees(np.linalg.norm(widened.std["rvec"]))),
            "baseline_std_before": raised["baseline_std_before"],
            "baseline_std_after": raised["baseline_std_after"]}
    return widened, info
