"""How the calibration's own uncertainty moves a triangulated point.

A point triangulated from two pixels carries two errors: the pixels' noise (the
triangulation's ``pixel_sigma² (JᵀJ)⁻¹``, :mod:`rig.stereo.triangulate`) and the rig's
calibration error (its intrinsics, distortion and ``T_right_left`` are estimates), common to
every point the rig triangulates.  The second is, to first order,

    Σ_cal = G Σ_θ Gᵀ,   G = ∂X_left / ∂θ                                         (1)

with ``Σ_θ`` the calibration's covariance of its free parameters (``rig.uncertainty``'s
``covariance`` over ``covariance_names``: ``left.fx`` …, ``right.fx`` …, ``rvec.x`` …,
``T.z``; :func:`calibration.calibrate_stereo`, honest under the corners' own noise,
:mod:`calibration.noise_model`) and G by central differences of the triangulation, the
pixels held.  Because the error is common, the difference of two points (the closed loop's
gap from the tool marker to the target) carries ``(G_a − G_b) Σ_θ (G_a − G_b)ᵀ``: what both
points share cancels.

Conventions as :mod:`rig.stereo.triangulate`: ``X_right = R X_left + T``, ``R = R(rvec)``;
points in the left camera frame, metres; pixels.
"""

from __future__ import annotations

import numpy as np

from calibration.camera import CameraModel, intrinsic_names
from calibration.poses import rotation_from_rvec, rvec_from_rotation

#: Central-difference step of each parameter, in units of its own 1σ (the triangulation is
#: smooth on that scale; the truncation error is (step)² relative).
STEP_SIGMAS = 1e-2

__all__ = ["STEP_SIGMAS", "calibration_jacobians", "gap_calibration_covariance",
           "point_calibration_covariance", "rig_parameter_covariance"]


def rig_parameter_covariance(rig) -> tuple[list, np.ndarray] | None:
    """``(names, Σ_θ)`` of a rig's calibration (``rig.uncertainty``), or None when its file
    carries no covariance (a rig built by hand, or written before one was kept)."""
    unc = getattr(rig, "uncertainty", None) or {}
    names, cov = unc.get("covariance_names"), unc.get("covariance")
    if not names or cov is None:
        return None
    cov = np.asarray(cov, float)
    if cov.shape != (len(names), len(names)) or not np.all(np.isfinite(cov)):
        return None
    return list(names), cov


def _perturbed(rig, name: str, delta: float):
    """A copy of ``rig`` with parameter ``name`` moved by ``delta``."""
    from rig.stereo.rig import StereoRig

    side, key = name.split(".")
    left, right, R, T = rig.left, rig.right, np.asarray(rig.R, float), np.asarray(rig.T, float)
    if side in ("left", "right"):
        cam = left if side == "left" else right
        p = np.array(cam.params, float)
        p[intrinsic_names(cam.lens).index(key)] += delta
        moved = CameraModel.from_params(p, image_size=cam.image_size, lens=cam.lens)
        left, right = (moved, right) if side == "left" else (left, moved)
    elif side == "rvec":
        r = rvec_from_rotation(R)
        r["xyz".index(key)] += delta
        R = rotation_from_rvec(r)
    else:
        T = T.copy()
        T["xyz".index(key)] += delta
    return StereoRig(left, right, R, T)


def calibration_jacobians(rig, uv_left, uv_right, names: list, sigmas: np.ndarray
                          ) -> np.ndarray:
    """``G = ∂X_left/∂θ`` of eq. (1) at each pair of pixels, shape (N, 3, p).

    Parameters
    ----------
    rig : StereoRig
    uv_left, uv_right : array, shape (N, 2)
    names : list of str
        The parameters θ (``left.fx`` …, ``rvec.x`` …, ``T.x`` …).
    sigmas : array, shape (p,)
        Their 1σ, which scales each difference step (:data:`STEP_SIGMAS`).
    """
    uv_left = np.asarray(uv_left, float).reshape(-1, 2)
    uv_right = np.asarray(uv_right, float).reshape(-1, 2)
    G = np.zeros((len(uv_left), 3, len(names)))
    for k, (name, s) in enumerate(zip(names, sigmas, strict=True)):
        h = STEP_SIGMAS * s if s > 0 else 0.0
        if h == 0.0:
            continue
        plus = _perturbed(rig, name, h).triangulate(uv_left, uv_right, pixel_sigma=1.0)
        minus = _perturbed(rig, name, -h).triangulate(uv_left, uv_right, pixel_sigma=1.0)
        G[:, :, k] = (plus.X_left - minus.X_left) / (2 * h)
    return G


def point_calibration_covariance(rig, uv_left, uv_right) -> tuple[np.ndarray, np.ndarray]:
    """``Σ_cal`` of eq. (1) of each point (N, 3, 3; m²) and its G (N, 3, p); zeros (and p = 0)
    when the rig carries no calibration covariance."""
    n = len(np.asarray(uv_left).reshape(-1, 2))
    got = rig_parameter_covariance(rig)
    if got is None:
        return np.zeros((n, 3, 3)), np.zeros((n, 3, 0))
    names, cov = got
    G = calibration_jacobians(rig, uv_left, uv_right, names,
                              np.sqrt(np.maximum(np.diag(cov), 0.0)))
    return G @ cov @ G.transpose(0, 2, 1), G


def gap_calibration_covariance(rig, G_a: np.ndarray, G_b: np.ndarray) -> np.ndarray:
    """Calibration covariance (3, 3; m²) of the difference of two points triangulated by
    ``rig`` with Jacobians ``G_a``, ``G_b`` (3, p) of eq. (1): the shared error cancels."""
    got = rig_parameter_covariance(rig)
    if got is None or G_a.shape[-1] == 0:
        return np.zeros((3, 3))
    D = np.asarray(G_a) - np.asarray(G_b)
    return D @ got[1] @ D.T
