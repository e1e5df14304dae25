"""Optimal triangulation against independent truths: synthetic rigs with known geometry,
a general-purpose least-squares solver and OpenCV's linear triangulation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares

from calibration.errors import InvalidInputError
from rig.stereo.rig import StereoRig
from tests.rig.stereo.conftest import make_rig, points_in_view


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


@pytest.mark.parametrize("sigma", [1e200, 1e7, float("inf"), float("nan"), 0.0, -0.3])
def test_pixel_sigma_beyond_any_image_is_refused(sigma):
    """σ = 1e200 px squared overflowed every covariance to inf (rig triangulate --sigma,
    rig accuracy --pixel-sigma)."""
    rig = make_rig()
    X = points_in_view(rig, 3)
    with pytest.raises(InvalidInputError, match="pixel_sigma must be above 0 and at most "
                                                "1e"):
        rig.triangulate(*rig.project(X), pixel_sigma=sigma)
    tri = rig.triangulate(*rig.project(X), pixel_sigma=1e6)  # the largest accepted
    assert np.all(np.isfinite(tri.cov_left))
