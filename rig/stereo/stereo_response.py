"""The joint stereo refinement at its optimum, for linear responses (no file I/O).

:func:`stereo_problem` rebuilds a :class:`calibration.stereo.StereoProblem` and its
parameter vector from a result and its views; :func:`solve_arrowhead` solves its arrowhead
normal matrix (shared parameters, then one pose per view) for a right-hand side — how the
parameters move, to first order, when the observations do
(:mod:`rig.stereo.offset_covariance`, :mod:`rig.stereo.interpolation_covariance`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from calibration.board_warp import BoardWarp, warp_basis
from calibration.calibrate import free_parameters
from calibration.refine import Observations, poses_eliminated
from calibration.stereo import StereoCalibrationResult, StereoProblem

__all__ = ["solve_arrowhead", "stereo_problem", "with_covariance"]


def stereo_problem(result: StereoCalibrationResult, object_points, left_points, right_points):
    """``(StereoProblem, x)``: the joint refinement of ``result`` over these views at its
    optimum (its rejected corners masked, its board warp's parameters included)."""
    obs = Observations.from_lists([np.asarray(X, float) for X in object_points],
                                  [np.asarray(u, float) for u in left_points])
    uv_r = Observations.from_lists([np.asarray(X, float) for X in object_points],
                                   [np.asarray(u, float) for u in right_points]).uv
    for rej in result.mono_left.rejected + result.mono_right.rejected:
        obs.mask[rej.view, rej.index] = False
    lens = result.left.lens
    free = free_parameters(result.model, lens)
    # the calibration's board warp, over its own extent: the covariance covers its parameters
    bw = result.board_warp
    warp = None if bw is None else BoardWarp(bw.extent, warp_basis(obs.X, bw.extent))
    problem = StereoProblem(obs, uv_r, result.left.params, result.right.params, free, free,
                            lens, warp=warp)
    x = problem.pack(result.left.params, result.right.params, result.rvec,
                     np.asarray(result.T, float).reshape(3), result.rvecs, result.tvecs,
                     None if bw is None else bw.coefficients)
    return problem, x


def solve_arrowhead(blocks, d_i, d_p):
    """``H⁻¹ d`` of the arrowhead normal matrix: (shared part (m,), pose parts (V, 6))."""
    A, B, C = blocks
    S, Cinv, BC = poses_eliminated(A, B, C)
    rhs = d_i - np.einsum("vab,vb->a", BC, d_p)
    dd = np.sqrt(np.maximum(np.diag(S), 1e-300))  # Jacobi scaling, as the covariance's
    x_i = np.linalg.solve(S / np.outer(dd, dd), rhs / dd) / dd
    x_p = np.einsum("vab,vb->va", Cinv, d_p - np.einsum("vab,a->vb", B, x_i))
    return x_i, x_p


def with_covariance(result: StereoCalibrationResult, cov: np.ndarray) -> StereoCalibrationResult:
    """``result`` with the covariance ``cov`` (m, m) of its shared parameters and the 1σ
    (``std``: every named parameter, ``rvec``, ``T``) read off it."""
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std = dict(result.std)
    for k, name in enumerate(list(result.covariance_names)[:-6]):
        std[name] = float(sd[k])
    std["rvec"], std["T"] = sd[-6:-3].copy(), sd[-3:].copy()
    return dataclasses.replace(result, covariance=cov, std=std)
