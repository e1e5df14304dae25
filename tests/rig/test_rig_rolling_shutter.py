"""``rig calibrate --left … --right … --rolling-shutter``: each camera's line delay in the
rig's joint solve, from its own frames around the kept pairs (rig.detection.pair_motion),
against rendered rigs whose rows are exposed at their own instants (30 and 20 µs/row) and a
global-shutter rig of the same motion."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration import CameraModel
from rig.cli import main
from rig.detection.pair_motion import moving_pairs, pair_neighbours, rig_motion
from rig.detection.results import StereoView
from rig.errors import TooFewPairsError
from rig.stereo.rig import StereoRig
from rig.synth.motion import make_free_running_sequence
from rig.targets import Detection
from rig.targets.boards import parse_board

SCALE = 0.5  # the default rig's cameras at half size: 384 × 288
CAMERA = CameraModel(850 * SCALE, 800 * SCALE, 380 * SCALE, 280 * SCALE,
                     dist=(0.2, 0.1, 0.001, 0.002), image_size=(384, 288))
BOARD = "chessboard:9x6:0.035"
BASELINE = 0.12


def _render(path, delays_us, n_frames: int = 40, seed: int = 0):
    """A synchronized rig's recording (PNG + data.csv stamps, frames starting together) of a
    board moving 5 px per frame, the left and the right camera on rolling shutters of
    ``delays_us`` (µs/row)."""
    rig = StereoRig(CAMERA, CAMERA, np.eye(3), np.array([-BASELINE, 0.0, 0.0]))
    make_free_running_sequence(path, n_frames=n_frames, fps=30.0, speed_px=5.0, rig=rig,
                               line_delay=tuple(1e-6 * d for d in delays_us), seed=seed,
                               supersample=2, progress=False)
    return path / "left", path / "right"


def _calibrate(left, right, out, *extra):
    return main(["calibrate", "--left", str(left), "--right", str(right), "--board", BOARD,
                 "--rolling-shutter", "--out", str(out), "--no-uncertainty-map",
                 "--no-report", "--quiet", *extra])


def _detection(ids, shift: float) -> Detection:
    ids = np.asarray(ids)
    return Detection(corners=np.column_stack([ids + shift, 2.0 * ids]), ids=ids, found=True,
                     image_size=(100, 100))


def test_each_cameras_neighbours_are_its_own_frames():
    """The right camera's motion comes from the right frames where it saw the board, whatever
    the left camera saw there; a pair with no neighbour in one camera is not kept."""
    board = parse_board(BOARD)
    ids = np.arange(10)
    missing = Detection(reason="no board")
    results = {f: (_detection(ids, f), _detection(ids, 10 * f)) for f in range(6)}
    results[3] = (missing, _detection(ids, 30))  # left lost it in frame 3
    results[5] = (_detection(ids, 5), missing)
    views = [StereoView(f, ids, results[f][0].corners, results[f][1].corners,
                        board.object_points()[ids], (f"l{f}", f"r{f}")) for f in (0, 2, 4)]
    assert [v.frame for v in moving_pairs(views, results, 2)] == [0, 2, 4]
    results[1] = (_detection(ids, 1), missing)  # frame 0's right has no neighbour now
    assert [v.frame for v in moving_pairs(views, results, 2)] == [2, 4]
    with pytest.raises(TooFewPairsError, match="neighbouring frame"):
        moving_pairs(views, results, 3)
    around = pair_neighbours(views[1:], results, board, lambda side, f: f"{side}{f}")
    assert [w.frame for w in around[4][0]] == [1, 2, 4, 5]  # left: 3 lost
    assert [w.frame for w in around[4][1]] == [2, 3, 4]  # right: 5 lost, 6 beyond
    assert around[2][1][0].name == "right0" and [w.frame for w in around[2][1]] == [0, 2, 3, 4]
    # a uniform motion of 1 px per frame left, 10 right, at 30 fps: 30 and 300 px/s
    left, right = rig_motion(views[1:], around, (np.arange(6) / 30, np.arange(6) / 30))
    np.testing.assert_allclose(left.velocities[0], np.tile([30.0, 0.0], (10, 1)), atol=1e-9)
    np.testing.assert_allclose(right.velocities[1], np.tile([300.0, 0.0], (10, 1)),
                               atol=1e-9)
    assert right.velocities.noise[1].shape == (10, 10)


@pytest.mark.parametrize("extra, said", [
    (("--sync", "auto"), "cannot be combined with --sync auto"),
    (("--sync", "frames:2"), "cannot be combined with --sync frames:2"),
    (("--sync", "stamps"), "pairs by index"),
    (("--prescreen", "100"), "--prescreen all"),
])
def test_what_a_rigs_rolling_shutter_cannot_be_combined_with(tmp_path, capsys, extra, said):
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
    assert _calibrate(tmp_path / "left", tmp_path / "right", tmp_path / "rig.json",
                      *extra) == 2
    err = capsys.readouterr().err
    assert said in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "rig.json").exists()


@pytest.mark.slow
def test_a_rendered_rigs_two_line_delays_and_a_global_shutters(tmp_path, capsys):
    """30 and 20 µs/row within 5 % and 3σ of the truth, in the summary, rig.json and the
    halves; the same motion on global shutters: both delays within 3σ of 0."""
    left, right = _render(tmp_path / "rs", (30.0, 20.0))
    assert _calibrate(left, right, tmp_path / "rs.json") == 0
    printed = capsys.readouterr().out
    assert "left rolling shutter: line delay" in printed
    assert "right rolling shutter: line delay" in printed
    doc = json.loads((tmp_path / "rs.json").read_text())
    rs = doc["meta"]["rolling_shutter"]
    for side, truth in (("left", 30.0), ("right", 20.0)):
        d, s = rs[side]["line_delay"], rs[side]["std"]
        assert abs(d - truth) < min(0.05 * truth, 3 * s), (side, d, s)
        assert rs[side]["frame_times"] == "data.csv" and rs[side]["warning"] is None
        assert f"{side}.line_delay_us" in doc["uncertainty"]["covariance_names"]
        assert f"{side}.line_delay_us" in doc["meta"]["halves"]["z"]
    assert abs(doc["baseline_m"] - BASELINE) < 0.002 * BASELINE

    left, right = _render(tmp_path / "gs", (0.0, 0.0))
    assert _calibrate(left, right, tmp_path / "gs.json", "--no-halves") == 0
    rs = json.loads((tmp_path / "gs.json").read_text())["meta"]["rolling_shutter"]
    for side in ("left", "right"):
        assert abs(rs[side]["line_delay"]) < 3 * rs[side]["std"], rs[side]
