"""Pixels outside a lens's valid region are flagged, never triangulated to a point in
front: the region (:func:`calibration.lenses.lens_limits`) against closed forms and a
brute-force scan of the radial map, and a fisheye and a rational rig whose pole or fold lies
within the "one image size outside" limit of the pixel-pairs file."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.camera import CameraModel
from calibration.lenses import distort, lens_limits, undistortable
from rig.stereo.rig import StereoRig

SIZE = (640, 480)


@pytest.mark.parametrize("k1", [-0.3, -0.05])
def test_fold_of_a_barrel_lens_in_closed_form(k1):
    # r_d = r (1 + k1 r²): dr_d/dr = 1 + 3 k1 r² = 0 at r² = −1 / (3 k1), r_d = ⅔ r there
    r_max, r_d_max = lens_limits((k1, 0.0, 0.0, 0.0), "k1k2p1p2")
    assert r_max == pytest.approx(np.sqrt(-1 / (3 * k1)), rel=1e-12)
    assert r_d_max == pytest.approx(2 / 3 * r_max, rel=1e-12)
    # the same fold for the 5-coefficient and the rational model without k3..k6
    assert lens_limits((k1, 0, 0, 0, 0), "k1k2p1p2k3") == pytest.approx((r_max, r_d_max))
    assert lens_limits((k1, 0, 0, 0, 0, 0, 0, 0), "rational") == pytest.approx(
        (r_max, r_d_max))


def test_pole_of_the_rational_model_in_closed_form():
    # D = 1 + k4 r² vanishes at r² = −1 / k4 before r_d folds: every r_d has its ray
    r_max, r_d_max = lens_limits((0, 0, 0, 0, 0, -0.4, 0, 0), "rational")
    assert r_max == pytest.approx(np.sqrt(1 / 0.4), rel=1e-12) and r_d_max == np.inf


def test_fisheye_limits_in_closed_form():
    # θ_d = θ (1 + k1 θ²): θ_d' = 1 + 3 k1 θ² = 0 at θ² = −1 / (3 k1), θ_d = ⅔ θ there
    theta = np.sqrt(1 / (3 * 0.25))
    r_max, r_d_max = lens_limits((-0.25, 0, 0, 0), "fisheye")
    assert r_max == pytest.approx(np.tan(theta), rel=1e-12)
    assert r_d_max == pytest.approx(2 / 3 * theta, rel=1e-12)
    assert lens_limits((0, 0, 0, 0), "fisheye") == (np.inf, pytest.approx(np.pi / 2))
    assert lens_limits((0.1, 0.01, 0, 0), "k1k2p1p2") == (np.inf, np.inf)


@pytest.mark.parametrize("dist,lens", [
    ((-0.28, 0.06, 0.0, 0.0, -0.01, 0.05, 0.0, 0.0), "rational"),
    ((0.4, -0.3, 0.0, 0.0, 0.02, 0.5, -0.2, 0.0), "rational"),
    ((0.1, -0.2, 0.05, -0.01), "fisheye"),
    ((-0.35, 0.1, 0.0, 0.0, -0.02), "k1k2p1p2k3"),
])
def test_the_radial_map_increases_up_to_the_limit_and_not_beyond(dist, lens):
    """Brute force: r_d(r) sampled finely is increasing below r_max and turns (or meets the
    pole) just beyond; r_d_max is the value reached."""
    r_max, r_d_max = lens_limits(dist, lens)
    assert np.isfinite(r_max)
    r = np.linspace(0, r_max, 20001)[1:-1]
    rd = np.hypot(*distort(np.c_[r, 0 * r], np.array(dist), lens=lens).T)
    assert np.all(np.diff(rd) > 0)
    if np.isfinite(r_d_max):
        assert rd[-1] == pytest.approx(r_d_max, rel=1e-6)
    beyond = np.linspace(r_max, r_max * 1.05, 200)[1:]
    rd_beyond = distort(np.c_[beyond, 0 * beyond], np.array(dist), lens=lens)[:, 0]
    assert rd_beyond.max() < (r_d_max if np.isfinite(r_d_max) else np.inf) and (
        not np.all(np.diff(rd_beyond) > 0) or rd_beyond[0] < 0)


def test_undistortable_points():
    dist = (-0.3, 0.0, 0.0, 0.0)
    _, r_d_max = lens_limits(dist, "k1k2p1p2")
    xd = np.array([0.0, 0.99 * r_d_max, 1.01 * r_d_max, np.nan, np.inf])
    np.testing.assert_array_equal(undistortable(xd, np.zeros_like(xd), dist), [1, 1, 0, 0, 0])


def _rig(dist, lens, f=400.0):
    cam = CameraModel(f, f, 320, 240, dist=dist, lens=lens, image_size=SIZE)
    return StereoRig(cam, cam, np.eye(3), np.array([-0.1, 0.0, 0.0]))


@pytest.mark.parametrize("dist,lens", [((-0.25, 0.0, 0.0, 0.0), "fisheye"),
                                       ((-0.3, 0, 0, 0, 0, 0, 0, 0), "rational")])
def test_pixels_beyond_the_lens_are_flagged_not_put_in_front(dist, lens):
    """Pixels along the middle row, up to an image size outside: those beyond the lens's
    valid region (r_d_max · f from the principal point) used to come back as points 1e11 m
    away, σ NaN and "in front"; now they have no point and are flagged."""
    rig = _rig(dist, lens)
    _, r_d_max = lens_limits(dist, lens)
    u = np.linspace(-640, 1280, 49)
    uv_l = np.c_[u, np.full_like(u, 240.0)]
    uv_r = uv_l - [20.0, 0.0]
    tri = rig.triangulate(uv_l, uv_r)
    outside = (np.abs(uv_l[:, 0] - 320) >= 400 * r_d_max) | (np.abs(uv_r[:, 0] - 320)
                                                             >= 400 * r_d_max)
    assert outside.sum() > 20 and (~outside).sum() > 5
    np.testing.assert_array_equal(tri.in_lens, ~outside)
    assert not tri.in_front[outside].any() and not tri.converged[outside].any()
    assert np.isnan(tri.X_left[outside]).all() and np.isnan(tri.cov_left[outside]).all()
    # inside: the points whose projections these are (the same rig projects them back)
    assert tri.in_front[~outside].all() and tri.converged[~outside].all()
    back_l, back_r = rig.project(tri.X_left[~outside])
    np.testing.assert_allclose(back_l, uv_l[~outside], atol=1e-6)
    np.testing.assert_allclose(back_r, uv_r[~outside], atol=1e-6)


def test_points_seen_inside_the_images_stay_in_the_lens():
    """A known fisheye scene: every point projected inside both images is triangulated
    back to itself and in_lens."""
    rig = _rig((-0.05, 0.01, 0.0, 0.0), "fisheye", f=250.0)
    rng = np.random.default_rng(4)
    X = np.c_[rng.uniform(-1.5, 1.5, 300), rng.uniform(-1, 1, 300), rng.uniform(0.5, 3, 300)]
    ul, ur = rig.project(X)
    inside = np.all((ul >= 0) & (ul < SIZE) & (ur >= 0) & (ur < SIZE), axis=1)
    tri = rig.triangulate(ul[inside], ur[inside])
    assert tri.in_lens.all() and tri.in_front.all()
    np.testing.assert_allclose(tri.X_left, X[inside], rtol=1e-7, atol=1e-9)
