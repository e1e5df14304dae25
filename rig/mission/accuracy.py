"""Predicted accuracy of the tool tip: first-order propagation of the rig's, the
registration's and the arm's uncertainties to the tip's position error (base frame).

Sources, each independent of the others:

- triangulation: the 3×3 covariance of a point in the left camera frame
  (``StereoRig.triangulate``), rotated into the base frame, ``R Σ Rᵀ``;
- registration: the 9×9 covariance of (rotation perturbation δθ, translation δt, marker
  offset) of :func:`guidance.register_rig_to_base`, with ``X_base = exp([δθ]) R p + t + δt``,
  so ``∂X_base/∂(δθ, δt) = [−[R p]×, I]``;
- the arm's repeatability: joint angles settle within ``σ_q`` (rad, 1σ, independent per
  joint) of the reported ones, ``J_v diag(σ_q²) J_vᵀ`` with ``J_v`` the tool tip's linear
  Jacobian (base frame).

Open loop the tip goes to ``R p_target + t``: every source counts.  Closed loop the rig
measures the gap from the tool marker to the target (:mod:`rig.mission.closed_loop`): both
triangulations count, the registration only through its rotation acting on the lever from
the marker to the tip, ``−[l]× δθ`` with ``l = R_base_tool p_tool_marker``, and the
repeatability of the last settle.  Metres in, covariances in m².
"""

from __future__ import annotations

import numpy as np

from calibration.poses import skew_matrix as skew


def registration_point_covariance(cov_reg: np.ndarray, R_base_cam: np.ndarray,
                                  p_cam: np.ndarray) -> np.ndarray:
    """Covariance (3, 3, m²) of ``R p_cam + t`` from the registration's (9, 9) covariance
    (rotation, translation, marker) for a point ``p_cam`` (3,) of the camera frame."""
    J = np.hstack([-skew(R_base_cam @ p_cam), np.eye(3)])
    return J @ cov_reg[:6, :6] @ J.T


def repeatability_covariance(robot, q: np.ndarray, sigma_q: float) -> np.ndarray:
    """Covariance (3, 3, m²) of the tool tip from joint angles that settle with 1σ
    ``sigma_q`` (rad) about ``q`` (6,); ``robot`` a ``guidance.Puma560`` with its tool."""
    Jv = robot.jacobian(q)[:3]
    return sigma_q**2 * Jv @ Jv.T


def open_loop_tip_covariance(R_base_cam, cov_target_cam, cov_reg, p_target_cam,
                             cov_arm) -> np.ndarray:
    """Covariance (3, 3, m²) of the tip's error after the open-loop move to the target
    triangulated at ``p_target_cam`` (3,) with covariance ``cov_target_cam`` (3, 3);
    ``cov_arm`` from :func:`repeatability_covariance`."""
    return (R_base_cam @ cov_target_cam @ R_base_cam.T
            + registration_point_covariance(cov_reg, R_base_cam, p_target_cam) + cov_arm)


def closed_loop_tip_covariance(R_base_cam, cov_target_cam, cov_marker_cam, cov_reg,
                               lever_base, cov_arm) -> np.ndarray:
    """Covariance (3, 3, m²) of the tip's error after the closed loop: the gap measured
    from the tool marker (covariance ``cov_marker_cam``) to the target, the registration's
    rotation on the lever ``lever_base`` (3,) = ``R_base_tool p_tool_marker`` (m), and
    the last settle's ``cov_arm``."""
    L = skew(np.asarray(lever_base, float))
    return (R_base_cam @ (cov_target_cam + cov_marker_cam) @ R_base_cam.T
            + L @ cov_reg[:3, :3] @ L.T + cov_arm)


def sigma_summary(cov: np.ndarray) -> dict:
    """``{"xyz": 1σ per base axis (mm), "norm": √tr Σ (mm), the RMS of the error's norm}``."""
    return {"xyz": (1000 * np.sqrt(np.diag(cov))).tolist(),
            "norm": 1000 * float(np.sqrt(np.trace(cov)))}


def pixel_sigma_from_residuals(reprojection_rms, n_saddles) -> float:
    """1σ of the corner noise (px per coordinate) pooled from triangulation residuals.

    Each saddle is triangulated from 4 coordinates with 3 unknowns: its squared residual
    norm has expectation σ² (1 degree of freedom).  ``reprojection_rms`` (K,) are the RMS
    residual norms over the saddles and both images of K sheets (as
    ``TriangulatedTarget.reprojection_error``), ``n_saddles`` (K,) their saddle counts; the
    sum of squared norms of a sheet is ``2 n rms²``.
    """
    rms = np.asarray(reprojection_rms, float)
    n = np.asarray(n_saddles, float)
    return float(np.sqrt(np.sum(2 * n * rms**2) / np.sum(n)))
