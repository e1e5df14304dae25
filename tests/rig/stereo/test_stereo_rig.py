"""StereoRig against independent truths: synthetic rigs with known geometry, closed forms,
OpenCV's reference implementations and a general-purpose least-squares solver."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares

from calibration.camera import CameraModel
from calibration.errors import InvalidInputError
from calibration.poses import rotation_from_rvec
from rig.stereo.rig import StereoRig

SIZE = (640, 480)


def make_rig(skew_left: float = 0.0, vertical: bool = False) -> StereoRig:
    left = CameraModel(800.0, 790.0, 330.0, 245.0, dist=(-0.25, 0.08, 0.001, -0.0008),
                       skew=skew_left, image_size=SIZE)
    right = CameraModel(810.0, 805.0, 315.0, 235.0, dist=(-0.22, 0.06, -0.0005, 0.0007),
                        image_size=SIZE)
    R = rotation_from_rvec([0.01, -0.05, 0.003])
    T = np.array([0.002, -0.12, 0.001]) if vertical else np.array([-0.12, 0.002, 0.001])
    return StereoRig(left, right, R, T)


def points_in_view(rig: StereoRig, n: int, z_range=(0.5, 2.0), seed: int = 0) -> np.ndarray:
    """Random left-frame points at depths z_range seen inside both images (margin 20 px)."""
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o) for o in out) < n:
        z = rng.uniform(*z_range, 4 * n)
        X = np.c_[rng.uniform(-0.4, 0.4, 4 * n) * z, rng.uniform(-0.3, 0.3, 4 * n) * z, z]
        ul, ur = rig.project(X)
        inside = np.ones(len(X), bool)
        for uv in (ul, ur):
            inside &= (uv[:, 0] > 20) & (uv[:, 0] < SIZE[0] - 20)
            inside &= (uv[:, 1] > 20) & (uv[:, 1] < SIZE[1] - 20)
        out.append(X[inside])
    return np.concatenate(out)[:n]


@pytest.fixture(scope="module")
def rig() -> StereoRig:
    return make_rig()


# -- geometry -----------------------------------------------------------------------------


def test_transforms_and_baseline(rig):
    X = points_in_view(rig, 10)
    Xh = np.c_[X, np.ones(len(X))]
    np.testing.assert_allclose((Xh @ rig.T_right_left.T)[:, :3], X @ rig.R.T + rig.T)
    np.testing.assert_allclose(rig.T_left_right @ rig.T_right_left, np.eye(4), atol=1e-15)
    assert rig.baseline == pytest.approx(np.sqrt(0.12**2 + 0.002**2 + 0.001**2), rel=1e-15)


@pytest.mark.parametrize("skew", [0.0, 2.5])
def test_epipolar_constraint_and_closed_form_F(skew):
    rig = make_rig(skew_left=skew)
    X = points_in_view(rig, 200, seed=1)
    X_right = X @ rig.R.T + rig.T
    x_l = X / X[:, 2:3]
    x_r = X_right / X_right[:, 2:3]
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", x_r, rig.E, x_l), 0.0, atol=1e-15)
    # Ideal pixels with each camera's K (incl. skew).
    u_l = x_l @ rig.left.K.T
    u_r = x_r @ rig.right.K.T
    F = rig.F
    # Distance of u_r to the epipolar line F u_l, in pixels.
    lines = u_l @ F.T
    d = np.einsum("ni,ni->n", u_r, lines) / np.linalg.norm(lines[:, :2], axis=1)
    assert np.max(np.abs(d)) < 1e-9
    # Hartley & Zisserman (9.1): F = [e']_x P' P⁺ with P = K_l [I | 0], P' = K_r [R | T].
    P = rig.left.K @ np.c_[np.eye(3), np.zeros(3)]
    P2 = rig.right.K @ np.c_[rig.R, rig.T]
    e2 = P2 @ np.array([0.0, 0.0, 0.0, 1.0])
    ex = np.array([[0, -e2[2], e2[1]], [e2[2], 0, -e2[0]], [-e2[1], e2[0], 0]])
    F_hz = ex @ P2 @ np.linalg.pinv(P)
    scale = np.sum(F_hz * F) / np.sum(F * F)
    np.testing.assert_allclose(scale * F, F_hz, atol=1e-12 * np.abs(F_hz).max())


# -- triangulation -------------------------------------------------------------------------


def test_noiseless_triangulation_recovers_truth(rig):
    X = points_in_view(rig, 2000, seed=2)
    ul, ur = rig.project(X)
    tri = rig.triangulate(ul, ur)
    assert tri.X_left.shape == (2000, 3)
    assert np.max(np.linalg.norm(tri.X_left - X, axis=1)) <= 1e-9
    assert np.max(tri.error_left) < 1e-9 and np.max(tri.error_right) < 1e-9
    assert tri.in_front.all() and tri.converged.all()
    assert tri.cov_left.shape == (2000, 3, 3)
    np.testing.assert_allclose(tri.cov_left, np.swapaxes(tri.cov_left, 1, 2), rtol=1e-10)


def test_refinement_reaches_the_least_squares_optimum(rig):
    """Gauss–Newton optimum == a general solver (scipy least_squares, numeric Jacobian)."""
    X = points_in_view(rig, 15, seed=3)
    ul, ur = rig.project(X)
    rng = np.random.default_rng(3)
    ul = ul + rng.normal(0, 1.0, ul.shape)
    ur = ur + rng.normal(0, 1.0, ur.shape)
    tri = rig.triangulate(ul, ur)
    for i in range(len(X)):
        def residual(p, i=i):
            a, b = rig.project(p[None])
            return np.r_[a[0] - ul[i], b[0] - ur[i]]

        ref = least_squares(residual, X[i], xtol=1e-15, ftol=1e-15, gtol=1e-15)
        np.testing.assert_allclose(tri.X_left[i], ref.x, atol=1e-9)
        r = residual(tri.X_left[i])
        assert tri.error_left[i] == pytest.approx(np.linalg.norm(r[:2]), rel=1e-9)
        assert tri.error_right[i] == pytest.approx(np.linalg.norm(r[2:]), rel=1e-9)


def _cv2_triangulate(rig: StereoRig, ul: np.ndarray, ur: np.ndarray) -> np.ndarray:
    M1, D1 = rig.left.to_opencv()
    M2, D2 = rig.right.to_opencv()
    xl = cv2.undistortPoints(ul.reshape(-1, 1, 2), M1, D1).reshape(-1, 2)
    xr = cv2.undistortPoints(ur.reshape(-1, 1, 2), M2, D2).reshape(-1, 2)
    P1 = np.c_[np.eye(3), np.zeros(3)]
    P2 = np.c_[rig.R, rig.T]
    Xh = cv2.triangulatePoints(P1, P2, xl.T, xr.T)
    return (Xh[:3] / Xh[3]).T


def test_noise_matches_predicted_covariance_and_beats_opencv(rig):
    sigma = 0.3
    n = 4000
    X = points_in_view(rig, n, z_range=(1.0, 1.0), seed=4)
    ul, ur = rig.project(X)
    rng = np.random.default_rng(4)
    ul_n = ul + rng.normal(0, sigma, ul.shape)
    ur_n = ur + rng.normal(0, sigma, ur.shape)
    tri = rig.triangulate(ul_n, ur_n, pixel_sigma=sigma)
    rms = np.sqrt(np.mean(np.sum((tri.X_left - X) ** 2, axis=1)))
    predicted = tri.rms_predicted
    assert abs(rms / predicted - 1) < 0.10, (rms, predicted)
    # Per-axis: the depth dominates; the normalized errors have unit variance.
    z = np.einsum("ni,nij,nj->n", tri.X_left - X, np.linalg.inv(tri.cov_left), tri.X_left - X)
    assert np.mean(z) == pytest.approx(3.0, rel=0.1)
    rms_cv = np.sqrt(np.mean(np.sum((_cv2_triangulate(rig, ul_n, ur_n) - X) ** 2, axis=1)))
    assert rms <= rms_cv * 1.001, (rms, rms_cv)
    # Reprojection error at the optimum: 4 residuals − 3 unknowns leave σ² per point,
    # i.e. σ²/2 per image.
    assert tri.rms_reprojection == pytest.approx(sigma * np.sqrt(1 / 2), rel=0.1)


def test_points_behind_the_cameras_are_flagged(rig):
    X = np.array([[0.05, 0.02, -1.0], [0.1, -0.05, 1.0]])
    ul, ur = rig.project(X)
    tri = rig.triangulate(ul, ur)
    np.testing.assert_array_equal(tri.in_front, [False, True])
    np.testing.assert_array_equal(tri.behind, [True, False])


def test_empty_and_invalid_inputs(rig):
    tri = rig.triangulate(np.zeros((0, 2)), np.zeros((0, 2)))
    assert tri.X_left.shape == (0, 3)
    with pytest.raises(InvalidInputError, match="same number"):
        rig.triangulate(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(InvalidInputError, match=r"uv_left must have shape \(N, 2\)"):
        rig.triangulate(np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(InvalidInputError, match="NaN"):
        rig.triangulate(np.full((1, 2), np.nan), np.zeros((1, 2)))
    with pytest.raises(InvalidInputError, match="pixel_sigma"):
        rig.triangulate(np.zeros((1, 2)), np.zeros((1, 2)), pixel_sigma=0)
    with pytest.raises(InvalidInputError, match="nearest_rotation"):
        StereoRig(rig.left, rig.right, 1.01 * np.eye(3), rig.T)
    with pytest.raises(InvalidInputError, match="baseline"):
        StereoRig(rig.left, rig.right, np.eye(3), np.zeros(3))


# -- rectification -------------------------------------------------------------------------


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
