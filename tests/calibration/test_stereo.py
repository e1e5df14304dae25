"""calibrate_stereo against a synthetic rig's ground truth and cv2.stereoCalibrate."""

import cv2
import numpy as np
import pytest

from calibration import CameraModel, TooFewViewsError, calibrate_stereo
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from calibration.stereo import average_rotation
from rig.synth.paper_sim import chessboard_points, random_camera_board_poses

LEFT = CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=(768, 576))
RIGHT = CameraModel(845, 798, 390, 284, dist=(0.18, 0.09, -0.0008, 0.0015),
                    image_size=(768, 576))
R_TRUE = rotation_from_rvec(np.deg2rad([0.5, -1.5, 0.3]))
T_TRUE = np.array([-0.12, 0.001, 0.002])


def stereo_views(n, noise, seed):
    rng = np.random.default_rng(seed)
    X = chessboard_points(9, 6, 0.04)
    obj, ul, ur = [], [], []
    while len(obj) < n:
        rv, tv = random_camera_board_poses(LEFT, X, 1, rng, tilt_deg=(15, 50))
        X_left = X @ rotation_from_rvec(rv[0]).T + tv[0]
        a = LEFT.project(X_left)
        b = RIGHT.project(X_left @ R_TRUE.T + T_TRUE)
        if (b < 5).any() or (b[:, 0] > 763).any() or (b[:, 1] > 571).any():
            continue
        obj.append(X)
        ul.append(a + rng.normal(0, noise, a.shape))
        ur.append(b + rng.normal(0, noise, b.shape))
    return obj, ul, ur


def test_noiseless_rig_is_recovered():
    obj, ul, ur = stereo_views(8, 0.0, 1)
    res = calibrate_stereo(obj, ul, ur, (768, 576))
    np.testing.assert_allclose(res.left.params, LEFT.params, atol=1e-6)
    np.testing.assert_allclose(res.right.params, RIGHT.params, atol=1e-6)
    np.testing.assert_allclose(res.R, R_TRUE, atol=1e-10)
    np.testing.assert_allclose(res.T, T_TRUE, atol=1e-10)
    assert res.rms < 1e-6 and res.epipolar["max"] < 1e-5
    # E and F satisfy the epipolar constraint on the true undistorted correspondences
    xl = np.column_stack([LEFT.undistort_normalized(ul[0]), np.ones(len(ul[0]))])
    xr = np.column_stack([RIGHT.undistort_normalized(ur[0]), np.ones(len(ur[0]))])
    assert np.abs(np.einsum("ni,ij,nj->n", xr, res.E, xl)).max() < 1e-10


def test_matches_opencv_stereo_calibrate_on_identical_corners():
    obj, ul, ur = stereo_views(15, 0.3, 2)
    res = calibrate_stereo(obj, ul, ur, (768, 576))
    f32 = [np.asarray(u, np.float32) for u in ul], [np.asarray(u, np.float32) for u in ur]
    K1, D1 = res.mono_left.camera.to_opencv()
    K2, D2 = res.mono_right.camera.to_opencv()
    rms_cv, *_ = cv2.stereoCalibrate(
        [o.astype(np.float32) for o in obj], f32[0], f32[1], K1, D1, K2, D2, (768, 576),
        flags=cv2.CALIB_FIX_K3 | cv2.CALIB_USE_INTRINSIC_GUESS,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 300, 1e-14))
    # OpenCV's rms is √(Σ‖r‖² / (2 N)) over both images: ours is the same quantity
    assert res.rms <= rms_cv * 1.0001
    assert abs(res.baseline - 0.12) < 4 * np.linalg.norm(res.std["T"])


def test_reported_sigma_covers_the_truth():
    obj, ul, ur = stereo_views(20, 0.3, 3)
    res = calibrate_stereo(obj, ul, ur, (768, 576))
    z_T = (res.T - T_TRUE) / res.std["T"]
    z_r = rvec_from_rotation(res.R @ R_TRUE.T) / res.std["rvec"]
    assert np.all(np.abs(z_T) < 4) and np.all(np.abs(z_r) < 4)
    assert res.per_view_rms.shape == (20, 2)
    assert "baseline" in res.summary()


def test_rotation_average_ignores_an_outlier_view():
    rng = np.random.default_rng(4)
    R0 = rotation_from_rvec(np.array([0.1, -0.2, 0.05]))
    Rs = np.array([R0 @ rotation_from_rvec(rng.normal(0, 1e-3, 3)) for _ in range(9)]
                  + [R0 @ rotation_from_rvec(np.array([0.5, 0.0, 0.0]))])
    err = np.linalg.norm(rvec_from_rotation(average_rotation(Rs) @ R0.T))
    assert err < 2e-3  # the outlier (0.5 rad) would pull a plain mean by ~0.05 rad


def test_too_few_views():
    obj, ul, ur = stereo_views(2, 0.0, 5)
    with pytest.raises(TooFewViewsError, match="at least 3 views"):
        calibrate_stereo(obj, ul, ur, (768, 576))
