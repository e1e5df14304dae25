"""Rig files of every lens: round trips, and what OpenCV's own functions for that lens make of
the coefficients written (``initUndistortRectifyMap`` / ``fisheye.initUndistortRectifyMap``)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from calibration import LENSES, CameraModel
from calibration.poses import rotation_from_rvec
from rig.io.camera_info import load_camera_info, save_camera_info
from rig.io.rigfiles import RigFileError, load_rig, save_rig
from rig.stereo.rig import StereoRig

SIZE = (640, 480)
DIST = {
    "k1k2p1p2": ((-0.21, 0.07, 1.2e-4, -3.1e-5), (-0.19, 0.05, -2e-4, 1e-4)),
    "k1k2p1p2k3": ((-0.21, 0.07, 1.2e-4, -3.1e-5, -0.011), (-0.19, 0.05, -2e-4, 1e-4, 0.013)),
    "rational": ((0.9, 0.2, 1.2e-4, -3.1e-5, 0.01, 1.1, 0.3, 0.02),
                 (0.8, 0.25, -2e-4, 1e-4, 0.005, 1.0, 0.35, 0.01)),
    "fisheye": ((0.05, -0.01, 0.003, -0.001), (0.04, -0.008, 0.002, -0.0008)),
}
D_SHAPE = {"k1k2p1p2": (1, 5), "k1k2p1p2k3": (1, 5), "rational": (1, 8), "fisheye": (1, 4)}
ROS_MODEL = {"k1k2p1p2": "plumb_bob", "k1k2p1p2k3": "plumb_bob",
             "rational": "rational_polynomial", "fisheye": "equidistant"}


def _rig(lens: str) -> StereoRig:
    f = 300.0 if lens == "fisheye" else 520.0
    left = CameraModel(f, f + 1.5, 321.3, 242.7, dist=DIST[lens][0], image_size=SIZE, lens=lens)
    right = CameraModel(f + 4, f + 3, 318.1, 238.5, dist=DIST[lens][1], image_size=SIZE,
                        lens=lens)
    return StereoRig(left, right, rotation_from_rvec([0.012, -0.045, 0.008]),
                     np.array([-0.12, 0.0012, -0.0004]))


def _check_map_against_model(cam: CameraModel, K, D, R_rect, P) -> None:
    """OpenCV's rectification map from the file's numbers against our model of the camera:
    the source pixel of each rectified pixel is the projection of its ray."""
    init = cv2.fisheye.initUndistortRectifyMap if cam.lens == "fisheye" else \
        cv2.initUndistortRectifyMap
    mx, my = init(K, D, R_rect, P, SIZE, cv2.CV_32FC1)
    v, u = np.mgrid[60:420:23, 80:560:29]
    ray = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3).astype(float)
    ray = ray @ np.linalg.inv(P[:, :3] @ R_rect).T
    ours = cam.project(ray)
    theirs = np.column_stack([mx[v, u].ravel(), my[v, u].ravel()])
    assert np.abs(ours - theirs).max() < 2e-3  # float32 tables


@pytest.mark.parametrize("lens", LENSES)
@pytest.mark.parametrize("ext", [".yaml", ".json"])
def test_rig_file_round_trip_keeps_the_lens(lens, ext, tmp_path):
    rig = _rig(lens)
    path = save_rig(rig, tmp_path / f"rig{ext}")
    back = load_rig(path)
    for a, b in ((rig.left, back.left), (rig.right, back.right)):
        assert b.lens == lens
        np.testing.assert_array_equal(b.params, a.params)
    np.testing.assert_array_equal(back.T, rig.T)


@pytest.mark.parametrize("lens", LENSES)
def test_opencv_file_is_read_by_opencv_as_our_model(lens, tmp_path):
    rig = _rig(lens)
    path = save_rig(rig, tmp_path / "rig.yaml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    nodes = {k: fs.getNode(k).mat() for k in ("M1", "D1", "M2", "D2", "R1", "R2", "P1", "P2")}
    lens_node = fs.getNode("lens")
    lens_written = None if lens_node.empty() else lens_node.string()
    fs.release()
    assert nodes["D1"].shape == D_SHAPE[lens]
    assert lens_written == (None if lens == "k1k2p1p2" else lens)
    for cam, k in ((rig.left, "1"), (rig.right, "2")):
        _check_map_against_model(cam, nodes["M" + k], nodes["D" + k], nodes["R" + k],
                                 nodes["P" + k])


@pytest.mark.parametrize("lens", LENSES)
def test_camera_info_names_the_ros_model_and_round_trips(lens, tmp_path):
    rig = _rig(lens)
    left_path, right_path = save_camera_info(rig, tmp_path / "cal_")
    for path, cam in ((left_path, rig.left), (right_path, rig.right)):
        doc = yaml.safe_load(path.read_text())
        assert doc["distortion_model"] == ROS_MODEL[lens]
        D = np.array(doc["distortion_coefficients"]["data"], float)
        assert D.size == D_SHAPE[lens][1]

        def mat(key, doc=doc):
            m = doc[key]
            return np.array(m["data"], float).reshape(m["rows"], m["cols"])

        _check_map_against_model(cam, mat("camera_matrix"), D, mat("rectification_matrix"),
                                 mat("projection_matrix"))
    back = load_camera_info(left_path, right_path)
    assert back.left.lens == back.right.lens == lens
    np.testing.assert_allclose(back.left.params, rig.left.params, rtol=1e-15)
    np.testing.assert_allclose(back.T, rig.T, atol=1e-12)


def test_opencv_file_with_a_wrong_coefficient_count_is_named(tmp_path):
    path = tmp_path / "rig.yaml"
    rig = _rig("fisheye")
    save_rig(rig, path)
    text = path.read_text().replace("lens: fisheye", "lens: rational")
    path.write_text(text)
    with pytest.raises(RigFileError, match=r"D1 has 4 coefficients but lens 'rational'"):
        load_rig(path)
    fs = cv2.FileStorage(str(tmp_path / "odd.yaml"), cv2.FILE_STORAGE_WRITE)
    for key, value in (("M1", rig.left.K), ("D1", np.zeros((1, 12))), ("M2", rig.right.K),
                       ("D2", np.zeros((1, 12))), ("R", rig.R), ("T", rig.T.reshape(3, 1))):
        fs.write(key, value)
    fs.release()
    with pytest.raises(RigFileError, match="D1 has 12 distortion coefficients"):
        load_rig(tmp_path / "odd.yaml")
