"""The board warp (:mod:`calibration.board_warp`): mrcal's two-parameter paraboloid estimated
with everything else.

Oracles: finite differences of the residuals (the analytic Jacobian columns), the synthetic
camera's ground truth over many noise seeds (the warp recovered within its σ, z ~ N(0, 1);
the intrinsics unbiased where a flat-board fit is biased), a flat board (warp within its σ
of 0).
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import CameraModel, calibrate_camera, calibrate_stereo
from calibration.board_warp import WARP_NAMES, BoardWarp, board_extent, warp_basis
from calibration.calibrate import free_parameters
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from calibration.projection_uncertainty import camera_covariance, projection_uncertainty
from calibration.refine import BundleProblem, Observations
from calibration.stereo import StereoProblem
from rig.synth.paper_sim import chessboard_points, simulate_views

SIZE = (768, 576)
CAM = CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=SIZE)
#: 1.0 mm and −0.6 mm of warp on the 10 × 7, 25 mm board (metres).
WARP = np.array([1.0e-3, -0.6e-3])
INTRINSICS = ("fx", "fy", "cx", "cy")


def test_the_basis_is_mrcals_paraboloid():
    X = chessboard_points()
    ext = board_extent(X)
    b = warp_basis(X, ext)
    # the board's corners at x̂, ŷ = ±1 have no warp, its middle lines the full coefficient
    xn = 2 * (X[:, 0] - ext[0]) / (ext[1] - ext[0]) - 1
    yn = 2 * (X[:, 1] - ext[2]) / (ext[3] - ext[2]) - 1
    np.testing.assert_allclose(b, np.column_stack([1 - xn**2, 1 - yn**2]), atol=1e-12)
    assert b.min() >= -1e-12 and b.max() <= 1 + 1e-12


def _numeric(f, x, h=1e-7):
    cols = []
    for k in range(len(x)):
        e = np.zeros_like(x)
        e[k] = h * max(1.0, abs(x[k]))
        cols.append((f(x + e) - f(x - e)) / (2 * e[k]))
    return np.array(cols).T


def test_bundle_jacobian_columns_match_finite_differences():
    rng = np.random.default_rng(4)
    obj, img, rv, tv = simulate_views(CAM, 3, 0.2, rng, warp=WARP)
    obs = Observations.from_lists(obj, img)
    free = free_parameters("mao2004")
    problem = BundleProblem(obs, CAM.params, free, warp=BoardWarp.of(obs.X, obs.mask))
    x = problem.pack(CAM.params, rv, tv, WARP)
    J = problem.dense_jacobian(x)
    Jn = _numeric(problem.residuals, x)
    m = int(free.sum())
    np.testing.assert_allclose(J[:, m:m + 2], Jn[:, m:m + 2], rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(J, Jn, rtol=1e-5, atol=1e-3)
    # the Schur solver's blocks are the same Jacobian's
    _, A, *_ = problem.normal_blocks(x)
    np.testing.assert_allclose(A, J[:, :m + 2].T @ J[:, :m + 2], rtol=1e-10)


def test_stereo_gradient_matches_finite_differences():
    rng = np.random.default_rng(5)
    obj, img, rv, tv = simulate_views(CAM, 4, 0.2, rng, warp=WARP)
    obs = Observations.from_lists(obj, img)
    free = free_parameters("mao2004")
    p_r = CAM.params * 1.01
    problem = StereoProblem(obs, obs.uv + 1.0, CAM.params, p_r, free, free,
                            warp=BoardWarp.of(obs.X, obs.mask))
    x = problem.pack(CAM.params, p_r, np.array([0.01, 0.02, 0.03]), np.array([-0.1, 0, 0.01]),
                     rv, tv, WARP)
    _, _, _, _, g_i, g_p = problem.normal_blocks(x)
    g = np.concatenate([g_i, g_p.ravel()])
    gn = _numeric(lambda y: np.array([problem.cost(y)]), x, 1e-6)[0]
    np.testing.assert_allclose(g, gn, rtol=1e-6, atol=1e-6 * np.abs(g).max())


def _trials(warp, seeds: int = 24):
    """z of the warp and of fx fy cx cy (warp fit and flat fit) over noise and pose seeds."""
    z_warp, z_int, z_flat = [], [], []
    for seed in range(seeds):
        obj, img, *_ = simulate_views(CAM, 12, 0.2, np.random.default_rng(seed), warp=warp)
        r = calibrate_camera(obj, img, SIZE)
        f = calibrate_camera(obj, img, SIZE, flat_board=True)
        truth = np.zeros(2) if warp is None else warp
        z_warp.append((r.board_warp.coefficients - truth) / r.board_warp.std)
        z_int.append([(r.camera.params[k] - CAM.params[k]) / r.std[n]
                      for k, n in enumerate(INTRINSICS)])
        # the flat fit's error in the warp fit's σ: the flat fit's own σ grows with the
        # correlated residuals the unmodelled warp leaves (the noise model's honesty), so its
        # bias is measured against what the data can tell
        z_flat.append([(f.camera.params[k] - CAM.params[k]) / r.std[n]
                       for k, n in enumerate(INTRINSICS)])
        assert f.board_warp is None and "board warp" not in f.summary()
    return np.array(z_warp), np.array(z_int), np.array(z_flat)


def test_warp_is_recovered_within_its_sigma_and_the_intrinsics_unbiased():
    """Measured over 30 seeds: warp z mean −0.02 / +0.03, std 1.03 / 0.97; the warp fit's
    fx fy cx cy mean z −0.35 −0.40 −0.08 +0.13, the flat fit's +4.4 +5.8 −0.6 −0.1."""
    z_warp, z_int, z_flat = _trials(WARP)
    n = len(z_warp)
    assert np.all(np.abs(z_warp.mean(axis=0)) < 3 / np.sqrt(n)), z_warp.mean(axis=0)
    assert np.all((0.7 < z_warp.std(axis=0)) & (z_warp.std(axis=0) < 1.3)), z_warp.std(axis=0)
    # unbiased: each intrinsic's mean z within 3 standard errors of 0
    se = np.sqrt((z_int**2).mean(axis=0) / n)
    assert np.all(np.abs(z_int.mean(axis=0)) < 3 * se), (z_int.mean(axis=0), se)
    # the flat fit is biased by the same warp: fx and fy beyond 3σ on average
    assert np.abs(z_flat.mean(axis=0)).max() > 3, z_flat.mean(axis=0)


def test_a_flat_board_gets_a_warp_within_its_sigma_of_zero():
    z_warp, z_int, z_flat = _trials(None, seeds=16)
    assert np.abs(z_warp).max() < 3.5, z_warp
    assert np.all((0.6 < z_warp.std(axis=0)) & (z_warp.std(axis=0) < 1.4)), z_warp.std(axis=0)
    # holding a flat board flat or not changes the intrinsics by a fraction of their σ
    assert np.abs(z_int - z_flat).max() < 1.0


def test_the_covariance_carries_the_warp_block():
    """The normal blocks cover the warp (named), the intrinsics' σ grows by marginalising it,
    and so does the projection uncertainty (a flat board, so that both fits end at nearly
    the same optimum)."""
    obj, img, *_ = simulate_views(CAM, 10, 0.2, np.random.default_rng(8))
    r = calibrate_camera(obj, img, SIZE)
    f = calibrate_camera(obj, img, SIZE, flat_board=True)
    m = len(r.free_names)
    assert r.shared_names == r.free_names + WARP_NAMES
    assert r.normal_blocks[0].shape == (m + 2, m + 2) and r.covariance.shape == (m, m)
    # the same noise in both: compare the σ per unit σ of the fit
    for n in INTRINSICS:
        assert r.std[n] / r.sigma >= f.std[n] / f.sigma * 0.999
    uv = np.array([[380.0, 280.0], [50.0, 40.0], [700.0, 500.0]])
    s_w = projection_uncertainty(camera_covariance(r), uv, 0.5) / r.sigma
    s_f = projection_uncertainty(camera_covariance(f), uv, 0.5) / f.sigma
    assert np.all(s_w >= 0.98 * s_f)
    d = r.to_dict()["board_warp"]
    np.testing.assert_allclose(d["coefficients"], r.board_warp.coefficients)


def _stereo_views(n: int, rng, warp):
    """Left views of a warped board and their right pixels through a known rig."""
    obj, img_l, rv, tv = simulate_views(CAM, 3 * n, 0.2, rng, warp=warp)
    R_rl = rotation_from_rvec(np.array([0.01, -0.02, 0.005]))
    T_rl = np.array([-0.06, 0.0, 0.0])
    right = CameraModel(845, 798, 390, 284, dist=(0.18, 0.09, -0.0008, 0.0015), image_size=SIZE)
    X = chessboard_points()
    X_true = X.copy()
    X_true[:, 2] += warp_basis(X, board_extent(X)) @ warp
    img_r = []
    for r_v, t_v in zip(rv, tv, strict=True):
        R_rb = R_rl @ rotation_from_rvec(r_v)
        uv = right.project_points(X_true, rvec_from_rotation(R_rb), R_rl @ t_v + T_rl)
        img_r.append(uv + rng.normal(0, 0.2, uv.shape))
    inside = [k for k, uv in enumerate(img_r)
              if np.all((uv > 0) & (uv < np.array(SIZE) - 1))][:n]
    assert len(inside) == n
    return ([obj[k] for k in inside], [img_l[k] for k in inside], [img_r[k] for k in inside],
            T_rl)


@pytest.mark.parametrize("seed", [0, 1])
def test_stereo_recovers_one_warp_for_both_cameras(seed):
    obj, img_l, img_r, T_rl = _stereo_views(12, np.random.default_rng(seed), WARP)
    s = calibrate_stereo(obj, img_l, img_r, SIZE)
    w = s.board_warp
    assert np.all(np.abs(w.coefficients - WARP) < 3 * w.std), (w.coefficients, w.std)
    k = list(s.covariance_names).index("warp.x")
    np.testing.assert_allclose(np.sqrt(np.diag(s.covariance))[k:k + 2], w.std)
    assert np.all(np.abs(s.T - T_rl) < 4 * s.std["T"])
    assert "board warp" in s.summary()
    flat = calibrate_stereo(obj, img_l, img_r, SIZE, flat_board=True)
    assert flat.board_warp is None and "warp.x" not in flat.covariance_names
