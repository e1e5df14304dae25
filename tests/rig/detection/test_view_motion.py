"""The board's image motion at the kept views (rig.detection.view_motion): which frames,
how exact, and when the user is told the motion is too jerky."""

from __future__ import annotations

import numpy as np
import pytest

from rig.detection.results import CameraDetections, CameraView
from rig.detection.view_motion import (
    MAX_DISAGREEMENT,
    ViewMotion,
    rolling_warning,
    velocity_frames,
    view_image_velocities,
)
from rig.targets.boards import parse_board

FPS = 30.0


def test_the_frames_are_the_most_central_available():
    assert velocity_frames(5, [2, 3, 4, 6, 7, 8]) == [2, 3, 4, 5, 6, 7, 8]
    assert velocity_frames(5, [2, 3, 4, 6, 7]) == [3, 4, 5, 6, 7]
    assert velocity_frames(5, [3, 4, 6, 7]) == [3, 4, 5, 6, 7]
    assert velocity_frames(5, [3, 4, 6]) == [4, 5, 6]
    assert velocity_frames(5, [6, 7]) == [5, 6, 7]  # one-sided, two neighbours
    assert velocity_frames(5, [3, 4]) == [3, 4, 5]
    assert velocity_frames(5, [6]) == [5, 6]


def _detections(track, frames, kept):
    """CameraDetections of corners ``track(t) -> (N, 2)`` at ``frames``, keeping ``kept``."""
    board = parse_board("chessboard:4x3:0.03")
    ids = np.arange(board.n_points)
    views = {f: CameraView(f, ids, track(f / FPS), board.object_points(), f"#{f}")
             for f in frames}
    return CameraDetections(board=board, views=[views[k] for k in kept], usable=list(frames),
                            rejected=[], coverage={}, image_size=(640, 480),
                            n_frames=max(frames) + 1,
                            neighbours={k: [views[f] for f in frames if abs(f - k) <= 2]
                                        for k in kept})


def test_a_quartic_motion_is_measured_exactly_with_five_frames():
    rng = np.random.default_rng(1)
    base = rng.uniform(100, 500, (12, 2))

    def track(t):  # a translation quartic in time, plus a shear growing linearly
        shift = np.array([300.0, -120.0]) * t + np.array([80.0, 40.0]) * t**2 \
            + np.array([-50.0, 30.0]) * t**3 + np.array([20.0, 10.0]) * t**4
        return base + shift + 0.2 * t * base[:, ::-1]

    t = 10 / FPS
    truth = (np.array([300.0, -120.0]) + 2 * np.array([80.0, 40.0]) * t
             + 3 * np.array([-50.0, 30.0]) * t**2 + 4 * np.array([20.0, 10.0]) * t**3
             + 0.2 * base[:, ::-1])
    motion = view_image_velocities(_detections(track, range(6, 15), [10, 14]),
                                   np.arange(20) / FPS)
    np.testing.assert_allclose(motion.velocities[0], truth, atol=1e-6)
    assert motion.kinds == ["five-point", "one-sided"]
    assert motion.to_dict()["velocity_frames"] == {"seven-point": 0, "five-point": 1,
                                                    "central": 0, "one-sided": 1}
    # the central difference misses the cubic and quartic terms: that is the disagreement
    assert 0 < motion.disagreement[0] < MAX_DISAGREEMENT and np.isnan(motion.disagreement[1])


def test_jerky_motion_and_assumed_frame_times_are_said():
    smooth = ViewMotion([], [], [], np.array([0.02, 0.03, np.nan]))
    jerky = ViewMotion([], [], [], np.array([0.2, 0.3, np.nan]))
    stamped = "data.csv"
    assumed = "index / 30 fps assumed (no stamps; give --fps)"
    assert smooth.warning() is None and rolling_warning(smooth, stamped, None) is None
    assert "25 %" in jerky.warning()
    assert "give --fps" in rolling_warning(smooth, assumed, None)
    assert rolling_warning(smooth, assumed, 25.0) is None  # the rate was given
    both = rolling_warning(jerky, assumed, None)
    assert both.startswith("rolling shutter: ") and "jerkily" in both and "--fps" in both


def test_the_accelerations_are_the_polynomials_second_derivative():
    """Eq. (6)'s accelerations: exact for a quartic in time on five frames, for a quadratic on
    three; none from two."""
    from rig.detection.view_motion import acceleration_weights

    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0]) / FPS
    x = 3.0 + 2.0 * t + 50.0 * t**2 - 400.0 * t**3 + 900.0 * t**4
    tq = t[2]
    truth = 100.0 - 2400.0 * tq + 10800.0 * tq**2
    assert acceleration_weights(t, tq) @ x == pytest.approx(truth, rel=1e-9)
    np.testing.assert_allclose(acceleration_weights(t, tq) * 12 / FPS**2,
                               [-1, 16, -30, 16, -1], atol=1e-9)
    q = 1.0 + 7.0 * t[:3] + 60.0 * t[:3] ** 2
    assert acceleration_weights(t[:3], t[2]) @ q == pytest.approx(120.0, rel=1e-9)
    assert not acceleration_weights(t[:2], t[1]).any()
