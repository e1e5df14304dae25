"""The camera model against OpenCV (an independent implementation of the same equations)."""

import cv2
import numpy as np
import pytest

from calibration import CameraModel, InvalidInputError, project_views
from calibration.camera import projection_rows
from calibration.lenses import (
    DISTORT_SCRATCH,
    UNDISTORT_SCRATCH,
    distort,
    distortion_into,
    undistort_into,
)
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.synth.paper_sim import PAPER_CAMERA, WIDE_CAMERA

CAMS = {
    "paper": CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002),
                         image_size=(768, 576)),
    "wide": WIDE_CAMERA,
}


def _board(rng, n=60):
    X = rng.uniform(-0.2, 0.2, (n, 3))
    X[:, 2] = 0.0
    return X


@pytest.mark.parametrize("name", list(CAMS))
def test_projection_matches_opencv(name):
    cam = CAMS[name]
    rng = np.random.default_rng(1)
    X = _board(rng)
    rv, tv = np.array([0.3, -0.2, 0.1]), np.array([0.02, -0.01, 0.9])
    K, d = cam.to_opencv()
    uv_cv, J_cv = cv2.projectPoints(X, rv, tv, K, d)
    np.testing.assert_allclose(cam.project_points(X, rv, tv), uv_cv[:, 0], atol=1e-9)
    # analytic Jacobian against OpenCV's (columns: rvec, tvec, fx, fy, cx, cy, k1 k2 p1 p2 k3)
    _, J_intr, J_pose, _ = project_views(cam.params, rv[None], tv[None], X[None], jacobian=True)
    J_cv = J_cv.reshape(len(X), 2, -1)
    np.testing.assert_allclose(J_pose[0], J_cv[:, :, :6], atol=1e-8, rtol=1e-9)
    np.testing.assert_allclose(J_intr[0][:, :, [0, 1, 2, 3]], J_cv[:, :, 6:10], atol=1e-10)
    np.testing.assert_allclose(J_intr[0][:, :, 5:9], J_cv[:, :, 10:14], atol=1e-8, rtol=1e-9)


def test_skew_jacobian_by_central_differences():
    cam = PAPER_CAMERA  # γ = 0.1
    rng = np.random.default_rng(2)
    X = _board(rng)[None]
    rv, tv = np.array([[0.1, 0.4, -0.2]]), np.array([[0.0, 0.05, 0.7]])
    _, J_intr, J_pose, _ = project_views(cam.params, rv, tv, X, jacobian=True)
    x0 = np.concatenate([cam.params, rv[0], tv[0]])
    eps = 1e-6
    for k in range(15):
        xp, xm = x0.copy(), x0.copy()
        xp[k] += eps
        xm[k] -= eps
        up, _ = project_views(xp[:9], xp[None, 9:12], xp[None, 12:], X)
        um, _ = project_views(xm[:9], xm[None, 9:12], xm[None, 12:], X)
        num = (up - um)[0] / (2 * eps)
        ana = J_intr[0][..., k] if k < 9 else J_pose[0][..., k - 9]
        np.testing.assert_allclose(ana, num, atol=2e-6 * max(1.0, np.abs(num).max()))


def test_opencv_conversion_is_exact():
    cam = PAPER_CAMERA
    K, d = cam.to_opencv()
    assert d.shape == (5,) and d[4] == 0.0
    back = CameraModel.from_opencv(K, d, cam.image_size)
    assert np.array_equal(back.params, cam.params)
    assert back.image_size == cam.image_size
    with pytest.raises(InvalidInputError, match="beyond"):
        CameraModel.from_opencv(K, [0.1, 0.0, 0.0, 0.0, 0.05])


@pytest.mark.parametrize("name", list(CAMS))
def test_undistort_inverts_projection_over_the_whole_image(name):
    cam = CAMS[name]
    w, h = cam.image_size
    uu, vv = np.meshgrid(np.linspace(0, w - 1, 97), np.linspace(0, h - 1, 73))
    uv = np.stack([uu, vv], axis=-1)  # (73, 97, 2): broadcasting over leading dimensions
    xy = cam.undistort_normalized(uv)
    back = cam.pixels_from_distorted(distort(xy, cam.dist))
    assert np.abs(back - uv).max() < 1e-6
    # and OpenCV agrees where its fixed-count iteration has converged (the paper camera)
    if name == "paper":
        K, d = cam.to_opencv()
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
        xy_cv = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, d, None, None, criteria=crit)
        np.testing.assert_allclose(xy.reshape(-1, 2), xy_cv[:, 0], atol=1e-8)


def test_rotation_round_trip_and_nan_rejected():
    rng = np.random.default_rng(3)
    r = rng.normal(size=(50, 3))
    r *= (rng.uniform(0, np.pi - 1e-3, 50) / np.linalg.norm(r, axis=1))[:, None]
    R = rotation_from_rvec(r)
    np.testing.assert_allclose(R, np.array([cv2.Rodrigues(v)[0] for v in r]), atol=1e-12)
    np.testing.assert_allclose(rvec_from_rotation(R), r, atol=1e-9)
    with pytest.raises(InvalidInputError, match="NaN"):
        PAPER_CAMERA.project(np.array([[0.0, np.nan, 1.0]]))


# -- the one distortion kernel --------------------------------------------------------------


def _normalized_points(rng, n=400, extent=0.6):
    return rng.uniform(-extent, extent, (n, 2))


@pytest.mark.parametrize("name", list(CAMS))
def test_distortion_kernel_matches_opencv_and_finite_differences(name):
    """distortion_into against OpenCV's projectPoints with K = I (u = x_d), its coefficient
    derivatives against OpenCV's Jacobian, ∂x_d/∂(x, y) against central differences."""
    dist = CAMS[name].dist
    rng = np.random.default_rng(5)
    xy = _normalized_points(rng)
    n = len(xy)
    scratch = np.empty((DISTORT_SCRATCH, n))
    d_dist = np.empty((2, 4, n))
    xd, yd, d00, d01, d10, d11 = distortion_into(xy[:, 0].copy(), xy[:, 1].copy(), dist,
                                                 scratch, derivatives=True, d_dist=d_dist)
    X = np.c_[xy, np.ones(n)]
    uv_cv, J_cv = cv2.projectPoints(X, np.zeros(3), np.zeros(3), np.eye(3),
                                    np.r_[dist, 0.0])
    np.testing.assert_allclose(np.c_[xd, yd], uv_cv[:, 0], atol=1e-14)
    J_cv = J_cv.reshape(n, 2, -1)[:, :, 10:14]  # k1 k2 p1 p2
    np.testing.assert_allclose(np.moveaxis(d_dist, -1, 0), J_cv, atol=1e-12)
    eps = 1e-7
    for k, (dx_col, dy_col) in enumerate(((d00, d10), (d01, d11))):
        step = np.zeros(2)
        step[k] = eps
        num = (distort(xy + step, dist) - distort(xy - step, dist)) / (2 * eps)
        np.testing.assert_allclose(dx_col, num[:, 0], atol=1e-7)
        np.testing.assert_allclose(dy_col, num[:, 1], atol=1e-7)
    # the broadcasting wrapper returns the same numbers, (..., 2, 2) and (..., 2, 4)
    out, d_xy, d_k = distort(xy.reshape(20, 20, 2), dist, jacobian=True)
    np.testing.assert_array_equal(out.reshape(n, 2), np.c_[xd, yd])
    np.testing.assert_array_equal(d_xy.reshape(n, 2, 2)[:, 1, 0], d10)
    np.testing.assert_array_equal(d_k.reshape(n, 2, 4), np.moveaxis(d_dist, -1, 0))


def test_undistort_into_reports_its_residual():
    """Newton's inverse against OpenCV's undistortPoints; the residual it returns says
    whether it converged."""
    cam = CAMS["wide"]
    rng = np.random.default_rng(6)
    xy_d = distort(_normalized_points(rng, extent=0.5), cam.dist)
    n = len(xy_d)
    rows = np.ascontiguousarray(xy_d.T)
    x, y = rows[0].copy(), rows[1].copy()
    scratch = np.empty((UNDISTORT_SCRATCH, n))
    res = undistort_into(rows[0], rows[1], cam.dist, x, y, scratch, 50, tol=1e-13)
    assert res < 1e-13
    np.testing.assert_allclose(distort(np.c_[x, y], cam.dist), xy_d, atol=1e-13)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    xy_cv = cv2.undistortPoints(xy_d.reshape(-1, 1, 2), np.eye(3), np.r_[cam.dist, 0.0],
                                criteria=crit)[:, 0]
    np.testing.assert_allclose(np.c_[x, y], xy_cv, atol=1e-9)
    x, y = rows[0].copy(), rows[1].copy()
    assert undistort_into(rows[0], rows[1], cam.dist, x, y, scratch, 1, tol=1e-13) > 1e-6


def test_projection_rows_hold_the_free_columns_of_the_full_jacobian():
    cam = PAPER_CAMERA
    rng = np.random.default_rng(7)
    X = np.stack([_board(rng), _board(rng)])
    rv = np.array([[0.1, 0.4, -0.2], [-0.3, 0.1, 0.2]])
    tv = np.array([[0.0, 0.05, 0.7], [0.02, -0.03, 0.9]])
    uv, X_cam, J = projection_rows(cam.params, rv, tv, X, jacobian=True)
    uv_pv, J_intr, J_pose, X_cam_pv = project_views(cam.params, rv, tv, X, jacobian=True)
    # the residual-only projection is bitwise the one of the Jacobian path (the solvers
    # reuse either for the other)
    uv_only, _ = projection_rows(cam.params, rv, tv, X)
    np.testing.assert_array_equal(uv_only, uv)
    np.testing.assert_array_equal(uv_pv, uv.transpose(0, 2, 1))
    np.testing.assert_allclose(X_cam_pv, X @ np.swapaxes(rotation_from_rvec(rv), 1, 2)
                               + tv[:, None], atol=1e-15)
    for free in ([1, 1, 1, 1, 0, 0, 0, 0, 0], [1, 1, 1, 1, 0, 1, 1, 1, 1],
                 [0, 0, 0, 0, 1, 0, 1, 0, 1]):
        free = np.array(free, dtype=bool)
        _, _, J_free = projection_rows(cam.params, rv, tv, X, jacobian=True, free=free)
        m = int(free.sum())
        np.testing.assert_array_equal(J_free[:, :m], J[:, :9][:, free])
        np.testing.assert_array_equal(J_free[:, m:], J[:, 9:])
    np.testing.assert_array_equal(J_intr, J[:, :9].transpose(0, 3, 2, 1))
    np.testing.assert_array_equal(J_pose, J[:, 9:].transpose(0, 3, 2, 1))
