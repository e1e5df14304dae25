"""Time alignment of free-running cameras against a synthetic rig's ground truth.

The corners are the exact projections of a smooth board path (rig.synth.motion) at each
camera's own frame instants, plus Gaussian noise: the true offset, the true corners at any
instant and a synchronized calibration of the same views are all known.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import CalibrationError, calibrate_stereo
from calibration.poses import rvec_from_rotation
from rig.stereo.sync import (
    SyncError,
    Track,
    board_poses,
    body_velocities,
    estimate_offset,
    interpolate_track,
    pair_at_instants,
)
from rig.synth.motion import projected_track, smooth_board_path
from rig.synth.render import default_rig
from rig.targets.boards import parse_board

BOARD = parse_board("chessboard:9x6:0.035")
RIG = default_rig()
T_RIGHT_LEFT = np.eye(4)
T_RIGHT_LEFT[:3, :3], T_RIGHT_LEFT[:3, 3] = RIG.R, RIG.T


@pytest.fixture(scope="module")
def path():
    return smooth_board_path(RIG, BOARD, -1.0, 5.0, 30.0, speed_px=10.0, seed=1)


def _track(path, camera, T_cam_left, instants, stamps, sigma, rng) -> Track:
    return projected_track(path, BOARD, camera, T_cam_left, instants, stamps, sigma, rng)


def _velocities(track: Track, camera):
    X = BOARD.object_points()
    rv, tv = board_poses(camera, [X[i] for i in track.ids], track.corners)
    return body_velocities(track.times, rv, tv, 0.3)


def _streams(path, offset, fps_l=30.0, fps_r=30.0, n=120, sigma=0.05, seed=0):
    rng = np.random.default_rng(seed)
    s_l = np.arange(n) / fps_l
    s_r = np.arange(int(round(n * fps_r / fps_l))) / fps_r
    left = _track(path, RIG.left, np.eye(4), s_l, s_l, sigma, rng)
    right = _track(path, RIG.right, T_RIGHT_LEFT, s_r - offset, s_r, sigma, rng)
    return left, right


def test_body_velocities_do_not_depend_on_the_extrinsics(path):
    """The board's body-frame velocity is the same through both cameras (noise-free)."""
    left, right = _streams(path, 0.0, n=60, sigma=0.0)
    t_l, v_l = _velocities(left, RIG.left)
    t_r, v_r = _velocities(right, RIG.right)
    assert len(t_l) > 40
    np.testing.assert_allclose(t_l, t_r)
    np.testing.assert_allclose(v_l, v_r, atol=1e-6 * np.abs(v_l).max())
    # and it is the path's own: finite differences of the true poses
    M = path.poses(left.times[:2])
    R_a_b = M[0, :3, :3].T @ M[1, :3, :3]
    np.testing.assert_allclose(v_l[0, :3], rvec_from_rotation(R_a_b) * 30.0, atol=1e-6)


@pytest.mark.parametrize("frames", [7.4, -3.25])
def test_offset_recovered_to_a_small_fraction_of_a_frame(path, frames):
    fps = 30.0
    left, right = _streams(path, frames / fps)
    t_l, v_l = _velocities(left, RIG.left)
    t_r, v_r = _velocities(right, RIG.right)
    est = estimate_offset(t_l, v_l, t_r, v_r, period=1 / fps)
    assert abs(est.offset_frames - frames) <= 0.05
    assert est.coarse * fps == pytest.approx(round(frames), abs=1)
    # the 1σ is honest: the error is within 4σ, and σ itself is a small fraction of a frame
    assert abs(est.offset_frames - frames) <= 4 * est.std_frames + 0.005
    assert est.std_frames < 0.02


def test_different_frame_rates_pair_by_time(path):
    """25 fps left, 30 fps right, 0.1 s apart: the pairs' right corners are the truth."""
    offset = 0.1
    left, right = _streams(path, offset, fps_l=25.0, fps_r=30.0, n=100, sigma=0.02)
    t_l, v_l = _velocities(left, RIG.left)
    t_r, v_r = _velocities(right, RIG.right)
    est = estimate_offset(t_l, v_l, t_r, v_r, period=1 / 25.0)
    assert abs(est.offset - offset) * 25.0 <= 0.01
    pairs, dropped = pair_at_instants(left, right, est.offset)
    assert len(pairs) > 60
    X = BOARD.object_points()
    err = []
    for k, ids, _, uv_r in pairs:
        T = T_RIGHT_LEFT @ path.poses([left.times[k]])[0]
        d = uv_r - RIG.right.project(X[ids] @ T[:3, :3].T + T[:3, 3])
        err.append(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))
    assert np.median(err) < 0.05  # px RMS per view; noise 0.02 px, a 10 px/frame board


def _calibrate(pairs):
    X = BOARD.object_points()
    sel = pairs[:: max(1, len(pairs) // 40)]
    return calibrate_stereo([X[p[1]] for p in sel], [p[2] for p in sel], [p[3] for p in sel],
                            RIG.left.image_size)


def test_auto_sync_matches_a_synchronized_calibration(path):
    """7.4 frames apart: estimate, interpolate, calibrate; compare with the same views
    recorded in sync (the acceptance figures of issue 9)."""
    fps, frames = 30.0, 7.4
    left, right = _streams(path, frames / fps, sigma=0.0)
    t_l, v_l = _velocities(left, RIG.left)
    t_r, v_r = _velocities(right, RIG.right)
    est = estimate_offset(t_l, v_l, t_r, v_r, period=1 / fps)
    assert abs(est.offset_frames - frames) <= 0.05
    pairs, _ = pair_at_instants(left, right, est.offset)
    in_sync = _track(path, RIG.right, T_RIGHT_LEFT, left.times, left.times, 0.0,
                     np.random.default_rng(0))
    sync_pairs = [(k, ids, uv_l, in_sync.corners[k][ids]) for k, ids, uv_l, _ in pairs]
    got, ref = _calibrate(pairs), _calibrate(sync_pairs)
    assert abs(np.linalg.norm(got.T) / np.linalg.norm(ref.T) - 1) <= 0.002
    assert np.degrees(np.linalg.norm(rvec_from_rotation(got.R @ ref.R.T))) <= 0.05
    assert abs(got.left.fx / ref.left.fx - 1) <= 0.003
    assert abs(got.right.fx / ref.right.fx - 1) <= 0.003
    # and pairing frame i with frame i instead fails or is far off (the reason for all this)
    naive = [(k, left.ids[k], left.corners[k], right.corners[k]) for k, *_ in pairs
             if len(right.ids[k])]
    try:
        bad = _calibrate(naive)
    except CalibrationError:
        return
    assert abs(np.linalg.norm(bad.T) / np.linalg.norm(ref.T) - 1) > 0.01


def test_unsafe_instants_are_dropped_with_their_reason(path):
    left, right = _streams(path, 0.4 / 30.0, n=60, sigma=0.0)
    right.ids[20], right.corners[20] = np.zeros(0, int), np.zeros((0, 2))  # board not found
    gap = np.delete(np.arange(len(right.times)), 40)  # a dropped frame: a gap in the stamps
    right = Track(right.times[gap], [right.ids[i] for i in gap],
                  [right.corners[i] for i in gap])
    pairs, dropped = pair_at_instants(left, right, 0.4 / 30.0)
    why = dict(dropped)
    assert "no board" in why[20] and "no board" in why[19]
    assert "gap in stamps" in why[39] and "gap in stamps" in why[40]
    assert {k for k, *_ in pairs}.isdisjoint({19, 20, 39, 40})
    # fast motion: every 6th frame only, the board moves ~60 px between frames
    keep = np.arange(0, 36, 6)
    fast = Track(right.times[keep], [right.ids[i] for i in keep],
                 [right.corners[i] for i in keep])
    ids, uv, reason = interpolate_track(fast, fast.times[2] + 0.05, max_step_px=25.0)
    assert ids is None and reason.startswith("fast motion")


def test_uniform_motion_cannot_fix_the_offset():
    """A board turning at a constant rate looks the same at every offset: refused."""
    t = np.arange(100) / 30.0
    v = np.tile([0.2, 0.0, 0.1, 0.05, 0.0, 0.0], (100, 1))
    v_l, v_r = (v + np.random.default_rng(s).normal(0, 1e-3, v.shape) for s in (0, 1))
    with pytest.raises(SyncError, match="does not fix the time offset"):
        estimate_offset(t, v_l, t, v_r, period=1 / 30.0)
