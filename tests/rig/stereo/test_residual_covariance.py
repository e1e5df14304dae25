"""The rig's covariance from its residuals, against a Monte Carlo of whole calibrations.

A synthetic rig (rig.synth) sees a board along a smooth path; each view's corners get, in
each camera, an error smooth over the board (an offset and a gradient drawn per view and
camera, as motion blur gives) besides 0.01 px of independent noise.  Calibrating 40 such
draws gives the spread of the rig's translation and rotation; the covariance the refinement
reports (its noise taken as independent per corner) misses most of it, the residuals'
(rig.stereo.residual_covariance) must find it.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import calibrate_stereo
from calibration.poses import rvec_from_rotation
from rig.stereo.residual_covariance import (
    residual_covariance,
    view_influences,
    with_residual_covariance,
)
from rig.synth.motion import projected_track, smooth_board_path
from rig.synth.render import default_rig
from rig.targets.boards import parse_board

BOARD = parse_board("chessboard:9x6:0.035")
RIG = default_rig()
FPS = 30.0


@pytest.fixture(scope="module")
def exact_views():
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = RIG.R, RIG.T
    path = smooth_board_path(RIG, BOARD, -1.0, 8.0, FPS, 10.0, seed=5)
    s = np.arange(0, 200, 10) / FPS
    rng = np.random.default_rng(0)
    left = projected_track(path, BOARD, RIG.left, np.eye(4), s, s, 0.0, rng)
    right = projected_track(path, BOARD, RIG.right, T, s, s, 0.0, rng)
    X = BOARD.object_points()
    views = [(X[i], a, b) for i, a, j, b in zip(left.ids, left.corners, right.ids,
                                                right.corners, strict=True)
             if len(i) == len(X) and len(j) == len(X)]
    return [list(v) for v in zip(*views, strict=True)]


def _smooth_error(X, rng, size):
    """An offset and a gradient over the board (px), drawn once per view and camera."""
    xy = (X[:, :2] - X[:, :2].mean(axis=0)) / np.ptp(X[:, :2], axis=0).max()
    return rng.normal(0, size, 2) + xy @ rng.normal(0, size, (2, 2))


def test_the_residuals_find_the_spread_of_smooth_errors(exact_views):
    obj, uv_l, uv_r = exact_views
    rng = np.random.default_rng(1)
    T_true = np.asarray(RIG.T, float).reshape(3)
    u = T_true / np.linalg.norm(T_true)
    base, rot, model_sd, resid_sd, rot_model, rot_resid = [], [], [], [], [], []
    for _ in range(40):
        left = [a + _smooth_error(X, rng, 0.04) + rng.normal(0, 0.01, a.shape)
                for X, a in zip(obj, uv_l, strict=True)]
        right = [b + _smooth_error(X, rng, 0.04) + rng.normal(0, 0.01, b.shape)
                 for X, b in zip(obj, uv_r, strict=True)]
        res = calibrate_stereo(obj, left, right, RIG.left.image_size, flat_board=True)
        base.append(u @ np.asarray(res.T, float).reshape(3))
        rot.append(rvec_from_rotation(res.R @ RIG.R.T))
        # views a path apart: each its own (NaN times, no view correlated with another)
        raised, info = with_residual_covariance(res, obj, left, right,
                                                np.full(len(obj), np.nan), 12.0)
        model_sd.append(info["baseline_std_before"])
        resid_sd.append(info["baseline_std_after"])
        rot_model.append(np.trace(np.asarray(res.covariance)[-6:-3, -6:-3]))
        rot_resid.append(np.trace(np.asarray(raised.covariance)[-6:-3, -6:-3]))
    spread = float(np.std(base, ddof=1))
    rot_spread = float(np.trace(np.cov(np.array(rot).T)))
    # independent noise is what the refinement's σ assumes: it misses the smooth errors
    # (measured: the baseline's 1σ 0.59 of the spread, the rotation's variance 0.73)
    assert np.sqrt(np.mean(np.square(model_sd))) < 0.7 * spread
    assert np.mean(rot_model) < 0.85 * rot_spread
    # the residuals' 1σ (never below the model's) is the spread, within the Monte Carlo's
    # own uncertainty (40 draws: ±11 % on a standard deviation; measured 0.86 and 1.05)
    assert np.sqrt(np.mean(np.square(resid_sd))) == pytest.approx(spread, rel=0.25)
    assert np.mean(rot_resid) == pytest.approx(rot_spread, rel=0.3)


def test_the_kernel_correlates_views_close_in_time_only():
    rng = np.random.default_rng(2)
    g = rng.normal(size=(6, 3))
    alone = residual_covariance(g, np.full(6, np.nan), 12.0)
    assert np.allclose(alone, g.T @ g * 6 / 5)
    far = residual_covariance(g, np.arange(6) * 100.0, 12.0)
    assert np.allclose(far, alone)
    near = residual_covariance(g, np.zeros(6), 12.0)  # all at one instant: one view
    s = g.sum(axis=0)
    assert np.allclose(near, np.outer(s, s) * 6 / 5)
    # positive semi-definite for any spacing
    t = np.sort(rng.uniform(0, 30, 6))
    assert np.linalg.eigvalsh(residual_covariance(g, t, 12.0)).min() > -1e-12


def test_view_influences_sum_to_zero_at_the_optimum(exact_views):
    obj, uv_l, uv_r = exact_views
    rng = np.random.default_rng(3)
    left = [a + rng.normal(0, 0.05, a.shape) for a in uv_l]
    right = [b + rng.normal(0, 0.05, b.shape) for b in uv_r]
    res = calibrate_stereo(obj, left, right, RIG.left.image_size, flat_board=True)
    g = view_influences(res, obj, left, right)
    assert np.abs(g.sum(axis=0)).max() < 1e-6 * np.abs(g).max()


def test_view_influences_of_true_errors_sum_to_the_rig_s_error(exact_views):
    obj, uv_l, uv_r = exact_views
    rng = np.random.default_rng(4)
    dl = [rng.normal(0, 0.05, a.shape) for a in uv_l]
    dr = [rng.normal(0, 0.05, b.shape) for b in uv_r]
    left = [a + d for a, d in zip(uv_l, dl, strict=True)]
    right = [b + d for b, d in zip(uv_r, dr, strict=True)]
    res = calibrate_stereo(obj, left, right, RIG.left.image_size, flat_board=True)
    E = np.zeros((len(obj), 4, len(obj[0])))
    for v in range(len(obj)):
        E[v, :2], E[v, 2:] = dl[v].T, dr[v].T
    g = view_influences(res, obj, left, right, errors=E)
    T_err = np.asarray(res.T, float).reshape(3) - np.asarray(RIG.T, float).reshape(3)
    # first order: the sum is the translation's error to a few per cent of it
    assert np.linalg.norm(g.sum(axis=0)[-3:] - T_err) < 0.05 * np.linalg.norm(T_err)
