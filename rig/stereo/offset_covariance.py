"""The time offset's own uncertainty in a free-running rig's covariance (no file I/O).

The right corners of a free-running pair are interpolated at ``t + δ̂``
(:mod:`rig.detection.interpolation`); an error ``e`` of the estimated offset moves every
one of them by ``v e`` (``v`` the corner's velocity, px/s) — one error shared by all the
corners of all the views, which the residuals cannot show and the covariance
``σ² (JᵀJ)⁻¹`` of the joint refinement leaves out.  To first order (Gauss–Newton at the
optimum) the rig's parameters move by ``g e`` with

    g = −(JᵀJ)⁻¹ Jᵀ ∂r/∂δ,    ∂r/∂δ = −v,

(for pairs at the midpoint between the cameras' frames both cameras' corners move, by
``−v_left/2`` and ``+v_right/2``; at the left frames' instants the right ones alone), so
the offset's variance adds ``σ_δ² g gᵀ`` to the covariance of the shared parameters
(both cameras' intrinsics, ``rvec`` and ``T`` of ``T_right_left``).  ``JᵀJ`` is eliminated
by the pose blocks as the refinement's own covariance is (:mod:`calibration.refine`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.refine import Observations
from calibration.stereo import StereoCalibrationResult
from rig.stereo.interpolation_covariance import with_interpolation_noise
from rig.stereo.stereo_response import solve_arrowhead, stereo_problem, with_covariance

__all__ = ["StereoOffset", "offset_from_stereo", "offset_gradient", "widened_for_offset",
           "with_offset_uncertainty"]


def _offset_column(result, object_points, left_points, right_points, velocity_right,
                   velocity_left):
    """``(problem, x, Jᵀc (shared), Jᵀc (poses), c, blocks)`` at the optimum, ``c = ∂r/∂δ``
    (V, N, 4): minus the corners' shifts per second of offset error (``r`` = model −
    observed), zero where masked."""
    problem, x = stereo_problem(result, object_points, left_points, right_points)
    _, A, B, C, g_i, g_p = problem.normal_blocks(x)
    objs = [np.asarray(X, float) for X in object_points]
    V_r = Observations.from_lists(objs, [np.asarray(v, float) for v in velocity_right]).uv
    V_l = (np.zeros_like(V_r) if velocity_left is None else
           Observations.from_lists(objs, [np.asarray(v, float) for v in velocity_left]).uv)
    # the corners as a 1 s offset error moves them: Jᵀr is linear in them, and the
    # difference of the two gradients is Jᵀ ∂r/∂δ (the Jacobian does not depend on them)
    uv_l0, uv_r0 = problem.obs.uv, problem.uv_r
    problem.uv_r, problem.obs.uv = uv_r0 + V_r, uv_l0 + V_l
    _, _, _, _, h_i, h_p = problem.normal_blocks(x)
    problem.uv_r, problem.obs.uv = uv_r0, uv_l0
    c = -np.concatenate([V_l, V_r], axis=-1) * problem.obs.mask[..., None]
    return problem, x, h_i - g_i, h_p - g_p, c, (A, B, C)


def offset_gradient(result: StereoCalibrationResult, object_points, left_points,
                    right_points, velocity_right, velocity_left=None) -> np.ndarray:
    """``g = ∂x/∂δ`` of the shared parameters (module doc), per second of offset.

    The observed corners move by ``velocity_left`` and ``velocity_right`` per second of
    offset error (the pair's shifts, :class:`rig.detection.interpolation.Interpolation`).

    Parameters
    ----------
    result : StereoCalibrationResult
        Of these views (:func:`calibration.calibrate_stereo`).
    object_points, left_points, right_points : lists of arrays, shapes (N_i, 3), (N_i, 2)
        The views it was calibrated from.
    velocity_right : list of arrays, shape (N_i, 2)
        How far the right corners move per second of offset error (px/s; their velocities
        when interpolated at ``t + δ``).
    velocity_left : list of arrays, shape (N_i, 2), optional
        The left corners' (interpolated at an instant that depends on δ too); default none.

    Returns
    -------
    g : array, shape (m,)
        In the order of ``result.covariance_names``.
    """
    _, _, d_i, d_p, _, blocks = _offset_column(result, object_points, left_points,
                                               right_points, velocity_right, velocity_left)
    return -solve_arrowhead(blocks, d_i, d_p)[0]


@dataclass
class StereoOffset:
    """Result of :func:`offset_from_stereo`.

    Attributes
    ----------
    step : float
        The Gauss–Newton step of the offset (s) from the calibration's residuals.
    std : float
        Its 1σ (s): the formal one and the halves' in quadrature.
    formal : float
        ``σ / √(cᵀ P c)`` (s), ``P`` projecting out what the rig absorbs.
    halves : float
        Half the difference of the steps the two halves of the views (alternate) read (s).
    """

    step: float
    std: float
    formal: float
    halves: float


def offset_from_stereo(result: StereoCalibrationResult, object_points, left_points,
                       right_points, velocity_right, velocity_left=None) -> StereoOffset:
    """The time offset's correction read off a stereo calibration's residuals.

    With the offset as one more parameter of the joint refinement (its column
    ``c = ∂r/∂δ``, minus the corners' shifts), the Gauss–Newton step at the optimum of the
    others is ``Δδ = −cᵀ r / (cᵀ P c)`` with ``P = I − J (JᵀJ)⁻¹ Jᵀ`` (``Jᵀ r = 0`` there),
    and its variance ``σ² / (cᵀ P c)``: what the disparities say about the offset that the
    rig's parameters cannot explain away.  That formal σ counts the corners' noise alone;
    the steps of the two halves of the views are compared too, and half their difference
    added in quadrature.  Cameras 7.4 frames apart put a hundredth of a
    frame of offset error into ~0.1° of rotation, far more than the board's motion pins it
    (:func:`rig.stereo.sync.estimate_offset`), so this step refines it.

    Parameters
    ----------
    As :func:`offset_gradient`.
    """
    problem, x, d_i, d_p, c, blocks = _offset_column(result, object_points, left_points,
                                                     right_points, velocity_right,
                                                     velocity_left)
    res_l, res_r = problem.residual_grids(x)  # observed − model
    mask = problem.obs.mask[..., None]
    r = -np.concatenate([res_l, res_r], axis=-1) * mask
    x_i, x_p = solve_arrowhead(blocks, d_i, d_p)
    # P c = c − J H⁻¹ Jᵀc, J·u by a finite difference of the model along u = H⁻¹ Jᵀc
    u = np.concatenate([x_i, x_p.reshape(-1)])
    eps = 1e-6 / max(float(np.max(np.abs(u))), 1e-300)
    moved_l, moved_r = problem.residual_grids(x + eps * u)
    Ju = -np.concatenate([moved_l - res_l, moved_r - res_r], axis=-1) / eps * mask
    Pc = c - Ju
    per_view_cPc = np.sum(c * Pc, axis=(1, 2))
    per_view_cr = np.sum(c * r, axis=(1, 2))
    cPc = float(per_view_cPc.sum())
    if not cPc > 0:
        return StereoOffset(0.0, np.inf, np.inf, np.nan)
    step = -float(per_view_cr.sum()) / cPc
    formal = float(result.sigma) / np.sqrt(cPc)
    # the two halves of the views (alternate) each read their own step: their difference
    # shows what the formal σ leaves out (interpolation biases shared within a view)
    halves = [-per_view_cr[h::2].sum() / per_view_cPc[h::2].sum()
              if per_view_cPc[h::2].sum() > 0 else step for h in (0, 1)]
    spread = 0.5 * abs(halves[0] - halves[1])
    return StereoOffset(step, float(np.hypot(formal, spread)), formal, spread)

def with_offset_uncertainty(result: StereoCalibrationResult, object_points, left_points,
                            right_points, velocity_right, offset_std: float,
                            velocity_left=None):
    """``result`` with ``σ_δ² g gᵀ`` added to its covariance and its 1σ (module doc).

    Returns
    -------
    (StereoCalibrationResult, dict)
        The result with ``covariance`` and ``std`` (every shared parameter, ``rvec``, ``T``)
        widened; and what the offset added: ``{"offset_std_s", "rotation_deg"
        (1σ of the rotation from the offset alone, the norm of rvec's), "T" (3,)}``.
    """
    g = offset_gradient(result, object_points, left_points, right_points, velocity_right,
                        velocity_left)
    add = offset_std ** 2 * np.outer(g, g)
    widened = with_covariance(result, np.asarray(result.covariance) + add)
    names = list(result.covariance_names)
    g_sd = offset_std * np.abs(g)
    added = {"offset_std_s": float(offset_std),
             "rotation_deg": float(np.degrees(np.linalg.norm(g_sd[-6:-3]))),
             "T": g_sd[-3:].tolist(),
             **{name: float(v) for name, v in zip(names[:-6], g_sd[:-6], strict=True)}}
    return widened, added


def widened_for_offset(stereo: StereoCalibrationResult, det) -> StereoCalibrationResult:
    """``stereo`` widened by the offset's σ when ``det`` (StereoDetections) was put in time by
    an estimated offset (``det.offset_shifts`` and ``det.sync["std_s"] > 0``), and by the
    noise the interpolation shares between views when its pairs were interpolated from both
    cameras' frames (``det.interp_weights``,
    :func:`rig.stereo.interpolation_covariance.with_interpolation_noise`); else as is.

    Adds ``offset_adds`` (what :func:`with_offset_uncertainty` returns) and
    ``interpolation_adds`` to ``det.sync`` and a clause to its text.
    """
    std_s = float((det.sync or {}).get("std_s") or 0.0)
    shifts = getattr(det, "offset_shifts", None)
    views = det.views
    if shifts and std_s > 0:
        stereo, added = with_offset_uncertainty(
            stereo, [v.object_points for v in views], [v.left for v in views],
            [v.right for v in views], [shifts[v.frame][1] for v in views], std_s,
            [shifts[v.frame][0] for v in views])
        det.sync["offset_adds"] = added
        det.sync["text"] += (f"; the offset's σ adds {added['rotation_deg']:.4f}° to the "
                             f"rotation's 1σ, {1e3 * float(np.linalg.norm(added['T'])):.3g} "
                             "mm to T's (in the covariance)")
    weights = getattr(det, "interp_weights", None)
    noise = [(det.sync or {}).get(k) for k in ("noise_px_left", "noise_px")]
    if weights and all(n is not None and n > 0 for n in noise):
        stereo, added = with_interpolation_noise(
            stereo, [v.object_points for v in views], [v.left for v in views],
            [v.right for v in views], [v.ids for v in views],
            [weights.get(v.frame) for v in views], noise)
        det.sync["interpolation_adds"] = added
        det.sync["text"] += (f"; the frames the interpolated views share take the "
                             f"rotation's 1σ from {added['rotation_deg']:.4f}° to "
                             f"{added['rotation_deg_after']:.4f}°, the views' residuals "
                             f"the baseline's from {1e3 * added['baseline_std_before']:.3g} to "
                             f"{1e3 * added['baseline_std_after']:.3g} mm")
    return stereo
