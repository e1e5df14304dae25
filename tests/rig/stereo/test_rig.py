"""StereoRig: transforms, epipolar geometry against closed forms, the rig's input checks,
and its methods being the free functions of rig.stereo.triangulate and rig.stereo.rectify."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.errors import InvalidInputError
from rig.stereo.rectify import rectify, rectify_points, vertical_disparity
from rig.stereo.rig import StereoRig
from rig.stereo.triangulate import triangulate
from tests.rig.stereo.conftest import make_rig, points_in_view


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


def test_invalid_rigs_are_refused(rig):
    with pytest.raises(InvalidInputError, match="nearest_rotation"):
        StereoRig(rig.left, rig.right, 1.01 * np.eye(3), rig.T)
    with pytest.raises(InvalidInputError, match="baseline"):
        StereoRig(rig.left, rig.right, np.eye(3), np.zeros(3))
    with pytest.raises(InvalidInputError, match=r"X_left must have shape \(N, 3\)"):
        rig.project(np.zeros((3, 2)))


def test_methods_are_the_free_functions(rig):
    X = points_in_view(rig, 50, seed=8)
    ul, ur = rig.project(X)
    a, b = rig.triangulate(ul, ur, pixel_sigma=0.5), triangulate(rig, ul, ur, pixel_sigma=0.5)
    np.testing.assert_array_equal(a.X_left, b.X_left)
    np.testing.assert_array_equal(a.cov_left, b.cov_left)
    r1, r2 = rig.rectify(alpha=0.5, maps=False), rectify(rig, alpha=0.5, maps=False)
    np.testing.assert_array_equal(r1.P2, r2.P2)
    for got, want in zip(rig.rectify_points(ul, ur, r1), rectify_points(rig, ul, ur, r2),
                         strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(rig.vertical_disparity(ul, ur, r1).dy,
                                  vertical_disparity(rig, ul, ur, r2).dy)
