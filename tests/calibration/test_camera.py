"""The camera model against OpenCV (an independent implementation of the same equations)."""

import cv2
import numpy as np
import pytest

from calibration import CameraModel, InvalidInputError, project_views
from calibration.camera import distort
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
