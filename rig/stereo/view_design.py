"""Views chosen for the precision of a stereo calibration: a greedy D-optimal design.

The parameters are both cameras' intrinsics ``θ = (fx, fy, cx, cy, k1, k2, p1, p2, k3)``
(OpenCV's 5-coefficient model, a stand-in for the one calibrated later: the design needs the
views' geometry, not the exact model) and the rig's extrinsics (the right camera's
``rvec, tvec`` in the left one's frame).  A view's information about them is the
Gauss–Newton information of its corners in both images (unit pixel noise) with the board's
pose in that view eliminated, the Schur complement

    I_v = Jθᵀ Jθ − Jθᵀ Jp (Jpᵀ Jp)⁻¹ Jpᵀ Jθ

(``Jθ``, ``Jp``: the Jacobians of the corners' projections with respect to the parameters and
to the board's pose, from ``cv2.projectPoints`` and, through the rig, ``cv2.composeRT``).
Views are independent, so their informations add, and a set's covariance of the parameters
is ``(Σ I_v)⁻¹`` times the pixel noise's variance: the σ that the calibration reports, to the
stand-in model.  :func:`d_optimal_order` adds, one at a time, the view that most increases
``log det(A + I_v)`` (D-optimality; ``log det`` is monotone and submodular, so the greedy
set's gain is within ``1 − 1/e`` of the best set's).  Unlike a spread over coverage
measures, the chosen set changes little when candidates are added or taken away: a view is
taken for what it adds to the others.

Pixels, metres (any unit: the information of ``θ`` does not depend on it), OpenCV's
conventions for ``K``, ``dist``, ``rvec``/``tvec``.  Here in :mod:`rig`, not in
:mod:`calibration`: it weighs views with OpenCV's model as a stand-in, and
:mod:`calibration` is numpy and scipy alone.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["N_INTRINSICS", "d_optimal_order", "stereo_view_information"]

#: Intrinsics of the stand-in model: fx, fy, cx, cy and OpenCV's k1, k2, p1, p2, k3.
N_INTRINSICS = 9


def stereo_view_information(object_points: tuple, image_points_left: np.ndarray,
                            cameras: tuple, rvec_right_left: np.ndarray,
                            tvec_right_left: np.ndarray) -> np.ndarray:
    """Information of one stereo view about both cameras' intrinsics and the rig's
    extrinsics, the board's pose eliminated (module doc).

    Parameters
    ----------
    object_points : (array (N_l, 3), array (N_r, 3))
        The board's corners (board frame) seen in the left and the right image.
    image_points_left : array, shape (N_l, 2)
        The left ones' pixels, for the board's pose (rough ones do: the information
        depends on the geometry only, the right pixels follow from the pose and the rig).
    cameras : ((K, dist), (K, dist))
        Left and right: ``K`` (3, 3), ``dist`` ``(k1, k2, p1, p2, k3)``.
    rvec_right_left, tvec_right_left : array, shape (3,)
        The right camera's pose in the left one's frame, ``X_right = R X_left + t``.

    Returns
    -------
    array, shape (24, 24)
        Over ``(θ_left, θ_right, rvec, tvec)`` (``θ``: module doc), per unit pixel
        variance; zeros when the board's pose cannot be found.
    """
    (obj_l, obj_r), uv_l = object_points, image_points_left
    (K_l, d_l), (K_r, d_r) = cameras
    obj_l = np.ascontiguousarray(obj_l, dtype=np.float64).reshape(-1, 1, 3)
    obj_r = np.ascontiguousarray(obj_r, dtype=np.float64).reshape(-1, 1, 3)
    ok, r1, t1 = cv2.solvePnP(obj_l, np.ascontiguousarray(uv_l, np.float64).reshape(-1, 1, 2),
                              K_l, d_l)
    if not ok:
        return np.zeros((2 * N_INTRINSICS + 6, 2 * N_INTRINSICS + 6))
    _, j_l = cv2.projectPoints(obj_l, r1, t1, K_l, d_l)
    # the board in the right camera: X_right = R_e (R_1 X + t_1) + t_e, and its derivatives
    r3, t3, *d = cv2.composeRT(r1, t1, np.asarray(rvec_right_left, np.float64).reshape(3, 1),
                               np.asarray(tvec_right_left, np.float64).reshape(3, 1))
    dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = d
    _, j_r = cv2.projectPoints(obj_r, r3, t3, K_r, d_r)
    d_pose = np.block([[dr3dr1, dr3dt1], [dt3dr1, dt3dt1]])   # ∂(r3, t3)/∂(r1, t1)
    d_ext = np.block([[dr3dr2, dr3dt2], [dt3dr2, dt3dt2]])    # ∂(r3, t3)/∂(r_e, t_e)
    P, n_l = 2 * N_INTRINSICS + 6, len(j_l)
    jac = np.zeros((n_l + len(j_r), P + 6))  # θ_left, θ_right, extrinsics, then the pose
    jac[:n_l, :N_INTRINSICS] = j_l[:, 6:6 + N_INTRINSICS]
    jac[:n_l, P:] = j_l[:, :6]
    jac[n_l:, N_INTRINSICS:2 * N_INTRINSICS] = j_r[:, 6:6 + N_INTRINSICS]
    jac[n_l:, 2 * N_INTRINSICS:P] = j_r[:, :6] @ d_ext
    jac[n_l:, P:] = j_r[:, :6] @ d_pose
    h = jac.T @ jac
    a, b, c = h[:P, :P], h[:P, P:], h[P:, P:]
    return a - b @ np.linalg.solve(c + 1e-12 * np.trace(c) * np.eye(6), b.T)


def d_optimal_order(information: np.ndarray, n: int) -> np.ndarray:
    """Greedy D-optimal order of views (module doc).

    Parameters
    ----------
    information : array, shape (V, C, P, P)
        Each view's information (:func:`view_information`) about each of ``C`` cameras'
        ``P`` parameters.
    n : int
        How many to order.

    Returns
    -------
    order : array of int, shape (min(V, n),)
        View indices, in the order chosen; ties go to the lower index.
    """
    info = np.asarray(information, dtype=np.float64)
    V, C, P = info.shape[:3]
    n = min(int(n), V)
    # A ridge of a millionth of the mean view's information, so that log det is finite
    # before P views are in (it scales every parameter alike: the order does not depend on
    # the parameters' units)
    diag = np.einsum("vcpp->cp", info) / max(V, 1)
    total = np.stack([np.diag(1e-6 * np.maximum(d, 1e-300)) for d in diag])  # (C, P, P)
    free = np.ones(V, bool)
    order: list[int] = []
    for _ in range(n):
        chol = np.linalg.cholesky(total)  # (C, P, P)
        # log det(A + I_v) − log det(A) = log det(1 + L⁻¹ I_v L⁻ᵀ), for every view at once
        li = np.linalg.solve(chol[None], info)                      # L⁻¹ I_v
        m = np.linalg.solve(chol[None], np.swapaxes(li, -1, -2))   # L⁻¹ (L⁻¹ I_v)ᵀ
        gain = np.linalg.slogdet(np.eye(P) + m)[1].sum(axis=1)     # (V,)
        gain[~free] = -np.inf
        k = int(np.argmax(gain))
        order.append(k)
        free[k] = False
        total = total + info[k]
    return np.asarray(order, dtype=int)
