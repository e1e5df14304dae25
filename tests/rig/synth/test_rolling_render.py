"""The rolling-shutter renderer (rig.synth.rolling_shutter.render_rolling): each row band
shows the board at its own instant, checked against the exact implicit-row corners."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import CameraModel
from calibration.poses import rotation_from_rvec
from rig.synth.render import render_board
from rig.synth.rolling_shutter import MovingBoard, exposed_corners, render_rolling
from rig.targets.boards import parse_board
from rig.targets.detector import detect

CAMERA = CameraModel(300, 300, 160, 120, dist=(-0.1, 0.02, 0, 0), image_size=(320, 240))
BOARD = parse_board("chessboard:9x6:0.02")
DELAY = 40e-6  # s per row


def _board() -> MovingBoard:
    """A board moving about 600 px/s (20 px per frame at 30 fps) down and to the right."""
    X = BOARD.object_points()
    R0 = rotation_from_rvec([0.25, -0.3, 0.05])
    t0 = np.array([-0.08, -0.05, 0.45]) - R0 @ X.mean(axis=0) + np.array([0.08, 0.05, 0.0])
    return MovingBoard(R0, t0, R0 @ X.mean(axis=0) + t0, [0.2, -0.3, 0.4],
                       [0.6, 0.5, 0.0], [0.0, 0.0, 0.0])


def _detected(img) -> np.ndarray:
    d = detect(np.clip(np.rint(img), 0, 255).astype(np.uint8), BOARD)
    assert d.found, d.reason
    return d.corners[np.argsort(d.ids)]


def test_rows_show_the_board_at_their_own_instants():
    board = _board()
    X = BOARD.object_points()
    img = render_rolling(CAMERA, board.poses, 0.0, DELAY, BOARD)
    truth = exposed_corners(CAMERA, X, board.poses, 0.0, DELAY)
    R, t = board.pose(0.0)
    global_shutter = CAMERA.project(X @ R.T + t)
    got = _detected(img)
    err = np.linalg.norm(got - truth, axis=1)
    shift = np.linalg.norm(truth - global_shutter, axis=1)
    assert shift.max() > 2.0  # the rolling shutter moves the bottom corners by pixels …
    assert np.median(err) < 0.03 and err.max() < 0.08  # … and the render shows it
    # a global shutter's render of the pose at row 0 is off by the shift
    off = np.linalg.norm(_detected(render_board(CAMERA, board.poses(0.0)[0], BOARD)) - truth,
                         axis=1)
    assert np.median(off) > 10 * np.median(err)


@pytest.mark.parametrize("band", [4])
def test_bands_of_rows_stay_far_below_the_noise(band):
    """Rows rendered at their band's middle instant: off by at most speed × d × band / 2
    (0.05 px at 600 px/s, 40 µs/row and 4 rows) — measured on the detected corners."""
    board = _board()
    one = _detected(render_rolling(CAMERA, board.poses, 0.0, DELAY, BOARD, band=1))
    banded = _detected(render_rolling(CAMERA, board.poses, 0.0, DELAY, BOARD, band=band))
    assert np.abs(banded - one).max() < 600 * DELAY * band / 2


def test_rows_restrict_the_render():
    M = _board().poses(0.0)[0]
    full = render_board(CAMERA, M, BOARD, rounded=False)
    np.testing.assert_array_equal(render_board(CAMERA, M, BOARD, rows=(50, 90), rounded=False),
                                  full[50:90])
    with pytest.raises(ValueError, match="rows"):
        render_board(CAMERA, M, BOARD, rows=(90, 50))


def test_rig_synth_line_delay(tmp_path, capsys):
    import json

    from rig.cli import main

    assert main(["synth", "--out", str(tmp_path / "a"), "--frames", "2", "--line-delay", "30",
                 "--quiet"]) == 2  # random poses have no time between rows
    assert "--line-delay" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path / "b"), "--frames", "2", "--motion", "smooth",
                 "--line-delay", "30", "--noise", "0", "--quiet"]) == 0
    assert "line delay 30 µs/row" in capsys.readouterr().out
    gt = json.loads((tmp_path / "b" / "ground_truth.json").read_text())
    assert gt["sync"]["line_delay_s"] == pytest.approx(30e-6)
