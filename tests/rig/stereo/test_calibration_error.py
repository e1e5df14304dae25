"""The calibration's error in triangulated points (rig.stereo.calibration_error) and in the
predicted tool-tip σ (the accuracy map, the loop's targets).

Oracles: the spread of points triangulated from fixed pixels by rigs drawn from the
calibration's covariance (Monte Carlo of the linearization) and by rigs calibrated again on
fresh noise (the covariance itself, slow), and the map of a rig without a covariance.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import CameraModel, calibrate_stereo
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.rig_report import uncertainty_dict
from rig.stereo.calibration_error import (
    gap_calibration_covariance,
    point_calibration_covariance,
    rig_parameter_covariance,
)
from rig.stereo.rig import StereoRig
from rig.stereo.targets import triangulate_targets
from rig.synth.paper_sim import chessboard_points, random_camera_board_poses

SIZE = (768, 576)
LEFT = CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=SIZE)
RIGHT = CameraModel(845, 798, 390, 284, dist=(0.18, 0.09, -0.0008, 0.0015), image_size=SIZE)
R_TRUE = rotation_from_rvec(np.deg2rad([0.5, -1.5, 0.3]))
T_TRUE = np.array([-0.12, 0.001, 0.002])
#: Points in front of the rig (left frame, m) where the error is evaluated.
POINTS = np.array([[0.0, 0.0, 0.6], [0.15, -0.1, 0.8], [-0.2, 0.12, 1.0]])


def _views(rng, n=12, noise=0.3):
    X = chessboard_points(9, 6, 0.04)
    obj, ul, ur = [], [], []
    while len(obj) < n:
        rv, tv = random_camera_board_poses(LEFT, X, 1, rng, tilt_deg=(15, 50))
        X_left = X @ rotation_from_rvec(rv[0]).T + tv[0]
        b = RIGHT.project(X_left @ R_TRUE.T + T_TRUE)
        if (b < 5).any() or (b[:, 0] > SIZE[0] - 5).any() or (b[:, 1] > SIZE[1] - 5).any():
            continue
        obj.append(X)
        ul.append(LEFT.project(X_left) + rng.normal(0, noise, (len(X), 2)))
        ur.append(b + rng.normal(0, noise, b.shape))
    return obj, ul, ur


def _calibrated_rig(obj, ul, ur) -> StereoRig:
    res = calibrate_stereo(obj, ul, ur, SIZE)
    return StereoRig(res.left, res.right, res.R, res.T, uncertainty=uncertainty_dict(res))


@pytest.fixture(scope="module")
def rig():
    return _calibrated_rig(*_views(np.random.default_rng(4)))


def _pixels(rig, X_left):
    return rig.project(X_left)


def _drawn(rig, names, theta):
    """The rig with its free parameters set to ``theta`` (ordered as ``names``)."""
    pl, pr = np.array(rig.left.params), np.array(rig.right.params)
    r, T = rvec_from_rotation(rig.R), np.array(rig.T, float)
    from calibration.camera import intrinsic_names

    for n, v in zip(names, theta, strict=True):
        side, key = n.split(".")
        if side == "left":
            pl[intrinsic_names(rig.left.lens).index(key)] = v
        elif side == "right":
            pr[intrinsic_names(rig.right.lens).index(key)] = v
        elif side == "rvec":
            r["xyz".index(key)] = v
        else:
            T["xyz".index(key)] = v
    return StereoRig(CameraModel.from_params(pl, SIZE), CameraModel.from_params(pr, SIZE),
                     rotation_from_rvec(r), T)


def _theta(rig, names):
    from calibration.camera import intrinsic_names

    out = []
    for n in names:
        side, key = n.split(".")
        if side in ("left", "right"):
            cam = getattr(rig, side)
            out.append(cam.params[intrinsic_names(cam.lens).index(key)])
        elif side == "rvec":
            out.append(rvec_from_rotation(rig.R)["xyz".index(key)])
        else:
            out.append(rig.T["xyz".index(key)])
    return np.array(out)


def test_point_covariance_is_the_spread_under_rigs_drawn_from_the_covariance(rig):
    """400 rigs drawn from N(θ̂, Σ_θ), the same pixels triangulated: the points' spread
    within 15 % (σ per axis) of G Σ_θ Gᵀ."""
    names, cov = rig_parameter_covariance(rig)
    uv_l, uv_r = _pixels(rig, POINTS)
    predicted, G = point_calibration_covariance(rig, uv_l, uv_r)
    assert G.shape == (3, 3, len(names))
    rng = np.random.default_rng(0)
    theta0 = _theta(rig, names)
    X = np.array([_drawn(rig, names, t).triangulate(uv_l, uv_r).X_left
                  for t in rng.multivariate_normal(theta0, cov, 400)])
    spread = np.sqrt(X.var(axis=0, ddof=1))  # (3 points, 3 axes)
    ratio = spread / np.sqrt(np.diagonal(predicted, axis1=1, axis2=2))
    assert np.all(np.abs(ratio - 1) < 0.15), ratio
    # the difference of two points: their shared error cancels
    D = X[:, 0] - X[:, 1]
    gap = gap_calibration_covariance(rig, G[0], G[1])
    ratio = np.sqrt(D.var(axis=0, ddof=1) / np.diag(gap))
    assert np.all(np.abs(ratio - 1) < 0.15), ratio


def test_targets_carry_the_calibration_error_and_a_bare_rig_none(rig):
    uv_l, uv_r = _pixels(rig, POINTS)
    t = triangulate_targets(rig, {7: uv_l}, {7: uv_r})[7]
    cov, G = point_calibration_covariance(rig, uv_l, uv_r)
    G_c = G.mean(axis=0)
    names, cov_theta = rig_parameter_covariance(rig)
    np.testing.assert_allclose(t.calibration_covariance, G_c @ cov_theta @ G_c.T, rtol=1e-9)
    assert np.trace(t.calibration_covariance) > 0
    bare = StereoRig(rig.left, rig.right, rig.R, rig.T)
    assert rig_parameter_covariance(bare) is None
    tb = triangulate_targets(bare, {7: uv_l}, {7: uv_r})[7]
    assert not tb.calibration_covariance.any() and tb.calibration_jacobian.shape == (3, 0)
    np.testing.assert_allclose(tb.covariance, t.covariance, rtol=1e-12)


@pytest.mark.slow
def test_point_covariance_is_the_spread_over_calibrations_on_fresh_noise():
    """30 rigs calibrated on the same board poses with fresh 0.3 px noise: the spread of
    the points triangulated from fixed (true) pixels within 30 % of one calibration's
    predicted σ (median over the rigs of their own prediction; 30 trials: ±13 %)."""
    rng = np.random.default_rng(11)
    obj, ul0, ur0 = _views(rng, noise=0.0)
    truth = StereoRig(LEFT, RIGHT, R_TRUE, T_TRUE)
    uv_l, uv_r = truth.project(POINTS)
    X, pred = [], []
    for _ in range(30):
        r = _calibrated_rig(obj, [u + rng.normal(0, 0.3, u.shape) for u in ul0],
                            [u + rng.normal(0, 0.3, u.shape) for u in ur0])
        X.append(r.triangulate(uv_l, uv_r).X_left)
        pred.append(np.sqrt(np.diagonal(point_calibration_covariance(r, uv_l, uv_r)[0],
                                        axis1=1, axis2=2)))
    ratio = np.sqrt(np.var(X, axis=0, ddof=1)) / np.median(pred, axis=0)
    assert np.all(np.abs(ratio - 1) < 0.3), ratio
