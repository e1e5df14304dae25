"""The corners' noise model and the covariance it gives (calibration.noise_model).

Oracles: the closed form σ² (JᵀJ)⁻¹ (the sandwich of independent noise of one level), the
Cramér–Rao bound at a synthetic camera's truth, and the spread of the estimates over noise
trials — of independent noise (the bound holds) and of noise rendered correlated between
neighbouring corners with a level per view (where σ² (JᵀJ)⁻¹ is too small).
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import CameraModel, calibrate_camera, calibrate_stereo
from calibration.calibrate import free_parameters
from calibration.noise_model import (
    bundle_covariance,
    dense_meat,
    estimate_noise,
    sandwich_covariance,
    sandwich_propagated,
)
from calibration.projection_uncertainty import (
    camera_covariance,
    fixed_points,
    projection_jacobians,
    propagated_covariance,
)
from calibration.refine import BundleProblem, Observations, arrowhead_covariance
from rig.synth.paper_sim import chessboard_points, simulate_views
from tests.calibration.test_stereo import stereo_views

SIZE = (768, 576)
CAM = CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=SIZE)
SQUARE = 0.025


def _crlb(obj, rvecs, tvecs) -> np.ndarray:
    """Unit-noise Cramér–Rao covariance of the free intrinsics at the truth."""
    obs = Observations.from_lists(obj, [np.zeros((len(X), 2)) for X in obj])
    problem = BundleProblem(obs, CAM.params, free_parameters("mao2004"))
    _, A, B, C, _, _ = problem.normal_blocks(problem.pack(CAM.params, rvecs, tvecs))
    return arrowhead_covariance(A, B, C, 1.0)[0]


def _correlated(X: np.ndarray, level: float, length: float, rng) -> np.ndarray:
    """Noise (N, 2) of one view: each coordinate a Gaussian field over the board, squared-
    exponential correlation of ``length`` squares, ``level`` px."""
    d = np.linalg.norm(X[:, None, :2] - X[None, :, :2], axis=-1) / SQUARE
    L = np.linalg.cholesky(np.exp(-0.5 * (d / length) ** 2) + 1e-9 * np.eye(len(X)))
    return level * (L @ rng.normal(size=(len(X), 2)))


def test_the_sandwich_of_independent_noise_is_sigma2_inverse_normal_matrix():
    rng = np.random.default_rng(0)
    obj, img, rv, tv = simulate_views(CAM, 8, 0.3, rng)
    res = calibrate_camera(obj, img, SIZE, loss="linear")
    A, B, C = res.normal_blocks
    s2 = 0.37
    cov, std_pose = arrowhead_covariance(A, B, C, s2)
    cov_s, std_s = sandwich_covariance((A, B, C), (s2 * A, s2 * B, s2 * C))
    np.testing.assert_allclose(cov_s, cov, rtol=1e-7, atol=1e-12 * np.abs(cov).max())
    np.testing.assert_allclose(std_s, std_pose, rtol=1e-7)
    cc = camera_covariance(res)
    p_cam, p_ref, w, ok = fixed_points(cc, np.array([[10.0, 20.0], [380, 280]]), 0.5)
    a, b = projection_jacobians(cc, p_cam, p_ref, w)
    np.testing.assert_allclose(sandwich_propagated((A, B, C), (s2 * A, s2 * B, s2 * C), a, b),
                               propagated_covariance((A, B, C), np.sqrt(s2), a, b), rtol=1e-7)


def test_the_dense_sandwich_is_the_schur_one():
    """Where the Schur complement loses its digits the calibration takes the sandwich with the
    dense (JᵀJ)⁻¹; on a well-conditioned bundle both give the same covariance."""
    rng = np.random.default_rng(3)
    obj, img, *_ = simulate_views(CAM, 8, 0.3, rng)
    res = calibrate_camera(obj, img, SIZE, loss="linear", flat_board=True)
    obs = Observations.from_lists(obj, img)
    x = BundleProblem(obs, res.camera.params, free_parameters("mao2004")).pack(
        res.camera.params, res.rvecs, res.tvecs)
    problem = BundleProblem(obs, res.camera.params, free_parameters("mao2004"))
    J = problem.dense_jacobian(x)
    H_inv = np.linalg.inv(J.T @ J)
    schur = bundle_covariance(problem, x, res.normal_blocks)
    dense = bundle_covariance(problem, x, res.normal_blocks, H_inv)
    np.testing.assert_allclose(dense.cov, schur.cov, rtol=1e-6, atol=1e-9 * np.abs(schur.cov).max())
    np.testing.assert_allclose(dense.std_pose, schur.std_pose, rtol=1e-6)
    M = dense_meat(schur.meat)
    np.testing.assert_allclose(M, M.T)
    np.testing.assert_allclose(schur.cov, res.covariance, rtol=1e-6)


def test_reported_sigma_meets_the_cramer_rao_bound_on_independent_noise():
    """Correctly modelled data, 0.3 px independent noise, 12 views, 40 trials: the reported
    1σ of fx fy cx cy within 10 % of the bound at the truth (median over the trials), and
    the estimates' error, pooled over the four, within 15 % of it (160 errors: ±6 % of
    sampling; the estimator's own efficiency is test_lenses' 80-trial test)."""
    rng = np.random.default_rng(3)
    obj, img0, rv, tv = simulate_views(CAM, 12, 0.0, rng)
    bound = 0.3 * np.sqrt(np.diag(_crlb(obj, rv, tv))[:4])
    est, sd = [], []
    for _ in range(40):
        r = calibrate_camera(obj, [u + rng.normal(0, 0.3, u.shape) for u in img0], SIZE,
                             loss="linear", flat_board=True)  # the model the bound is of
        est.append(r.camera.params[:4])
        sd.append([r.std[n] for n in ("fx", "fy", "cx", "cy")])
    reported = np.median(sd, axis=0) / bound
    pooled = np.sqrt((((np.array(est) - CAM.params[:4]) / bound) ** 2).mean())
    assert np.all(np.abs(reported - 1) <= 0.10), reported
    assert abs(pooled - 1) <= 0.15, pooled


def test_the_noise_model_finds_the_rendered_correlation_and_levels():
    rng = np.random.default_rng(5)
    obj, img0, rv, tv = simulate_views(CAM, 16, 0.0, rng)
    levels = np.linspace(0.1, 0.5, 16)
    img = [u + _correlated(X, s, 1.5, rng) for u, X, s in zip(img0, obj, levels, strict=True)]
    r = calibrate_camera(obj, img, SIZE, loss="linear")
    noise = r.noise
    assert noise.spacing == pytest.approx(SQUARE, rel=1e-9)
    # rendered: ρ(1 square) = exp(−1/4.5) = 0.80 of the noise (the residuals keep less:
    # each view's pose takes up the field's smoothest part, which the fit accounts for)
    assert 0.65 < noise.neighbour_correlation() < 0.95, noise.to_dict()
    ratio = noise.levels[:, 0] / levels
    assert abs(np.median(ratio) - 1) < 0.15, ratio
    assert np.all((ratio > 0.6) & (ratio < 1.5)), ratio  # a correlated field: few dof
    assert np.corrcoef(noise.levels[:, 0], levels)[0, 1] > 0.8
    # independent noise: no correlation
    r0 = calibrate_camera(obj, [u + rng.normal(0, 0.3, u.shape) for u in img0], SIZE,
                          loss="linear")
    assert abs(r0.noise.neighbour_correlation()) < 0.05


@pytest.mark.slow
def test_reported_sigma_matches_the_spread_of_correlated_noise():
    """Noise correlated over 1.5 squares with levels 0.1–0.5 px by view: over 40 trials the
    reported 1σ of fx fy cx cy within 20 % of the estimates' spread (measured 0.9–1.1),
    while σ² (JᵀJ)⁻¹ of the pooled σ is less than 2/3 of it (measured 0.4–0.5)."""
    rng = np.random.default_rng(6)
    obj, img0, rv, tv = simulate_views(CAM, 12, 0.0, rng)
    levels = np.linspace(0.1, 0.5, 12)
    est, sd, naive = [], [], []
    for _ in range(40):
        img = [u + _correlated(X, s, 1.5, rng) for u, X, s in zip(img0, obj, levels,
                                                                   strict=True)]
        r = calibrate_camera(obj, img, SIZE, loss="linear")
        est.append(r.camera.params[:4])
        sd.append([r.std[n] for n in ("fx", "fy", "cx", "cy")])
        A, B, C = r.normal_blocks
        naive.append(np.sqrt(np.diag(arrowhead_covariance(A, B, C, r.sigma**2)[0])[:4]))
    spread = np.sqrt(((np.array(est) - np.mean(est, axis=0)) ** 2).sum(axis=0) / 39)
    ratio = np.median(sd, axis=0) / spread
    assert np.all(np.abs(ratio - 1) <= 0.2), ratio
    assert np.all(np.median(naive, axis=0) / spread < 2 / 3)


def test_estimate_noise_of_a_rig_keeps_each_cameras_level():
    """Four coordinates per corner (left u v, right u v): a level per camera and view."""
    rng = np.random.default_rng(2)
    X = np.broadcast_to(chessboard_points(9, 6, SQUARE), (5, 54, 3)).copy()
    mask = np.ones((5, 54), bool)
    r = np.concatenate([rng.normal(0, 0.2, (5, 54, 2)), rng.normal(0, 0.6, (5, 54, 2))], -1)
    J = rng.normal(size=(5, 54, 4, 6))  # a pose's columns, any
    noise = estimate_noise(X, mask, r, J, m=0)
    assert noise.levels.shape == (5, 2)
    np.testing.assert_allclose(noise.levels.mean(axis=0), [0.2, 0.6], rtol=0.15)
    assert abs(noise.neighbour_correlation()) < 0.1, noise.to_dict()


def test_stereo_sigma_of_T_on_independent_noise_is_the_normal_matrix_s():
    """A synthetic rig, independent noise: T's reported 1σ within 10 % of σ² (JᵀJ)⁻¹'s."""
    # the rig of test_stereo: the same views, noise and draws
    obj, ul, ur = stereo_views(12, 0.3, 1)
    res = calibrate_stereo(obj, ul, ur, SIZE)
    A, B, C = res.normal_blocks
    naive = np.sqrt(np.diag(arrowhead_covariance(A, B, C, res.sigma**2)[0]))[-3:]
    np.testing.assert_allclose(res.std["T"], naive, rtol=0.10)
