"""Views chosen for the precision of a stereo calibration: a greedy A-optimal design.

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
stand-in model.  :func:`a_optimal_order` adds, one at a time, the view that most lowers a
weighted sum of those variances (A-optimality), by default (:func:`scale_weights`) the
squared relative σ of both cameras' focal lengths and of the baseline: the scale of what the
rig triangulates.  Unlike a spread over coverage measures, which ignores what each view
adds to the others, it takes a view for what it adds.  Measured on
``tests/bench/bench_long_recording.py`` (seeds 0 and 1, 40 views of about 550 candidates):
σ of fx 0.253 and 0.262 px, of the baseline 10.5 and 11.3 µm, against 0.299 / 0.299 px and
10.7 / 12.2 µm for the D-optimal design (``log det`` of the whole information) and 0.335 /
0.357 px, 12.9 / 13.6 µm for the farthest-point spread of ROS's coverage measures.

Pixels, metres (any unit: the information of ``θ`` does not depend on it), OpenCV's
conventions for ``K``, ``dist``, ``rvec``/``tvec``.  Here in :mod:`rig`, not in
:mod:`calibration`: it weighs views with OpenCV's model as a stand-in, and
:mod:`calibration` is numpy and scipy alone.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["N_INTRINSICS", "a_optimal_order", "camera_view_information", "camera_weights",
           "scale_weights", "stereo_view_information"]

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
    return _pose_eliminated(jac, P)


def _pose_eliminated(jac: np.ndarray, P: int) -> np.ndarray:
    """The Schur complement of the last 6 columns' (the board's pose) in ``jacᵀ jac``:
    the information of the first ``P`` parameters with the pose eliminated (module doc)."""
    h = jac.T @ jac
    a, b, c = h[:P, :P], h[:P, P:], h[P:, P:]
    return a - b @ np.linalg.solve(c + 1e-12 * np.trace(c) * np.eye(6), b.T)


def camera_view_information(object_points: np.ndarray, image_points: np.ndarray,
                            camera: tuple) -> np.ndarray:
    """Information of one view of one camera about its intrinsics ``θ`` (module doc), the
    board's pose eliminated: :func:`stereo_view_information` for a single camera.

    Parameters
    ----------
    object_points : array, shape (N, 3)
        The board's corners seen (board frame).
    image_points : array, shape (N, 2)
        Their pixels (rough ones do, for the board's pose).
    camera : (K, dist)
        ``K`` (3, 3), ``dist`` ``(k1, k2, p1, p2, k3)``.

    Returns
    -------
    array, shape (9, 9)
        Over ``θ``, per unit pixel variance; zeros when the board's pose cannot be found.
    """
    K, d = camera
    obj = np.ascontiguousarray(object_points, dtype=np.float64).reshape(-1, 1, 3)
    ok, r, t = cv2.solvePnP(obj, np.ascontiguousarray(image_points, np.float64)
                            .reshape(-1, 1, 2), K, d)
    if not ok:
        return np.zeros((N_INTRINSICS, N_INTRINSICS))
    _, j = cv2.projectPoints(obj, r, t, K, d)
    jac = np.hstack([j[:, 6:6 + N_INTRINSICS], j[:, :6]])  # θ, then the pose
    return _pose_eliminated(jac, N_INTRINSICS)


def a_optimal_order(information: np.ndarray, n: int, weights: np.ndarray) -> np.ndarray:
    """Greedy A-optimal order of views (module doc).

    Each step takes the view that leaves the smallest ``Σ_j w_j [(A + I_v)⁻¹]_jj``, ``A``
    the information of the views taken (with a ridge of a millionth of the mean view's, so
    that it is invertible before enough views are in).

    Parameters
    ----------
    information : array, shape (V, P, P)
        Each view's information (:func:`stereo_view_information`).
    n : int
        How many to order.
    weights : array, shape (P,)
        ``w_j ≥ 0``: the parameters whose variances are summed (zero: not).  Scaling a
        parameter by ``s`` and its weight by ``1 / s²`` leaves the order unchanged.

    Returns
    -------
    order : array of int, shape (min(V, n),)
        View indices, in the order chosen; ties go to the lower index.
    """
    info = np.asarray(information, dtype=np.float64)
    V, P = info.shape[:2]
    n = min(int(n), V)
    w = np.asarray(weights, dtype=np.float64)
    sel = np.nonzero(w)[0]
    unit = np.eye(P)[:, sel]  # the weighted parameters' columns of the covariance
    total = np.diag(1e-6 * np.maximum(np.einsum("vpp->p", info) / max(V, 1), 1e-300))
    free = np.ones(V, bool)
    order: list[int] = []
    for _ in range(n):
        cols = np.linalg.solve(total[None] + info, unit[None])   # (V, P, k)
        cost = (cols[:, sel, np.arange(len(sel))] * w[sel]).sum(axis=1)
        cost[~free] = np.inf
        k = int(np.argmin(cost))
        order.append(k)
        free[k] = False
        total = total + info[k]
    return np.asarray(order, dtype=int)


def scale_weights(K_left: np.ndarray, K_right: np.ndarray, tvec_right_left: np.ndarray
                  ) -> np.ndarray:
    """The weights of :func:`a_optimal_order` over :func:`stereo_view_information`'s
    parameters for the scale of what the rig triangulates: the focal lengths ``fx, fy`` of
    both cameras over ``f²`` and the translation over ``|t|²`` (the sum of their squared
    relative σ), shape (24,)."""
    w = np.zeros(2 * N_INTRINSICS + 6)
    w[0:2] = 1.0 / K_left[0, 0] ** 2
    w[N_INTRINSICS:N_INTRINSICS + 2] = 1.0 / K_right[0, 0] ** 2
    w[-3:] = 1.0 / float(np.sum(np.square(tvec_right_left)))
    return w


def camera_weights(K: np.ndarray) -> np.ndarray:
    """The weights of :func:`a_optimal_order` over :func:`camera_view_information`'s
    parameters for one camera: its focal lengths and its principal point ``fx, fy, cx, cy``
    over ``f²`` (their squared σ relative to the focal length: the scale of the camera's
    rays and where its axis lies, both of which a single camera's user needs), shape (9,)."""
    w = np.zeros(N_INTRINSICS)
    w[0:4] = 1.0 / K[0, 0] ** 2
    return w
