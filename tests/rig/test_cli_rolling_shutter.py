"""``rig calibrate --images … --rolling-shutter`` on rendered videos whose rows are exposed at
their own instants (rig.synth.rolling_shutter), against the truth of the render and a
global-shutter render of the same motion."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration import CameraModel
from rig.cli import main
from rig.monocular import calibrate_camera_images
from rig.stereo.rig import StereoRig
from rig.synth.motion import make_free_running_sequence

SCALE = 0.5  # the default rig's camera at half size: 384 × 288
CAMERA = CameraModel(850 * SCALE, 800 * SCALE, 380 * SCALE, 280 * SCALE,
                     dist=(0.2, 0.1, 0.001, 0.002), image_size=(384, 288))
BOARD = "chessboard:9x6:0.035"
DELAY_US = 40.0  # µs per row: an 11.5 ms readout


def _render(path, line_delay_us: float, n_frames: int, seed: int = 0, supersample: int = 2):
    """One camera's recording (PNG + data.csv stamps) of a board moving 5 px per frame (10
    at the full-size camera), on a rolling shutter of ``line_delay_us``."""
    rig = StereoRig(CAMERA, CAMERA, np.eye(3), np.array([-0.12, 0.0, 0.0]))
    make_free_running_sequence(path, n_frames=n_frames, fps=30.0, speed_px=5.0, rig=rig,
                               cameras=("left",), line_delay=1e-6 * line_delay_us, seed=seed,
                               supersample=supersample, progress=False)
    return path / "left"


@pytest.fixture(scope="module")
def rolling(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rolling")
    frames = _render(tmp / "seq", DELAY_US, 30)
    out = tmp / "cal"
    out.mkdir()
    args = ["calibrate", "--images", str(frames), "--board", BOARD, "--rolling-shutter",
            "--out", str(out / "camera.json"), "--no-halves", "--no-uncertainty-map",
            "--quiet"]
    return frames, out, args


def test_the_line_delay_of_a_rendered_rolling_shutter(rolling, capsys):
    frames, out, args = rolling
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "rolling shutter: line delay" in printed and "µs/row" in printed
    doc = json.loads((out / "camera.json").read_text())
    rs = doc["uncertainty"]["rolling_shutter"]
    assert rs["unit"] == "us/row" and doc["meta"]["rolling_shutter"]["frame_times"] == "data.csv"
    assert abs(rs["line_delay"] - DELAY_US) < 0.05 * DELAY_US
    assert abs(rs["line_delay"] - DELAY_US) < 3 * rs["std"]
    assert rs["readout_s"] == pytest.approx(1e-6 * rs["line_delay"] * 287)
    assert doc["meta"]["rolling_shutter"]["warning"] is None  # a smooth enough motion
    assert abs(doc["camera"]["fx"] - CAMERA.fx) < 3 * doc["uncertainty"]["std"]["fx"] + 0.2


def test_the_rolling_shutter_is_off_by_default_and_refused_when_free_running(rolling, capsys):
    frames, out, args = rolling
    plain = [a for a in args if a != "--rolling-shutter"]
    plain[plain.index(str(out / "camera.json"))] = str(out / "plain.json")
    assert main(plain) == 0
    assert "rolling shutter" not in capsys.readouterr().out
    assert "rolling_shutter" not in json.loads((out / "plain.json").read_text())["uncertainty"]
    assert main(["calibrate", "--left", str(frames), "--right", str(frames), "--board", BOARD,
                 "--rolling-shutter", "--sync", "auto", "--quiet"]) == 2
    assert "cannot be combined with --sync auto" in capsys.readouterr().err


@pytest.mark.slow
def test_rolling_shutter_intrinsics_as_accurate_as_a_global_shutters(tmp_path):
    """The same motion on a rolling and on a global shutter (48 frames each, 384 × 288):
    with --rolling-shutter fx is as accurate as the global shutter's, without it much worse;
    the global shutter's delay is within 3σ of zero."""
    rs = _render(tmp_path / "rs", DELAY_US, 48, supersample=3)
    gs = _render(tmp_path / "gs", 0.0, 48, supersample=3)

    def cal(frames, model: bool):
        return calibrate_camera_images(frames, BOARD, progress=False, cache=False,
                                       halves=False, rolling_shutter=model).result

    with_model, without, glob = cal(rs, True), cal(rs, False), cal(gs, True)
    d = with_model.rolling_shutter
    assert abs(d.line_delay - DELAY_US) < min(0.05 * DELAY_US, 3 * d.std)
    assert abs(glob.rolling_shutter.line_delay) < 3 * glob.rolling_shutter.std
    err = {k: abs(r.camera.fx - CAMERA.fx) for k, r in
           (("model", with_model), ("none", without), ("global", glob))}
    assert err["model"] < max(1.5 * err["global"], with_model.std["fx"]), err
    assert err["none"] > 3 * err["model"], err
    assert abs(without.camera.cx - CAMERA.cx) > 3 * abs(with_model.camera.cx - CAMERA.cx)
