"""Bouguet rectification against OpenCV's stereoRectify, initUndistortRectifyMap and
undistortPoints, and the vertical disparity of true correspondences."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.camera import CameraModel
from calibration.errors import InvalidInputError
from calibration.poses import rotation_from_rvec
from rig.stereo.rig import StereoRig
from tests.rig.stereo.conftest import SIZE, make_rig, points_in_view


@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_rectify_equals_opencv(rig, alpha):
    rect = rig.rectify(alpha=alpha)
    M1, D1 = rig.left.to_opencv()
    M2, D2 = rig.right.to_opencv()
    ref = cv2.stereoRectify(M1, D1, M2, D2, SIZE, rig.R, rig.T.reshape(3, 1),
                            flags=cv2.CALIB_ZERO_DISPARITY,
                            alpha=alpha)
    for got, want in zip((rect.R1, rect.R2, rect.P1, rect.P2, rect.Q), ref[:5], strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1, np.abs(want).max()))
    assert rect.P2[0, 3] == pytest.approx(-rect.P2[0, 0] * rig.baseline, rel=1e-12)
    for (mx, my), cam, R, P in ((rect.map_left, rig.left, rect.R1, rect.P1),
                                (rect.map_right, rig.right, rect.R2, rect.P2)):
        mx_ref, my_ref = cv2.initUndistortRectifyMap(*cam.to_opencv(), R, P, SIZE, cv2.CV_32FC1)
        np.testing.assert_array_equal(mx, mx_ref)
        np.testing.assert_array_equal(my, my_ref)


@pytest.mark.parametrize("vertical", [False, True])
def test_vertical_disparity_of_true_correspondences(vertical):
    rig = make_rig(vertical=vertical)
    X = points_in_view(rig, 1000, seed=5)
    ul, ur = rig.project(X)
    vd = rig.vertical_disparity(ul, ur)
    assert vd.dy.shape == (1000,)
    assert vd.max_abs < 1e-3 and vd.mean_abs <= vd.max_abs
    # A calibration error shows up: rotate the right camera by 1 mrad about the optical axis.
    bad = StereoRig(rig.left, rig.right, rotation_from_rvec([0, 0, 1e-3]) @ rig.R, rig.T)
    assert bad.vertical_disparity(ul, ur).max_abs > 0.05


def test_remap_tables_send_rectified_pixels_back_to_the_source(rig):
    """Bilinear lookup in the tables at the rectified location (computed by OpenCV's
    undistortPoints with R, P) returns the original pixel."""
    rect = rig.rectify(alpha=0.0)
    X = points_in_view(rig, 300, seed=6)
    for cam, uv, R, P, (mx, my) in ((rig.left, rig.project(X)[0], rect.R1, rect.P1,
                                     rect.map_left),
                                    (rig.right, rig.project(X)[1], rect.R2, rect.P2,
                                     rect.map_right)):
        M, D = cam.to_opencv()
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
        uv_rect = cv2.undistortPoints(uv.reshape(-1, 1, 2), M, D, R=R, P=P,
                                      criteria=criteria).reshape(-1, 2)
        keep = ((uv_rect[:, 0] > 1) & (uv_rect[:, 0] < SIZE[0] - 2)
                & (uv_rect[:, 1] > 1) & (uv_rect[:, 1] < SIZE[1] - 2))
        x, y = uv_rect[keep].T
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        fx, fy = x - x0, y - y0

        def bilinear(m, x0=x0, y0=y0, fx=fx, fy=fy):
            m = m.astype(float)
            return ((1 - fx) * (1 - fy) * m[y0, x0] + fx * (1 - fy) * m[y0, x0 + 1]
                    + (1 - fx) * fy * m[y0 + 1, x0] + fx * fy * m[y0 + 1, x0 + 1])

        src = np.c_[bilinear(mx), bilinear(my)]
        assert keep.sum() > 200
        assert np.max(np.abs(src - uv[keep])) < 0.01


def test_skew_cameras_get_their_own_tables():
    """OpenCV ignores the skew of K when distorting; the tables of a camera with skew come
    from the camera model, and agree with OpenCV's as the skew goes to 0."""
    rect0 = make_rig(skew_left=0.0).rectify()
    rect_tiny = make_rig(skew_left=1e-9).rectify()
    for a, b in zip(rect0.map_left, rect_tiny.map_left, strict=True):
        assert np.max(np.abs(a - b)) < 1e-3
    rig = make_rig(skew_left=3.0)
    rect = rig.rectify()
    X = points_in_view(rig, 200, seed=7)
    ul, ur = rig.project(X)
    assert rig.vertical_disparity(ul, ur, rect).max_abs < 1e-3
    # The table at the rectified pixel of a point returns its (skewed) source pixel.
    ul_rect, _ = rig.rectify_points(ul, ur, rect)
    i = np.round(ul_rect).astype(int)
    keep = (i[:, 0] > 0) & (i[:, 0] < SIZE[0]) & (i[:, 1] > 0) & (i[:, 1] < SIZE[1])
    ray = np.c_[i[keep], np.ones(keep.sum())] @ np.linalg.inv(rect.P1[:, :3] @ rect.R1).T
    want = rig.left.project(ray)
    got = np.c_[rect.map_left[0][i[keep, 1], i[keep, 0]], rect.map_left[1][i[keep, 1], i[keep, 0]]]
    assert np.max(np.abs(got - want)) < 1e-3


def test_rectify_needs_an_image_size(rig):
    cams = [CameraModel(c.fx, c.fy, c.cx, c.cy, c.dist) for c in (rig.left, rig.right)]
    with pytest.raises(InvalidInputError, match="image_size"):
        StereoRig(*cams, rig.R, rig.T).rectify()
