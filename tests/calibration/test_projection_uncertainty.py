"""Projection uncertainty and projection difference (issue 19, items 2 and 4).

Oracles: central differences of the fixed point's projection written out independently
(CameraModel.project of the perturbed parameters), the dense inverse of the assembled normal
matrix, a Monte-Carlo of noisy synthetic calibrations of a known camera (the spread of the
fixed point's projections), a camera against itself rotated by a known rotation, and the
closed form of a change of fx.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import LENSES, CameraModel, calibrate_camera, calibrate_stereo
from calibration.camera import LENS_DISTORTION_NAMES
from calibration.errors import InvalidInputError
from calibration.poses import rotation_from_rvec
from calibration.projection_diff import projection_diff
from calibration.projection_uncertainty import (
    CameraCovariance,
    boards_median_distance,
    camera_covariance,
    fixed_points,
    image_grid,
    major_semi_axis,
    projection_covariance,
    projection_jacobians,
    propagated_covariance,
    stereo_camera_covariance,
)
from rig.synth.paper_sim import chessboard_points, random_camera_board_poses, simulate_views

SIZE = (768, 576)
CAMERAS = {
    "k1k2p1p2": CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=SIZE),
    "k1k2p1p2k3": CameraModel(420, 421, 390, 285, dist=(-0.42, 0.18, 8e-4, -6e-4, 0.02),
                              image_size=SIZE, lens="k1k2p1p2k3"),
    "rational": CameraModel(420, 420.84, 390, 285,
                            dist=(2.0, 1.0, 8e-4, -6e-4, 0.1, 2.3, 1.5, 0.2), image_size=SIZE,
                            lens="rational"),
    "fisheye": CameraModel(300, 300.6, 380, 290, dist=(0.05, -0.01, 0.003, -0.001),
                           image_size=SIZE, lens="fisheye"),
}
#: The query pixels of the Monte-Carlo: the image centre and its top-left corner.
CENTRE_AND_CORNER = np.array([[(SIZE[0] - 1) / 2, (SIZE[1] - 1) / 2], [0.0, 0.0]])


def _q_star(camera, params, rvecs, tvecs, ext, p_board, w):
    """q*(θ) of the module's recipe, written out: the points fixed in the boards' frames,
    back through the poses, their mean through the extrinsics, projected."""
    cam = CameraModel.from_params(params, camera.image_size, lens=camera.lens)
    R = rotation_from_rvec(rvecs)
    p_ref = np.mean([p_board[i] @ R[i].T + w * tvecs[i] for i in range(len(R))], axis=0)
    p_cam = p_ref @ rotation_from_rvec(ext[:3]).T + w * ext[3:]
    return cam.project(p_cam)


@pytest.mark.parametrize("distance", [0.7, np.inf])
@pytest.mark.parametrize("lens", LENSES)
def test_jacobians_match_central_differences(lens, distance):
    """∂q*/∂(intrinsics, extrinsics, every pose) against central differences, for a camera
    that is not the reference one (extrinsics T_cam_ref), every lens, finite and infinite
    distance."""
    cam = CAMERAS[lens]
    rng = np.random.default_rng(3)
    V, n = 4, len(cam.params)
    rvecs, tvecs = rng.normal(0, 0.3, (V, 3)), rng.normal([0, 0, 0.6], 0.1, (V, 3))
    ext = np.r_[0.02, -0.05, 0.01, -0.1, 0.003, 0.002]
    m = n + 6
    normal = (np.eye(m), np.zeros((V, m, 6)), np.tile(np.eye(6), (V, 1, 1)))
    cc = CameraCovariance(cam, rvecs, tvecs, normal, 1.0, np.arange(n), (ext[:3], ext[3:]),
                          np.arange(n, n + 6))
    uv = np.array([[100.0, 80.0], [384.0, 290.0], [700.0, 500.0]])
    p_cam, p_ref, w, valid = fixed_points(cc, uv, distance)
    assert valid.all()
    a, b = projection_jacobians(cc, p_cam, p_ref, w)
    R = rotation_from_rvec(rvecs)
    p_board = [(p_ref - w * tvecs[i]) @ R[i] for i in range(V)]
    theta = np.r_[cam.params, ext, np.column_stack([rvecs, tvecs]).ravel()]

    def q(th):
        poses = th[m:].reshape(V, 6)
        return _q_star(cam, th[:n], poses[:, :3], poses[:, 3:], th[n:m], p_board, w)

    np.testing.assert_allclose(q(theta), uv, atol=1e-6)
    num = np.empty((len(uv), 2, len(theta)))
    for k in range(len(theta)):
        h = 1e-6 * max(1.0, abs(theta[k]))
        step = np.zeros(len(theta))
        step[k] = h
        num[:, :, k] = (q(theta + step) - q(theta - step)) / (2 * h)
    ours = np.concatenate([a, b.reshape(len(uv), 2, -1)], axis=-1)
    scale = np.abs(num).max(axis=(0, 1)) + 1.0
    np.testing.assert_allclose(ours / scale, num / scale, atol=2e-6)


def test_propagation_by_blocks_equals_the_dense_inverse():
    rng = np.random.default_rng(4)
    m, V, N = 7, 5, 9
    J = rng.normal(size=(60, m + 6 * V))
    H = J.T @ J
    A = H[:m, :m]
    B = np.stack([H[:m, m + 6 * v: m + 6 * v + 6] for v in range(V)])
    C = np.stack([H[m + 6 * v: m + 6 * v + 6, m + 6 * v: m + 6 * v + 6] for v in range(V)])
    # the poses do not couple with each other in a bundle: zero those blocks of H
    H_arrow = np.zeros_like(H)
    H_arrow[:m, :] = H[:m, :]
    H_arrow[:, :m] = H[:, :m]
    for v in range(V):
        sl = slice(m + 6 * v, m + 6 * v + 6)
        H_arrow[sl, sl] = C[v]
    a = rng.normal(size=(N, 2, m))
    b = rng.normal(size=(N, 2, V, 6))
    Jq = np.concatenate([a, b.reshape(N, 2, -1)], axis=-1)
    dense = 0.25 * Jq @ np.linalg.inv(H_arrow) @ Jq.transpose(0, 2, 1)
    np.testing.assert_allclose(propagated_covariance((A, B, C), 0.5, a, b), dense, rtol=1e-9,
                               atol=1e-12)


def _monte_carlo(cam, trials, noise, seed, n_views=10):
    """Predicted (at the truth, σ = ``noise``) and observed 2×2 covariances of the fixed
    point's projection behind the centre and the corner, at the boards' median distance."""
    rng = np.random.default_rng(seed)
    obj, img0, rv, tv = simulate_views(cam, n_views, 0.0, rng)
    truth = calibrate_camera(obj, img0, SIZE, lens=cam.lens, loss="linear")
    cc = camera_covariance(truth)
    cc.sigma, cc.meat = noise, None  # the rendered noise: independent, σ = noise
    D = boards_median_distance(cc, obj)
    predicted = projection_covariance(cc, CENTRE_AND_CORNER, D)
    # the point fixed in the true boards' frames, mapped back by each estimate's poses
    p_cam = cam.rays(CENTRE_AND_CORNER) * D
    R = rotation_from_rvec(rv)
    p_board = [(p_cam - tv[i]) @ R[i] for i in range(len(R))]
    q = []
    for _ in range(trials):
        est = calibrate_camera(obj, [u + rng.normal(0, noise, u.shape) for u in img0], SIZE,
                               lens=cam.lens, loss="linear")
        q.append(_q_star(cam, est.camera.params, est.rvecs, est.tvecs, np.zeros(6), p_board,
                         1.0))
    q = np.array(q)  # (trials, 2, 2)
    observed = np.stack([np.cov(q[:, j].T) for j in range(len(CENTRE_AND_CORNER))])
    return predicted, observed


def _check_against_monte_carlo(predicted, observed, tol=0.15):
    """The predicted 1σ (major semi-axis) and the spread along each axis within ``tol``."""
    ratio = major_semi_axis(observed) / major_semi_axis(predicted)
    assert np.all(np.abs(ratio - 1) < tol), ratio
    axes = np.sqrt(np.diagonal(observed, axis1=1, axis2=2) /
                   np.diagonal(predicted, axis1=1, axis2=2))
    assert np.all(np.abs(axes - 1) < tol + 0.05), axes


def test_uncertainty_matches_a_monte_carlo_at_the_centre_and_a_corner():
    """150 noisy calibrations of the paper's lens: the spread of the fixed point's projection
    is the predicted one within 15 % (Monte-Carlo standard error 1/√300 ≈ 6 %).  Measured:
    0.96 at the centre, 0.96 at the corner (400 trials), where the 1σ is 8× the centre's."""
    predicted, observed = _monte_carlo(CAMERAS["k1k2p1p2"], 150, 0.3, 5)
    assert major_semi_axis(predicted)[1] > 4 * major_semi_axis(predicted)[0]
    _check_against_monte_carlo(predicted, observed)


@pytest.mark.slow
@pytest.mark.parametrize("lens", ["k1k2p1p2k3", "fisheye"])
def test_uncertainty_matches_a_monte_carlo_for_other_lenses(lens):
    predicted, observed = _monte_carlo(CAMERAS[lens], 200, 0.2, 6, n_views=12)
    _check_against_monte_carlo(predicted, observed)


def _stereo_views(left, right, R, T, n, rng):
    X = chessboard_points(9, 6, 0.04)
    obj, ul, ur = [], [], []
    while len(obj) < n:
        rv, tv = random_camera_board_poses(left, X, 1, rng, tilt_deg=(15, 50))
        X_left = X @ rotation_from_rvec(rv[0]).T + tv[0]
        b = right.project(X_left @ R.T + T)
        if (b < 5).any() or (b[:, 0] > SIZE[0] - 5).any() or (b[:, 1] > SIZE[1] - 5).any():
            continue
        obj.append(X)
        ul.append(left.project(X_left))
        ur.append(b)
    return obj, ul, ur


@pytest.mark.slow
def test_right_camera_of_a_rig_matches_a_monte_carlo():
    """The right camera: its extrinsics' covariance and their cross terms with the poses
    count.  100 noisy stereo calibrations, the prediction within 15 %."""
    left = CAMERAS["k1k2p1p2"]
    right = CameraModel(845, 798, 390, 284, dist=(0.18, 0.09, -0.0008, 0.0015), image_size=SIZE)
    R, T = rotation_from_rvec(np.deg2rad([0.5, -1.5, 0.3])), np.array([-0.12, 0.001, 0.002])
    rng = np.random.default_rng(8)
    obj, ul, ur = _stereo_views(left, right, R, T, 10, rng)
    truth = calibrate_stereo(obj, ul, ur, SIZE, loss="linear")
    cc = stereo_camera_covariance(truth, "right")
    noise = 0.3
    cc.sigma, cc.meat = noise, None  # the rendered noise: independent, σ = noise
    D = boards_median_distance(cc, obj)
    predicted = projection_covariance(cc, CENTRE_AND_CORNER, D)
    p_right = right.rays(CENTRE_AND_CORNER) * D
    p_left = (p_right - T) @ R
    Rb = rotation_from_rvec(truth.rvecs)
    p_board = [(p_left - truth.tvecs[i]) @ Rb[i] for i in range(len(Rb))]
    q = []
    for _ in range(100):
        est = calibrate_stereo(obj, [u + rng.normal(0, noise, u.shape) for u in ul],
                               [u + rng.normal(0, noise, u.shape) for u in ur], SIZE,
                               loss="linear")
        q.append(_q_star(right, est.right.params, est.rvecs, est.tvecs,
                         np.r_[est.rvec, est.T], p_board, 1.0))
    q = np.array(q)
    observed = np.stack([np.cov(q[:, j].T) for j in range(2)])
    _check_against_monte_carlo(predicted, observed)


def test_the_poses_count():
    """Without the poses' share (their blocks dropped) the centre's 1σ would be another:
    the map is not the intrinsics' covariance alone."""
    rng = np.random.default_rng(9)
    cam = CAMERAS["k1k2p1p2"]
    obj, img, _, _ = simulate_views(cam, 8, 0.2, rng)
    cc = camera_covariance(calibrate_camera(obj, img, SIZE))
    D = boards_median_distance(cc, obj)
    full = projection_covariance(cc, CENTRE_AND_CORNER, D)
    p_cam, p_ref, w, _ = fixed_points(cc, CENTRE_AND_CORNER, D)
    a, b = projection_jacobians(cc, p_cam, p_ref, w)
    intr_only = propagated_covariance(cc.normal, cc.sigma, a, np.zeros_like(b))
    assert not np.allclose(major_semi_axis(full), major_semi_axis(intr_only), rtol=0.1)


def test_bad_distance_and_out_of_reach_pixels():
    cam = CAMERAS["fisheye"]
    rng = np.random.default_rng(10)
    obj, img, _, _ = simulate_views(cam, 6, 0.2, rng)
    cc = camera_covariance(calibrate_camera(obj, img, SIZE, lens="fisheye"))
    with pytest.raises(InvalidInputError, match="distance"):
        projection_covariance(cc, CENTRE_AND_CORNER, -1.0)
    u, v = image_grid(SIZE, 20)
    assert u[0] == 0 and u[-1] == SIZE[0] - 1 and v[-1] == SIZE[1] - 1
    cov = projection_covariance(cc, np.array([[384.0, 290.0], [-5000.0, -5000.0]]), 1.0)
    assert np.all(np.isfinite(cov[0])) and np.all(np.isnan(cov[1]))


# --------------------------------------------------------------------------------------
# projection_diff
# --------------------------------------------------------------------------------------


class _Rotated:
    """A camera whose frame is rotated by R against ``camera``'s: project(X) = camera(R X)."""

    def __init__(self, camera, R):
        self.camera, self.R = camera, R

    def project(self, X):
        return self.camera.project(X @ self.R.T)

    def rays(self, uv):
        return self.camera.rays(uv) @ self.R


def _grid(size, n=33):
    u, v = image_grid(size, n)
    uu, vv = np.meshgrid(u, v)
    return np.column_stack([uu.ravel(), vv.ravel()])


@pytest.mark.parametrize("distance", [None, 1.5])
@pytest.mark.parametrize("lens", LENSES)
def test_diff_of_a_camera_with_itself_rotated_is_zero_after_the_fit(lens, distance):
    cam = CAMERAS[lens]
    r = np.array([0.01, -0.02, 0.005])
    d = projection_diff(cam, _Rotated(cam, rotation_from_rvec(r)), _grid(SIZE), distance)
    np.testing.assert_allclose(d.rvec, -r, atol=1e-9)  # T_B_A = R⁻¹
    np.testing.assert_allclose(d.tvec, 0.0, atol=1e-9)
    assert np.nanmax(d.diff) < 1e-6
    assert np.isfinite(d.diff).mean() > 0.9


@pytest.mark.parametrize("lens", LENSES)
def test_diff_of_an_fx_change_is_the_closed_form(lens):
    """B = A with fx × (1 + ε), the principal point at the centre of a symmetric grid and a
    lens symmetric about its axes (the tangential p1 p2 at 0): by symmetry the best rotation
    is the identity, and B projects A's ray at u_B − u_A = ε fx x_d = ε (u − cx), v
    unchanged — for every lens, since the distorted normalized coordinates of the ray are
    the same."""
    base = CAMERAS[lens]
    size = (801, 601)
    dist = np.where([n[0] == "p" for n in LENS_DISTORTION_NAMES[lens]], 0.0, base.dist)
    a = CameraModel(base.fx, base.fy, 400.0, 300.0, dist, image_size=size, lens=lens)
    eps = 2e-3
    b = CameraModel(base.fx * (1 + eps), base.fy, 400.0, 300.0, dist, image_size=size,
                    lens=lens)
    uv = _grid(size)
    d = projection_diff(a, b, uv)
    ok = np.isfinite(d.diff)
    assert ok.mean() > 0.9
    np.testing.assert_allclose(d.rvec, 0.0, atol=1e-10)
    np.testing.assert_allclose(d.diff[ok], eps * np.abs(uv[ok, 0] - 400.0), atol=1e-8)


def test_diff_fits_only_in_the_mask_and_names_an_empty_one():
    """A mask over the left half: the fit follows the left half only (there B agrees with A
    exactly), while the right half keeps B's difference."""
    cam = CAMERAS["k1k2p1p2"]
    uv = _grid(SIZE)
    left = uv[:, 0] < 300

    class Split:  # B = A left of u = 300 (in A's pixels), rotated beyond
        def project(self, X):
            q = cam.project(X)
            R = rotation_from_rvec(np.array([0.0, 0.004, 0.0]))
            q_r = cam.project(X @ R.T)
            return np.where((q[:, 0] < 300)[:, None], q, q_r)

        def rays(self, uv_):
            return cam.rays(uv_)

    d = projection_diff(cam, Split(), uv, mask=left)
    assert np.nanmax(d.diff[left]) < 1e-9 and np.nanmin(d.diff[uv[:, 0] > 320]) > 1.0
    with pytest.raises(InvalidInputError, match="share no view"):
        projection_diff(cam, cam, uv, mask=np.zeros(len(uv), bool))
