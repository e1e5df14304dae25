"""Rig files: round trips, what OpenCV / YAML readers see, atomic writes, version checks."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pytest

import rig.io.atomic
import rig.io.camera_info
import rig.io.rigfiles
from calibration.camera import CameraModel
from calibration.poses import rotation_from_rvec
from rig.io.atomic import atomic_write
from rig.io.camera_info import load_camera_info, save_camera_info
from rig.io.rigfiles import FORMAT_VERSION, RigFileError, load_rig, save_rig
from rig.stereo.rectify import RectificationChoice, file_rectification
from rig.stereo.rig import StereoRig

SIZE = (1280, 1024)


@pytest.fixture()
def stereo() -> StereoRig:
    left = CameraModel(1234.5678901234567, 1230.1, 641.3, 512.7,
                       dist=(-0.21234567891, 0.0712345, 1.2345e-4, -3.1e-5), skew=0.25,
                       image_size=SIZE)
    right = CameraModel(1240.25, 1238.75, 630.125, 505.5,
                        dist=(-0.19, 0.05, -2e-4, 1e-4), image_size=SIZE)
    R = rotation_from_rvec([0.0123, -0.0456, 0.00789])
    T = np.array([-0.1503, 0.00123, -0.00045])
    meta = {"model": "mao2004", "inputs": ["left.mkv", "right.mkv"],
            "command_line": ["rig", "calibrate", "--model", "mao2004"], "operator": "test"}
    unc = {"left": {"sigma": np.array([0.5, 0.4, 0.3, 0.2, 0.0, 1e-3, 2e-3, 1e-5, 2e-5])},
           "T_sigma": [1e-4, 2e-4, 3e-4], "rms_px": 0.123}
    return StereoRig(left, right, R, T, meta=meta, uncertainty=unc)


def assert_same_geometry(a: StereoRig, b: StereoRig, atol: float = 0.0) -> None:
    for ca, cb in ((a.left, b.left), (a.right, b.right)):
        np.testing.assert_allclose(cb.params, ca.params, rtol=0, atol=atol)
        assert cb.image_size == ca.image_size
    np.testing.assert_allclose(b.R, a.R, rtol=0, atol=atol)
    np.testing.assert_allclose(b.T, a.T, rtol=0, atol=atol)


# -- OpenCV FileStorage ----------------------------------------------------------------------


@pytest.mark.parametrize("ext", [".yaml", ".yml", ".xml"])
def test_opencv_round_trip_is_exact(stereo, tmp_path, ext):
    path = tmp_path / f"stereo{ext}"
    save_rig(stereo, path)
    back = load_rig(path)
    assert_same_geometry(stereo, back)  # 17 significant digits: every double back


@pytest.mark.parametrize("ext", [".yaml", ".xml"])
def test_opencv_filestorage_reads_the_stereo_calib_layout(stereo, tmp_path, ext):
    path = tmp_path / f"stereo{ext}"
    save_rig(stereo, path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    assert int(fs.getNode("image_width").real()) == SIZE[0]
    assert int(fs.getNode("image_height").real()) == SIZE[1]
    shapes = {"M1": (3, 3), "D1": (1, 5), "M2": (3, 3), "D2": (1, 5), "R": (3, 3),
              "T": (3, 1), "E": (3, 3), "F": (3, 3), "R1": (3, 3), "R2": (3, 3),
              "P1": (3, 4), "P2": (3, 4), "Q": (4, 4)}
    mats = {k: fs.getNode(k).mat() for k in shapes}
    fs.release()
    for k, shape in shapes.items():
        assert mats[k].shape == shape, k
    M1, D1 = stereo.left.to_opencv()
    np.testing.assert_array_equal(mats["M1"], M1)
    np.testing.assert_array_equal(mats["D1"][0], D1)
    assert mats["D1"][0, 4] == 0.0
    np.testing.assert_array_equal(mats["E"], stereo.E)
    np.testing.assert_array_equal(mats["F"], stereo.F)
    # Bouguet's rotations (OpenCV's), and a pinhole of the cameras' own focal length at the
    # centre (chosen, not OpenCV's alpha scaling: see rig.stereo.rectify.file_rectification)
    ref = cv2.stereoRectify(M1, D1, *stereo.right.to_opencv(), SIZE, stereo.R,
                            stereo.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
    for k, want in zip(("R1", "R2"), ref[:2], strict=True):
        np.testing.assert_allclose(mats[k], want, rtol=0, atol=1e-12)
    rect = file_rectification(stereo)
    for k in ("P1", "P2", "Q"):
        np.testing.assert_array_equal(mats[k], getattr(rect, k))
    f = np.mean([stereo.left.fx, stereo.left.fy, stereo.right.fx, stereo.right.fy])
    assert mats["P1"][0, 0] == pytest.approx(f, rel=1e-12)
    assert mats["P2"][0, 3] == pytest.approx(-f * stereo.baseline, rel=1e-3)


def test_opencv_file_written_by_opencv_loads(tmp_path):
    """A file as the stereo_calib sample writes it (intrinsics + extrinsics, no size)."""
    path = tmp_path / "calib.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    M = np.array([[700.0, 0, 320], [0, 700, 240], [0, 0, 1]])
    fs.write("M1", M)
    fs.write("D1", np.array([[-0.1, 0.01, 0.0, 0.0, 0.0]]))
    fs.write("M2", M)
    fs.write("D2", np.array([[-0.1, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]))  # rational, zeros
    fs.write("R", np.eye(3))
    fs.write("T", np.array([[-0.1], [0.0], [0.0]]))
    fs.release()
    back = load_rig(path)
    assert back.baseline == pytest.approx(0.1)
    assert back.left.image_size == (0, 0)


def test_opencv_missing_key_names_file_and_key(stereo, tmp_path):
    path = tmp_path / "bad.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k in ("M1", "D1", "R", "T"):
        fs.write(k, np.eye(3) if k in ("M1", "R") else np.zeros((1, 5)) if k == "D1"
                 else np.array([[0.1], [0], [0]]))
    fs.release()
    with pytest.raises(RigFileError, match=r"bad\.yaml: missing key 'M2'") as info:
        load_rig(path)
    assert info.value.key == "M2" and info.value.path == str(path)
    with pytest.raises(FileNotFoundError, match="nothere.yaml"):
        load_rig(tmp_path / "nothere.yaml")


# -- ROS camera_info ---------------------------------------------------------------------------


ROS_KEYS = ["image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
            "distortion_coefficients", "rectification_matrix", "projection_matrix"]


def test_camera_info_round_trip_recovers_R_T(stereo, tmp_path):
    left_path, right_path = save_camera_info(stereo, tmp_path)
    assert (left_path.name, right_path.name) == ("left.yaml", "right.yaml")
    back = load_camera_info(left_path, right_path)
    np.testing.assert_array_equal(back.left.params, stereo.left.params)  # K, D verbatim
    np.testing.assert_array_equal(back.right.params, stereo.right.params)
    # R, T are recomputed from R1, R2, P2: exact to rounding.
    np.testing.assert_allclose(back.R, stereo.R, atol=1e-14)
    np.testing.assert_allclose(back.T, stereo.T, atol=1e-15)
    prefixed = save_camera_info(stereo, tmp_path / "cam_")
    assert [p.name for p in prefixed] == ["cam_left.yaml", "cam_right.yaml"]


def test_camera_info_is_what_ros_reads(stereo, tmp_path):
    """Parsed by PyYAML (the YAML 1.1 reader of ROS's Python tools): every number a float,
    the keys of camera_calibration_parsers, P2[0, 3] = −fx' B."""
    yaml = pytest.importorskip("yaml")
    left_path, right_path = save_camera_info(stereo, tmp_path)
    rect = file_rectification(stereo)  # the rectification of the OpenCV file
    for path, R_rect, P in ((left_path, rect.R1, rect.P1), (right_path, rect.R2, rect.P2)):
        doc = yaml.safe_load(path.read_text())
        assert list(doc) == ROS_KEYS
        assert doc["distortion_model"] == "plumb_bob"
        assert (doc["image_width"], doc["image_height"]) == SIZE
        for key, (r, c) in (("camera_matrix", (3, 3)), ("distortion_coefficients", (1, 5)),
                            ("rectification_matrix", (3, 3)), ("projection_matrix", (3, 4))):
            assert (doc[key]["rows"], doc[key]["cols"]) == (r, c)
            assert all(isinstance(v, float) for v in doc[key]["data"]), key
        np.testing.assert_array_equal(np.reshape(doc["rectification_matrix"]["data"], (3, 3)),
                                      R_rect)
        np.testing.assert_array_equal(np.reshape(doc["projection_matrix"]["data"], (3, 4)), P)
    P2 = np.reshape(yaml.safe_load(right_path.read_text())["projection_matrix"]["data"], (3, 4))
    assert P2[0, 3] == pytest.approx(-P2[0, 0] * stereo.baseline, rel=1e-12)


def test_camera_info_swapped_or_mono_is_refused(stereo, tmp_path):
    left_path, right_path = save_camera_info(stereo, tmp_path)
    with pytest.raises(RigFileError, match="non-zero 4th column"):
        load_camera_info(right_path, left_path)
    with pytest.raises(RigFileError, match="no baseline term"):
        load_camera_info(left_path, left_path)
    with pytest.raises(RigFileError, match="ROS camera_info"):
        load_rig(left_path)
    text = left_path.read_text().replace("distortion_model: plumb_bob\n", "")
    left_path.write_text(text)
    with pytest.raises(RigFileError, match="missing key 'distortion_model'"):
        load_camera_info(left_path, right_path)


#: Rotations that are not: each must be refused, naming the file, the key and the defect.
BAD_ROTATIONS = {"scale 2": (2.0, "scaled by 2"), "reflection": (-1.0, "reflection"),
                 "zero": (0.0, "zero rotation")}


@pytest.mark.parametrize("case", sorted(BAD_ROTATIONS))
def test_a_rotation_that_is_not_one_is_refused_in_every_format(stereo, tmp_path, case):
    factor, words = BAD_ROTATIONS[case]
    bad_R = factor * stereo.R
    yml = tmp_path / "rig.yaml"
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_WRITE)
    for key, value in (("M1", stereo.left.K), ("D1", np.zeros((1, 5))), ("M2", stereo.right.K),
                       ("D2", np.zeros((1, 5))), ("R", bad_R), ("T", stereo.T.reshape(3, 1))):
        fs.write(key, value)
    fs.release()
    js = tmp_path / "rig.json"
    save_rig(stereo, js)
    doc = json.loads(js.read_text())
    doc["R"] = bad_R.tolist()
    js.write_text(json.dumps(doc))
    for path in (yml, js):
        with pytest.raises(RigFileError, match=words) as info:
            load_rig(path)
        assert str(info.value).startswith(f"{path}: 'R'"), str(info.value)
        assert (info.value.path, info.value.key) == (str(path), "R")
    left_path, right_path = save_camera_info(stereo, tmp_path)
    rect = stereo.rectify(alpha=0.0, maps=False)
    right_path.write_text(rig.io.camera_info.camera_info_text(stereo.right, factor * rect.R2,
                                                           rect.P2, "right"))
    with pytest.raises(RigFileError, match=words) as info:
        load_camera_info(left_path, right_path)
    assert str(info.value).startswith(f"{right_path}: 'rectification_matrix'")
    assert info.value.key == "rectification_matrix"


# -- JSON ------------------------------------------------------------------------------------


def test_json_round_trip_keeps_everything(stereo, tmp_path):
    path = tmp_path / "rig.json"
    save_rig(stereo, path)
    doc = json.loads(path.read_text())
    assert doc["format_version"] == FORMAT_VERSION == 1
    assert doc["model"] == "mao2004"
    prov = doc["provenance"]
    assert prov["inputs"] == ["left.mkv", "right.mkv"]
    assert prov["command_line"] == ["rig", "calibrate", "--model", "mao2004"]
    assert prov["package_version"] and prov["date"][:2] == "20"
    back = load_rig(path)
    assert_same_geometry(stereo, back)
    assert back.uncertainty == {"left": {"sigma": stereo.uncertainty["left"]["sigma"].tolist()},
                                "T_sigma": [1e-4, 2e-4, 3e-4], "rms_px": 0.123}
    assert back.meta["model"] == "mao2004" and back.meta["operator"] == "test"
    assert back.meta["inputs"] == stereo.meta["inputs"]
    # Saving the loaded rig again gives the same document (provenance included).
    path2 = tmp_path / "rig2.json"
    save_rig(back, path2)
    assert json.loads(path2.read_text()) == doc


def test_json_newer_version_and_missing_keys(stereo, tmp_path):
    path = tmp_path / "rig.json"
    save_rig(stereo, path)
    doc = json.loads(path.read_text())
    newer = dict(doc, format_version=FORMAT_VERSION + 1)
    path.write_text(json.dumps(newer))
    with pytest.raises(RigFileError, match="written by a newer version.*upgrade"):
        load_rig(path)
    for key, where in (("T", "T"), ("format_version", "format_version")):
        broken = {k: v for k, v in doc.items() if k != key}
        path.write_text(json.dumps(broken))
        with pytest.raises(RigFileError, match=rf"rig\.json: missing key '{where}'"):
            load_rig(path)
    broken = json.loads(json.dumps(doc))
    del broken["right"]["fx"]
    path.write_text(json.dumps(broken))
    with pytest.raises(RigFileError, match=r"missing key 'right\.fx'"):
        load_rig(path)
    path.write_text("{not json")
    with pytest.raises(RigFileError, match="not valid JSON"):
        load_rig(path)


def test_unknown_extension(stereo, tmp_path):
    with pytest.raises(RigFileError, match="unknown rig file extension"):
        save_rig(stereo, tmp_path / "rig.txt")


# -- atomic writes -----------------------------------------------------------------------------


def _listing(directory) -> list[str]:
    return sorted(os.listdir(directory))


def test_failed_json_write_leaves_the_previous_file(stereo, tmp_path, monkeypatch):
    path = tmp_path / "rig.json"
    save_rig(stereo, path)
    before = path.read_bytes()
    changed = StereoRig(stereo.left, stereo.right, stereo.R, 2 * stereo.T, meta=stereo.meta)

    def boom(fd):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(rig.io.atomic.os, "fsync", boom)  # after the data is written
    with pytest.raises(OSError, match="simulated"):
        save_rig(changed, path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert _listing(tmp_path) == ["rig.json"]


def test_failed_opencv_write_leaves_the_previous_file(stereo, tmp_path, monkeypatch):
    path = tmp_path / "rig.yaml"
    save_rig(stereo, path)
    before = path.read_bytes()
    real = rig.io.rigfiles._write_opencv_nodes

    def half(fs, nodes):
        real(fs, nodes[:4])
        raise RuntimeError("interrupted midway")

    monkeypatch.setattr(rig.io.rigfiles, "_write_opencv_nodes", half)
    with pytest.raises(RuntimeError, match="midway"):
        save_rig(stereo, path)
    assert path.read_bytes() == before
    assert _listing(tmp_path) == ["rig.yaml"]


def test_atomic_write_midway_exception(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("previous\n")
    with pytest.raises(KeyboardInterrupt), atomic_write(path) as f:
        f.write("half of the new con")
        f.flush()
        raise KeyboardInterrupt
    assert path.read_text() == "previous\n"
    assert _listing(tmp_path) == ["out.txt"]
    with atomic_write(path) as f:
        f.write("new\n")
    assert path.read_text() == "new\n"
    with pytest.raises(FileNotFoundError, match="does not exist"), \
            atomic_write(tmp_path / "missing" / "x.txt"):
        pass


# -- The rectification in the files ----------------------------------------------------------


def _fisheye_rig(choice=None) -> StereoRig:
    size = (960, 600)
    left = CameraModel(227.5, 227.0, 472.4, 307.4, dist=(0.012, 0.003, -0.006, 0.0012),
                       image_size=size, lens="fisheye")
    right = CameraModel(226.9, 226.0, 477.8, 296.2, dist=(0.02, -0.015, 0.02, -0.0098),
                        image_size=size, lens="fisheye")
    return StereoRig(left, right, rotation_from_rvec([-0.004, -0.0035, 0.0025]),
                     [-0.11, 0.0004, 0.001], rectification_choice=choice)


def test_a_latlon_rig_writes_its_rectification_and_a_pinhole_for_opencv(tmp_path):
    """rig.json describes the lat-long view and what was asked (read back); rig.yaml holds a
    pinhole of the original focal length that OpenCV maps as it is, and says so."""
    rig = _fisheye_rig(RectificationChoice("latlon", fov_deg=160.0))
    save_rig(rig, tmp_path / "rig.json")
    save_rig(rig, tmp_path / "rig.yaml")
    doc = json.loads((tmp_path / "rig.json").read_text())["rectification"]
    assert doc["model"] == "latlon" and doc["requested"]["fov_deg"] == 160.0
    assert doc["fov_deg"][0] == pytest.approx(160.0, abs=0.5)
    assert doc["angular_scale_rad_per_px"] == pytest.approx(1 / np.mean([227.5, 227, 226.9, 226]))
    assert np.shape(doc["R1"]) == (3, 3) and doc["opencv_files"]["model"] == "pinhole"
    assert load_rig(tmp_path / "rig.json").rectification_choice == rig.rectification_choice
    text = (tmp_path / "rig.yaml").read_text()
    assert "The rig's own rectification is lat-long" in text.split("R1:")[0]
    fs = cv2.FileStorage(str(tmp_path / "rig.yaml"), cv2.FILE_STORAGE_READ)
    K, D, R1, P1 = (fs.getNode(k).mat() for k in ("M1", "D1", "R1", "P1"))
    fs.release()
    assert P1[0, 0] == pytest.approx(doc["opencv_files"]["focal_px"])
    w, h = doc["opencv_files"]["size"]
    mx, my = cv2.fisheye.initUndistortRectifyMap(K, D, R1, P1, (w, h), cv2.CV_32FC1)
    # the rectified centre reads the fisheye near its principal point, and the left edge of
    # the 120° pinhole 60° off the axis: f θ = 227.5 π/3 px away (small k, a small rotation)
    assert np.hypot(mx[h // 2, w // 2] - 472.4, my[h // 2, w // 2] - 307.4) < 10
    assert abs(472.4 - mx[h // 2, 0] - 227.5 * np.pi / 3) < 10


def test_a_rig_without_a_common_view_still_saves_and_says_why(tmp_path):
    """Cameras turned 70° apart share no view around Bouguet's axis: the files have no
    rectification and say why; the rig itself reads back."""
    left = CameraModel(800.0, 800.0, 320.0, 240.0, image_size=(640, 480))
    rig = StereoRig(left, left, rotation_from_rvec([0, np.radians(70), 0]), [-0.3, 0, 0.1])
    save_rig(rig, tmp_path / "rig.json")
    save_rig(rig, tmp_path / "rig.yaml")
    doc = json.loads((tmp_path / "rig.json").read_text())
    assert "share no view" in doc["rectification"]["error"]
    text = (tmp_path / "rig.yaml").read_text()
    assert "no R1 R2 P1 P2 Q: the two cameras share no view" in text and "\nR1:" not in text
    for ext in (".json", ".yaml"):
        assert_same_geometry(rig, load_rig(tmp_path / f"rig{ext}"))
