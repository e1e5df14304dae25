"""calibrate_camera against the ground truth of synthetic views."""

import numpy as np
import pytest

from calibration import CameraModel, calibrate_camera
from rig.synth.paper_sim import PAPER_CAMERA, WIDE_CAMERA, chessboard_points, simulate_views

NO_SKEW = CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=(768, 576))


@pytest.mark.parametrize("truth", [NO_SKEW, WIDE_CAMERA], ids=["paper", "wide"])
def test_noiseless_views_recover_the_truth(truth):
    obj, img, rv, tv = simulate_views(truth, 8, 0.0, np.random.default_rng(4))
    res = calibrate_camera(obj, img, truth.image_size, model="mao2004")
    np.testing.assert_allclose(res.camera.params, truth.params, atol=1e-6, rtol=1e-8)
    np.testing.assert_allclose(res.rvecs, rv, atol=1e-9)
    np.testing.assert_allclose(res.tvecs, tv, atol=1e-9)
    assert res.rms < 1e-6


def test_zhang_recovers_skew():
    truth = CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0, 0), skew=0.8,
                        image_size=(768, 576))
    obj, img, *_ = simulate_views(truth, 6, 0.0, np.random.default_rng(5))
    res = calibrate_camera(obj, img, truth.image_size, model="zhang2000")
    np.testing.assert_allclose(res.camera.params, truth.params, atol=1e-6)


@pytest.mark.parametrize("model", ["mao2004", "zhang2000"])
def test_schur_trust_region_reaches_scipy_trf_optimum(model):
    obj, img, *_ = simulate_views(PAPER_CAMERA, 12, 0.5, np.random.default_rng(6))
    a = calibrate_camera(obj, img, PAPER_CAMERA.image_size, model=model, method="schur")
    b = calibrate_camera(obj, img, PAPER_CAMERA.image_size, model=model, method="trf")
    assert a.method == "schur" and b.method == "trf"
    # the same optimum: equal cost, and parameters equal to a ten-thousandth of their 1σ
    assert abs(a.rms - b.rms) < 1e-9 * b.rms
    sd = np.array([a.std[k] for k in ("fx", "fy", "cx", "cy", "skew", "k1", "k2", "p1", "p2")])
    assert np.all(np.abs(a.camera.params - b.camera.params) <= 1e-4 * sd + 1e-12)
    np.testing.assert_allclose(a.tvecs, b.tvecs, atol=1e-4 * a.std_tvecs.max())


def test_stage1_starts_closer_than_zhangs_closed_form():
    """The paper's claim: the centre-point start is nearer the truth than Zhang's start,
    which treats the distorted edge points as ideal."""
    rng = np.random.default_rng(7)
    d_mao, d_zhang = [], []
    for _ in range(10):
        obj, img, *_ = simulate_views(NO_SKEW, 10, 0.3, rng)
        m = calibrate_camera(obj, img, NO_SKEW.image_size, model="mao2004")
        z = calibrate_camera(obj, img, NO_SKEW.image_size, model="zhang2000")
        d_mao.append(abs(m.stage1.fx - NO_SKEW.fx) + abs(m.stage1.fy - NO_SKEW.fy))
        d_zhang.append(abs(z.stage1_linear.fx - NO_SKEW.fx) + abs(z.stage1_linear.fy - NO_SKEW.fy))
    assert np.median(d_mao) < np.median(d_zhang)
    assert sum(m.stage1_points[0]) < len(obj[0])  # stage 1 used a centre subset


def test_reported_sigma_matches_the_spread_over_trials():
    """1σ from the Jacobian against the observed spread of 40 seeded trials (same poses)."""
    rng = np.random.default_rng(8)
    X = chessboard_points()
    obj, img0, rv, tv = simulate_views(NO_SKEW, 10, 0.0, rng, X_board=X)
    fx, sig = [], []
    for _ in range(40):
        img = [u + rng.normal(0, 0.5, u.shape) for u in img0]
        r = calibrate_camera(obj, img, NO_SKEW.image_size)
        fx.append(r.camera.fx)
        sig.append(r.std["fx"])
    spread = np.std(fx, ddof=1)
    assert 0.7 < np.median(sig) / spread < 1.4  # 40 trials: the spread itself is ±11 %
    assert abs(np.mean(fx) - NO_SKEW.fx) < 3 * spread / np.sqrt(40) + 0.05


def test_robust_loss_rejects_displaced_corners():
    rng = np.random.default_rng(9)
    obj, img, *_ = simulate_views(NO_SKEW, 10, 0.3, rng)
    clean = calibrate_camera(obj, img, NO_SKEW.image_size)
    bad = [u.copy() for u in img]
    flat = [(v, i) for v in range(len(bad)) for i in range(len(bad[v]))]
    picks = rng.choice(len(flat), int(0.03 * len(flat)), replace=False)
    for p in picks:
        v, i = flat[p]
        a = rng.uniform(0, 2 * np.pi)
        bad[v][i] += rng.uniform(5, 20) * np.array([np.cos(a), np.sin(a)])
    rob = calibrate_camera(obj, bad, NO_SKEW.image_size, loss="huber")
    assert {(r.view, r.index) for r in rob.rejected} == {flat[p] for p in picks}
    assert abs(rob.camera.fx - clean.camera.fx) < 2 * clean.std["fx"]
    assert rob.n_points == clean.n_points - len(picks)
    assert "rejected" in rob.summary()


def test_result_statistics_are_consistent():
    obj, img, *_ = simulate_views(NO_SKEW, 6, 0.4, np.random.default_rng(10))
    r = calibrate_camera(obj, img, NO_SKEW.image_size)
    d = np.concatenate([np.linalg.norm(e, axis=1) for e in r.residuals])
    assert np.isclose(r.rms, np.sqrt(np.mean(d**2)))
    assert np.isclose(r.mean_error, d.mean()) and np.isclose(r.std_error, d.std(ddof=1))
    assert r.per_view_rms.shape == (6,) and r.std_rvecs.shape == (6, 3)
    assert set(r.free_names) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"}
    assert r.nit > 0 and r.nfev >= r.nit and r.stage1_nit > 0


def test_wide_angle_views_whose_stacked_eq12_goes_negative():
    """A wide-angle set (k1 = −0.42) where the plain stacked eq. (12) gives 1/fx² < 0: the
    robust fallback of stage 1 still starts close enough to reach the truth."""
    from calibration.homography import fit_homographies
    from calibration.refine import Observations
    from calibration.stage1 import CentreRule, focal_lengths_from_homographies

    rng = np.random.default_rng(3)
    for _ in range(168):  # trial 167 of the robustness benchmark's sequence
        V = int(rng.integers(5, 21))
        obj, img, *_ = simulate_views(WIDE_CAMERA, V, 0.5, rng)
    obs = Observations.from_lists(obj, img)
    c = np.array([383.5, 287.5])
    sel = CentreRule().select(obs.X[..., :2], obs.uv, obs.mask, c, 480.0)
    Hs = fit_homographies(obs.X[..., :2], obs.uv - c, sel)
    A = Hs / Hs[:, 2:3, 2:3]
    M = np.concatenate([np.stack([A[:, 0, 0] ** 2 - A[:, 0, 1] ** 2,
                                  A[:, 1, 0] ** 2 - A[:, 1, 1] ** 2], 1),
                        np.stack([A[:, 0, 0] * A[:, 0, 1], A[:, 1, 0] * A[:, 1, 1]], 1)])
    b = np.concatenate([A[:, 2, 1] ** 2 - A[:, 2, 0] ** 2, -A[:, 2, 0] * A[:, 2, 1]])
    w = 1 / np.linalg.norm(M, axis=1)
    plain = np.linalg.lstsq(M * w[:, None], b * w, rcond=None)[0]
    assert np.any(plain <= 0)  # the paper's plain least squares fails on this set
    fx, fy = focal_lengths_from_homographies(Hs)
    assert abs(fx - WIDE_CAMERA.fx) < 0.2 * WIDE_CAMERA.fx
    res = calibrate_camera(obj, img, WIDE_CAMERA.image_size)
    assert abs(res.camera.fx - WIDE_CAMERA.fx) < 4 * res.std["fx"]
