"""The offset refined by the stereo residuals, against a synthetic rig's true offset.

Corners are exact projections of a smooth board path (rig.synth.motion) at each camera's
own instants plus 0.05 px noise, the right camera 7.4 frames after the left; the refinement
starts from an offset a fiftieth of a frame off (what jerky hand-held motion leaves the
board's motion estimate with).
"""

from __future__ import annotations

import numpy as np
import pytest

from rig.detection.offset_refine import refine_offset
from rig.synth.motion import projected_track, smooth_board_path
from rig.synth.render import default_rig
from rig.targets.boards import parse_board

BOARD = parse_board("chessboard:9x6:0.035")
RIG = default_rig()
FPS = 30.0


def free_running_tracks(path_seed: int, noise_seed: int, n: int, noise: float):
    """Left and right tracks of a smooth path, the right camera 7.4 frames later."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = RIG.R, RIG.T
    path = smooth_board_path(RIG, BOARD, -1.0, 5.0, FPS, 10.0, seed=path_seed)
    rng = np.random.default_rng(noise_seed)
    s = np.arange(n) / FPS
    left = projected_track(path, BOARD, RIG.left, np.eye(4), s, s, noise, rng)
    right = projected_track(path, BOARD, RIG.right, T, s - 7.4 / FPS, s, noise, rng)
    return left, right


@pytest.fixture(scope="module")
def tracks():
    return free_running_tracks(2, 4, 100, 0.05)


@pytest.mark.parametrize("start_error", [-0.02])
def test_refined_offset_is_near_the_truth_and_its_sigma_covers_it(tracks, start_error):
    left, right = tracks
    true = 7.4 / FPS
    got = refine_offset(left, right, true + start_error / FPS, 0.005 / FPS,
                        BOARD.object_points(), RIG.left.image_size, max_views=20)
    err = abs(got.offset - true) * FPS
    assert err < 0.1 * abs(start_error)
    assert err < 3 * got.std * FPS
    assert got.std * FPS < 0.005  # tighter than the motion's
    assert got.steps and "refined by the stereo residuals" in got.message


def test_too_few_pairs_keep_the_motion_estimate(tracks):
    left, right = tracks
    few = type(left)(left.times[:8], left.ids[:8], left.corners[:8])
    got = refine_offset(few, right, 7.4 / FPS, 0.01 / FPS, BOARD.object_points(),
                        RIG.left.image_size)
    assert got.offset == 7.4 / FPS and got.std == 0.01 / FPS
    assert "not refined" in got.message
