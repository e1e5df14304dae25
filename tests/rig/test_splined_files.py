"""A splined camera's files: the OpenCV stand-in (nearest parametric lens) and the
``rig undistort`` tables.

Oracles: a camera that is a parametric lens is its own nearest lens (to rounding); the
undistortion tables checked through the lens's Newton inverse (another code path than the
projection that builds them).
"""

from __future__ import annotations

import json

import numpy as np

from calibration.camera import CameraModel, intrinsic_names
from calibration.lens_fit import nearest_parametric, opencv_cameras
from rig.cli import main
from rig.io.camerafiles import CAMERA_FORMAT_NAME

SIZE = (640, 400)
LENS = "splined-8x6-fov110x75"


def _splined(seed=0):
    n = len(intrinsic_names(LENS))
    p = np.random.default_rng(seed).normal(0, 0.01, n)
    p[:5] = 330, 331, 322, 198, 0.0
    return CameraModel.from_params(p, SIZE, LENS)


def test_a_parametric_camera_is_its_own_nearest_lens():
    cam = CameraModel(300, 301, 322, 198, dist=(0.05, -0.01, 0.003, -0.001), image_size=SIZE,
                      lens="fisheye")
    near = nearest_parametric(cam, ("fisheye",))
    assert near.rms_px < 1e-6 and near.camera.lens == "fisheye"
    np.testing.assert_allclose(near.camera.params, cam.params, atol=1e-6)


def test_a_splined_camera_gets_a_stand_in_that_says_how_far_it_is():
    cam = _splined()
    (stand_in, note), = opencv_cameras(cam)
    assert stand_in.lens in ("rational", "fisheye")
    assert "nearest" in note and LENS in note and "RMS" in note
    rays = cam.rays(np.array([[322.0, 198.0], [100.0, 80.0]]))
    assert np.linalg.norm(stand_in.project(rays) - cam.project(rays), axis=1).max() < 5.0
    assert opencv_cameras(stand_in)[0][1] is None  # a parametric lens is written as it is


def test_undistort_command_writes_remap_tables(tmp_path, capsys):
    cam = _splined(1)
    cal = tmp_path / "camera.json"
    cal.write_text(json.dumps({"format": CAMERA_FORMAT_NAME, "camera": cam.to_dict()}))
    out = tmp_path / "maps.npz"
    assert main(["undistort", str(cal), "--out", str(out)]) == 0
    assert "cv2.remap tables (640×400)" in capsys.readouterr().out
    t = np.load(out)
    assert t["map_x"].shape == (400, 640) and t["map_x"].dtype == np.float32
    K = t["K"]
    q = np.array([[20.0, 30.0], [320.0, 200.0], [600.0, 380.0]])
    src = np.stack([t["map_x"][q[:, 1].astype(int), q[:, 0].astype(int)],
                    t["map_y"][q[:, 1].astype(int), q[:, 0].astype(int)]], axis=-1)
    # the source pixel's ideal normalized point is the output pixel's, through K
    xy = cam.undistort_normalized(src.astype(float))
    np.testing.assert_allclose(xy @ K[:2, :2].T + K[:2, 2], q, atol=0.05)
    assert main(["undistort", str(tmp_path / "none.json"), "--out", str(out)]) == 2
