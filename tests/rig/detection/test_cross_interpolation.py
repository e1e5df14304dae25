"""Both cameras' frames at the pairs' instants, against a synthetic rig's true corners.

Corners are exact projections (rig.synth.motion) of a smooth board path with an 8 Hz
tremor added (0.8 mm, 2 mrad: a hand's, a quarter cycle per frame at 30 fps) at each
camera's own instants, plus 0.005 px noise; the right camera 7.4 frames after the left.  The
true corners at the pairs' instants are the same projections at those instants.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration.poses import rotation_from_rvec
from rig.detection.cross_interpolation import cross_pairs, cross_weights, pair_cross
from rig.detection.interpolation import pair_interpolated
from rig.synth.motion import projected_track, smooth_board_path
from rig.synth.render import default_rig
from rig.targets.boards import parse_board

BOARD = parse_board("chessboard:9x6:0.035")
RIG = default_rig()
FPS = 30.0
OFFSET = 7.4 / FPS
T_RIGHT_LEFT = np.eye(4)
T_RIGHT_LEFT[:3, :3], T_RIGHT_LEFT[:3, 3] = RIG.R, RIG.T


class _Tremor:
    """``path``'s poses with a small 8 Hz shake of the board (in the left camera's frame)."""

    def __init__(self, path):
        self.path = path

    def poses(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        M = self.path.poses(t).copy()
        for k, tk in enumerate(t):
            wave = np.sin(2 * np.pi * 8.0 * tk + np.array([0.0, 1.3, 2.1]))
            M[k, :3, 3] += 0.0008 * wave
            M[k, :3, :3] = rotation_from_rvec(0.002 * wave[::-1]) @ M[k, :3, :3]
        return M


@pytest.fixture(scope="module")
def scene():
    path = _Tremor(smooth_board_path(RIG, BOARD, -1.0, 5.0, FPS, 10.0, seed=2))
    rng = np.random.default_rng(4)
    s = np.arange(100) / FPS
    left = projected_track(path, BOARD, RIG.left, np.eye(4), s, s, 0.005, rng)
    right = projected_track(path, BOARD, RIG.right, T_RIGHT_LEFT, s - OFFSET, s, 0.005, rng)
    return path, left, right


class _Rig:
    """A first calibration: the true cameras, the rotation turned by ``deg`` about an axis,
    the translation scaled by ``1 + scale``."""

    def __init__(self, deg=0.0, scale=0.0):
        self.left, self.right = RIG.left, RIG.right
        self.R = rotation_from_rvec(np.radians(deg) * np.array([0.6, -0.8, 0.0])) @ RIG.R
        self.T = np.asarray(RIG.T, float) * (1 + scale)


def _disparity_error(pairs, instants, path):
    """RMS (px per coordinate) of the pairs' disparities against the true ones."""
    X = BOARD.object_points()
    d = []
    for k, ids, uv_l, uv_r in pairs:
        M = path.poses(instants[k])[0]
        T = T_RIGHT_LEFT @ M
        true_l = RIG.left.project(X @ M[:3, :3].T + M[:3, 3])
        true_r = RIG.right.project(X @ T[:3, :3].T + T[:3, 3])
        d.append((uv_r - uv_l) - (true_r - true_l)[ids])
    return float(np.sqrt(np.mean(np.concatenate(d) ** 2)))


def test_weights_reproduce_the_motion_and_cancel_a_linear_mapping_error():
    rng = np.random.default_rng(0)
    s_own = np.arange(-2, 4) - 0.2
    s_map = np.arange(-3, 3) + 0.2
    w, residual = cross_weights(s_own, s_map)
    w_own, w_map = w[:6], w[6:]
    assert w_own.sum() == pytest.approx(1.0, abs=1e-9)
    assert w_map.sum() == pytest.approx(0.0, abs=1e-9)
    assert (w_map * s_map).sum() == pytest.approx(0.0, abs=1e-9)
    # a degree-7 motion, the mapped frames off by a line: f(0) exactly, no residual
    c = rng.normal(size=8)
    f = np.polynomial.polynomial.polyval
    samples = np.concatenate([f(s_own, c), f(s_map, c) + 3.0 - 0.7 * s_map])
    assert w @ samples == pytest.approx(c[0], abs=1e-9)
    assert np.abs(residual @ samples).max() < 1e-9
    assert w @ w < 0.84  # less noise than the quintic through six own frames


@pytest.fixture(scope="module")
def own(scene):
    _, left, right = scene
    return pair_interpolated(left, right, OFFSET, 0.0, object_points=BOARD.object_points())


def test_both_cameras_frames_follow_a_tremor_the_own_frames_cannot(scene, own):
    path, left, right = scene
    pairs, _, info = own
    got = cross_pairs(left, right, OFFSET, pairs, info.instants, info.velocity,
                      _Rig(0.05, 0.005), BOARD.object_points())
    before = _disparity_error(pairs, info.instants, path)
    after = _disparity_error(got.pairs, info.instants, path)
    assert got.n_kept_own < 0.2 * len(pairs)
    assert after < 0.5 * before
    # the fit's misfit sees the tremor the window cannot follow: as large as the error
    assert np.nanmedian(list(got.misfit_px.values())) < 3 * before
    for k, _ids, _, uv_r in got.pairs:
        assert got.velocity[k][1].shape == uv_r.shape


def test_a_wrong_first_rig_barely_moves_the_pairs(scene, own):
    path, left, right = scene
    pairs, _, info = own
    X = BOARD.object_points()
    exact = cross_pairs(left, right, OFFSET, pairs, info.instants, info.velocity, _Rig(), X)
    off = cross_pairs(left, right, OFFSET, pairs, info.instants, info.velocity,
                      _Rig(0.3, 0.03), X)
    # 0.3° moves the mapped corners by ~4 px; the pairs move by a hundredth of that or
    # less (measured 0.5 %), so a first rig from the own tracks' pairs (~0.01° off) leaks
    # nothing the noise does not dwarf, and a second pass mends a worse one
    px = np.radians(0.3) * RIG.right.fx
    moved = np.sqrt(np.mean(np.concatenate(
        [np.concatenate([a[3] - b[3], a[2] - b[2]]) for a, b in
         zip(exact.pairs, off.pairs, strict=True)]) ** 2))
    assert moved < 0.02 * px
    leak = (_disparity_error(off.pairs, info.instants, path)
            - _disparity_error(exact.pairs, info.instants, path))
    assert leak < 0.01 * px


def test_pair_cross_calibrates_its_own_first_rig(scene, own):
    path, left, right = scene
    pairs, dropped, info = pair_cross(left, right, OFFSET, 0.0, BOARD.object_points(),
                                      RIG.left.image_size, max_views=20)
    assert info.cross is not None and info.cross.iterations == 2
    assert "both cameras' frames" in info.text()
    assert info.to_dict()["cross_passes"] == 2
    assert _disparity_error(pairs, info.instants, path) < \
        0.5 * _disparity_error(own[0], own[2].instants, path)


def test_the_fits_slope_is_the_board_s_true_image_speed(scene, own):
    path, left, right = scene
    pairs, _, info = own
    got = cross_pairs(left, right, OFFSET, pairs, info.instants, info.velocity, _Rig(),
                      BOARD.object_points())
    X = BOARD.object_points()
    errs = []
    for k, ids, _, _ in got.pairs[::5]:
        tq, dt = info.instants[k], 1e-4
        M0, M1 = path.poses(np.array([tq - dt, tq + dt]))
        v = []
        for cam, T in ((RIG.left, np.eye(4)), (RIG.right, T_RIGHT_LEFT)):
            a, b = T @ M0, T @ M1
            d = (cam.project(X @ b[:3, :3].T + b[:3, 3])
                 - cam.project(X @ a[:3, :3].T + a[:3, 3]))[ids] / (2 * dt * FPS)
            v.append(np.mean(np.sum(d ** 2, axis=1)))
        errs.append(got.speed_px[k] / np.sqrt(np.mean(v)) - 1)
    assert np.max(np.abs(errs)) < 0.02


def test_pairs_too_fast_for_the_blur_are_left_out_and_counted(scene):
    _, left, right = scene
    X = BOARD.object_points()
    every, _, info_all = pair_cross(left, right, OFFSET, 0.0, X, RIG.left.image_size,
                                    stereo=_Rig(), iterations=1, max_speed_px=np.inf)
    assert info_all.cross.n_blurred == 0
    speed = info_all.cross.speed_px
    lim = 1.5 * np.median(list(speed.values()))
    pairs, dropped, info = pair_cross(left, right, OFFSET, 0.0, X, RIG.left.image_size,
                                      stereo=_Rig(), iterations=1)
    assert info.cross.max_speed_px == pytest.approx(max(4.0, lim))
    fast = {k for k, v in speed.items() if v > info.cross.max_speed_px}
    assert 0 < len(fast) < 0.5 * len(every)
    assert {p[0] for p in pairs} == {p[0] for p in every} - fast
    assert info.cross.n_blurred == len(fast)
    assert {k for k, why in dropped if "motion blur" in why} == fast
    assert not fast & set(info.velocity) and not fast & set(info.cross.weights)
    assert f"{len(fast)} pairs left out, the board too fast" in info.text()
    assert info.to_dict()["left_out_blur"] == len(fast)
