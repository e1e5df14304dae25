"""A rendered fisheye stereo pair: the renderer's fisheye, detection on it, the two-stage
fisheye calibration, rectification into pinhole views and triangulation (slow: the fisheye's
per-sample undistortion of two 768 × 576 grids and 20 renders take ~30 s)."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import calibrate_stereo
from rig.stereo.rectify import rectify, vertical_disparity
from rig.stereo.rig import StereoRig
from rig.stereo.triangulate import triangulate
from rig.synth.render import random_board_poses, render_stereo
from rig.targets import detect
from rig.targets.boards import parse_board
from tests.rig.stereo.test_fisheye_pair import LEFT, R_TRUE, RIGHT, T_TRUE


@pytest.mark.slow
def test_rendered_fisheye_pair_calibrates_rectifies_and_triangulates():
    rig_true = StereoRig(LEFT, RIGHT, R_TRUE, T_TRUE)
    board = parse_board("chessboard:9x6:0.035")
    X_board = board.object_points()
    obj, left, right, X_left = [], [], [], []
    for k, M in enumerate(random_board_poses(rig_true, board, 12, seed=5,
                                             distance=(0.35, 0.7))):
        img_l, img_r = render_stereo(rig_true, M, board, noise_sigma=1.0, rng=k)
        d_l, d_r = detect(img_l, board), detect(img_r, board)
        if not (d_l.found and d_r.found):
            continue
        ids = np.intersect1d(d_l.ids, d_r.ids)
        obj.append(X_board[ids])
        left.append(d_l.corners[np.searchsorted(d_l.ids, ids)])
        right.append(d_r.corners[np.searchsorted(d_r.ids, ids)])
        X_left.append(X_board[ids] @ M[:3, :3].T + M[:3, 3])
    assert len(obj) >= 10
    res = calibrate_stereo(obj[:7], left[:7], right[:7], LEFT.image_size, lens="fisheye")
    assert res.rms < 0.1
    np.testing.assert_allclose(res.left.params[:4], LEFT.params[:4], atol=0.5)
    rig = StereoRig(res.left, res.right, res.R, res.T)
    uv_l, uv_r, X_true = (np.concatenate(v[7:]) for v in (left, right, X_left))
    # held-out rendered corners: rectified pinhole views put them on the same rows
    assert vertical_disparity(rig, uv_l, uv_r, rectify(rig, alpha=0.0)).max_abs <= 0.1
    # triangulated within the covariance of the detector's noise (measured against the
    # projection of the true points): Mahalanobis² is χ²(3), mean 3
    err = np.concatenate([uv_l - LEFT.project(X_true),
                          uv_r - RIGHT.project(X_true @ R_TRUE.T + T_TRUE)])
    sigma = float(np.sqrt(np.mean(err**2)))
    tri = triangulate(rig_true, uv_l, uv_r, pixel_sigma=sigma)
    e = tri.X_left - X_true
    m2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(tri.cov_left), e)
    assert 2.4 < m2.mean() < 3.6
    # and the rig calibrated from 7 views within twice the true rig's error (measured 1.65×:
    # the calibration's own error, which the pixel covariance does not carry, adds to it)
    e_cal = triangulate(rig, uv_l, uv_r, pixel_sigma=sigma).X_left - X_true
    assert np.median(np.linalg.norm(e_cal, axis=1)) < 2.0 * np.median(np.linalg.norm(e, axis=1))
