"""A fisheye stereo pair downstream: calibrated from its corners, rectified into pinhole views
(as ``cv2.fisheye.stereoRectify``), triangulated within its predicted covariance."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration import CameraModel, calibrate_stereo
from rig.stereo.rectify import rectify, vertical_disparity
from rig.stereo.rig import StereoRig
from rig.stereo.triangulate import triangulate
from rig.synth.paper_sim import simulate_views

SIZE = (768, 576)
LEFT = CameraModel(300, 300.6, 380, 290, dist=(0.05, -0.01, 0.003, -0.001), image_size=SIZE,
                   lens="fisheye")
RIGHT = CameraModel(303, 302.5, 384, 286, dist=(0.04, -0.008, 0.002, -0.0008), image_size=SIZE,
                    lens="fisheye")
R_TRUE = cv2.Rodrigues(np.array([0.01, -0.03, 0.005]))[0]
T_TRUE = np.array([-0.12, 0.002, 0.001])


def _pair_views(n, noise, rng):
    """Board views seen fully by both cameras: objects, left and right pixels, and the
    points in the left camera frame (the truth)."""
    obj, left, rv, tv = simulate_views(LEFT, 2 * n, 0.0, rng)
    out = []
    for X, uv_l, r, t in zip(obj, left, rv, tv, strict=True):
        X_left = X @ cv2.Rodrigues(r)[0].T + t
        uv_r = RIGHT.project(X_left @ R_TRUE.T + T_TRUE)
        if uv_r.min() > 5 and (uv_r < np.array(SIZE) - 5).all():
            out.append((X, uv_l + rng.normal(0, noise, uv_l.shape),
                        uv_r + rng.normal(0, noise, uv_r.shape), X_left))
    assert len(out) >= n
    return (list(v) for v in zip(*out[:n], strict=True))


@pytest.fixture(scope="module")
def calibrated():
    obj, left, right, _ = _pair_views(12, 0.1, np.random.default_rng(41))
    res = calibrate_stereo(obj, left, right, SIZE, lens="fisheye")
    return StereoRig(res.left, res.right, res.R, res.T)


def test_fisheye_pair_rectifies_to_pinhole_views(calibrated):
    """Vertical disparity of exact corners ≤ 0.1 px; our rectified pixels match
    cv2.fisheye.initUndistortRectifyMap's tables (the remap of the same pixel)."""
    rect = rectify(calibrated, alpha=0.0)
    K1, D1 = calibrated.left.to_opencv()
    K2, D2 = calibrated.right.to_opencv()
    R1, R2, P1, P2, _ = cv2.fisheye.stereoRectify(
        K1, D1, K2, D2, SIZE, calibrated.R, calibrated.T.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY, newImageSize=SIZE, balance=0.0, fov_scale=1.0)
    np.testing.assert_allclose(rect.R1, R1, atol=1e-12)
    np.testing.assert_allclose(rect.P2, P2, atol=1e-9)
    obj, left, right, _ = _pair_views(4, 0.0, np.random.default_rng(42))
    vd = vertical_disparity(calibrated, np.concatenate(left), np.concatenate(right), rect)
    assert vd.max_abs <= 0.1
    # a rectified pixel of the map reads back the source pixel it was built from
    mx, my = rect.map_left
    h, w = my.shape
    v, u = np.mgrid[h // 4:3 * h // 4:37, w // 4:3 * w // 4:41]
    src = np.column_stack([mx[v, u].ravel(), my[v, u].ravel()]).astype(float)
    ray = calibrated.left.rays(src) @ rect.R1.T
    back = ray[:, :2] / ray[:, 2:3] * [rect.P1[0, 0], rect.P1[1, 1]] + rect.P1[:2, 2]
    assert np.abs(back - np.column_stack([u.ravel(), v.ravel()])).max() < 0.01


def test_fisheye_pair_triangulates_within_its_covariance(calibrated):
    rng = np.random.default_rng(43)
    obj, left, right, X_left = _pair_views(6, 0.0, rng)
    rig_true = StereoRig(LEFT, RIGHT, R_TRUE, T_TRUE)
    X_true = np.concatenate(X_left)
    sigma = 0.2
    uv_l = np.concatenate(left) + rng.normal(0, sigma, (len(X_true), 2))
    uv_r = np.concatenate(right) + rng.normal(0, sigma, (len(X_true), 2))
    tri = triangulate(rig_true, uv_l, uv_r, pixel_sigma=sigma)
    assert tri.converged.all() and tri.in_front.all()
    e = tri.X_left - X_true
    m2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(tri.cov_left), e)
    # Mahalanobis² of 3-D Gaussian errors is χ²(3): mean 3
    assert 2.5 < m2.mean() < 3.5
    # and the calibrated rig is as good as the truth at this noise
    tri_cal = triangulate(calibrated, uv_l, uv_r, pixel_sigma=sigma)
    assert np.median(np.linalg.norm(tri_cal.X_left - X_true, axis=1)) < 3 * np.median(
        np.linalg.norm(e, axis=1))
