"""The D-optimal view design (rig.detection.view_design) against closed forms: the information
of a stereo view against finite differences of OpenCV's projection, the eliminated pose
against the inverse of the full information, and the greedy order against a direct
evaluation of every candidate's weighted variances."""

from __future__ import annotations

import cv2
import numpy as np

from rig.detection.view_design import (
    N_INTRINSICS,
    a_optimal_order,
    scale_weights,
    stereo_view_information,
)

K_L = np.array([[820.0, 0, 330], [0, 815, 245], [0, 0, 1]])
K_R = np.array([[805.0, 0, 318], [0, 808, 236], [0, 0, 1]])
D_L = np.array([-0.21, 0.09, 0.001, -0.0008, 0.01])
D_R = np.array([-0.19, 0.07, -0.0005, 0.0006, 0.0])
R_E = np.array([0.01, -0.03, 0.004])   # the right camera in the left one's frame
T_E = np.array([-0.12, 0.002, 0.001])


def _board(rows=6, cols=9, square=0.03):
    xy = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2) * square
    return np.hstack([xy, np.zeros((len(xy), 1))])


def _projections(params, obj):
    """Left then right pixels of ``obj`` for ``(θ_l, θ_r, rvec_e, tvec_e, rvec, tvec)``."""
    th_l, th_r = params[:9], params[9:18]
    r_e, t_e, r, t = params[18:21], params[21:24], params[24:27], params[27:30]

    def k_d(th):
        return np.array([[th[0], 0, th[2]], [0, th[1], th[3]], [0, 0, 1]]), th[4:9]

    uv_l = cv2.projectPoints(obj, r, t, *k_d(th_l))[0].reshape(-1)
    r3, t3 = cv2.composeRT(r, t, r_e, t_e)[:2]
    uv_r = cv2.projectPoints(obj, r3, t3, *k_d(th_r))[0].reshape(-1)
    return np.concatenate([uv_l, uv_r])


def test_stereo_view_information_is_the_pose_eliminated_gauss_newton_information():
    obj = _board()
    rvec, tvec = np.array([0.35, -0.4, 0.1]), np.array([-0.12, -0.08, 0.6])
    uv_l = cv2.projectPoints(obj, rvec, tvec, K_L, D_L)[0].reshape(-1, 2)
    info = stereo_view_information((obj, obj), uv_l, ((K_L, D_L), (K_R, D_R)), R_E, T_E)
    assert info.shape == (2 * N_INTRINSICS + 6,) * 2
    # the full Jacobian by central differences of OpenCV's projection
    x0 = np.concatenate([K_L[[0, 1, 0, 1], [0, 1, 2, 2]], D_L, K_R[[0, 1, 0, 1], [0, 1, 2, 2]],
                         D_R, R_E, T_E, rvec, tvec])
    steps = 1e-6 * np.maximum(np.abs(x0), 1e-2)
    jac = np.stack([(_projections(x0 + e, obj) - _projections(x0 - e, obj)) / (2 * h)
                    for e, h in ((np.eye(30)[k] * steps[k], steps[k]) for k in range(30))],
                   axis=1)
    h_full = jac.T @ jac
    # eliminating the board's pose = the inverse of the marginal covariance's block
    expect = np.linalg.inv(np.linalg.inv(h_full)[:24, :24])
    scale = np.sqrt(np.outer(np.diag(expect), np.diag(expect)))
    assert np.abs((info - expect) / scale).max() < 1e-4


def test_greedy_order_takes_the_lowest_weighted_variance_each_step():
    rng = np.random.default_rng(5)
    V, P = 30, 24
    a = rng.normal(size=(V, 8, P)) * rng.uniform(0.1, 3.0, size=(V, 1, P))
    info = np.einsum("vkp,vkq->vpq", a, a)                    # rank-8 views
    w = scale_weights(K_L, K_R, T_E)
    assert np.count_nonzero(w) == 7 and w[0] == w[1] == 1 / 820.0 ** 2
    order = a_optimal_order(info, 10, w)
    ridge = np.diag(1e-6 * info.diagonal(axis1=1, axis2=2).mean(axis=0))
    total, free = ridge.copy(), list(range(V))
    for k in order:  # the same choice as the direct evaluation of every candidate
        costs = [np.diag(np.linalg.inv(total + info[v])) @ w for v in free]
        assert free[int(np.argmin(costs))] == k
        free.remove(k)
        total += info[k]
    assert len(set(order)) == 10
    # parameters in other units, x' = s x (information / s sᵀ, weights / s²): the same order
    s = rng.uniform(0.01, 100.0, P)
    assert np.array_equal(a_optimal_order(info / s[:, None] / s[None, :], 10, w / s ** 2),
                          order)
