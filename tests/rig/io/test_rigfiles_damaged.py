"""Damaged rig files: every one ends in a RigFileError naming the file (and the key), never
in a SystemError / cv2.error from cv2.FileStorage, and never in a wrong rig."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration.camera import CameraModel, rotation_from_rvec
from rig.errors import RigFileError, RigFileNotFoundError
from rig.io.camera_info import load_camera_info, save_camera_info
from rig.io.rigfiles import load_rig, save_rig
from rig.stereo.rig import StereoRig

SIZE = (1280, 1024)


@pytest.fixture()
def stereo() -> StereoRig:
    left = CameraModel(1234.56, 1230.1, 641.3, 512.7, dist=(-0.21, 0.071, 1.2e-4, -3.1e-5),
                       image_size=SIZE)
    right = CameraModel(1240.25, 1238.75, 630.125, 505.5, dist=(-0.19, 0.05, -2e-4, 1e-4),
                        image_size=SIZE)
    return StereoRig(left, right, rotation_from_rvec([0.0123, -0.0456, 0.00789]),
                     np.array([-0.1503, 0.00123, -0.00045]))


def _same_geometry(a: StereoRig, b: StereoRig) -> bool:
    return (all(np.array_equal(ca.params, cb.params) and ca.image_size == cb.image_size
                for ca, cb in ((a.left, b.left), (a.right, b.right)))
            and np.array_equal(a.R, b.R) and np.array_equal(a.T, b.T))


def _offsets(n: int) -> list[int]:
    """Every offset for the first 200 bytes (the keys that are read), then every 7th."""
    return sorted(set(range(0, min(n, 200))) | set(range(0, n, 7)))


@pytest.mark.parametrize("ext", [".yaml", ".xml", ".json"])
def test_truncated_rig_file_is_refused_or_intact(stereo, tmp_path, ext):
    """A rig file cut at any offset: a RigFileError naming it, or — only when the cut
    leaves a complete file of the keys that are read — exactly the same rig."""
    good = tmp_path / f"rig{ext}"
    save_rig(stereo, good)
    data = good.read_bytes()
    loaded = []
    for n in _offsets(len(data)):
        cut = tmp_path / f"cut{ext}"
        cut.write_bytes(data[:n])
        try:
            back = load_rig(cut)
        except RigFileError as exc:
            assert str(cut) in str(exc) and exc.path == str(cut)
            assert "\n" not in str(exc)
            continue
        assert _same_geometry(back, stereo), f"a file cut at {n} bytes loaded a wrong rig"
        loaded.append(n)
    # Cut inside the derived keys (E, F, R1 … Q) is refused, not only at the start.
    assert len(loaded) <= 2, loaded


def test_truncated_camera_info_is_refused(stereo, tmp_path):
    save_camera_info(stereo, tmp_path)
    for which in ("left", "right"):
        data = (tmp_path / f"{which}.yaml").read_bytes()
        for n in _offsets(len(data)):
            d = tmp_path / f"cut_{which}{n}"
            d.mkdir()
            for other in ("left", "right"):
                (d / f"{other}.yaml").write_bytes((tmp_path / f"{other}.yaml").read_bytes())
            (d / f"{which}.yaml").write_bytes(data[:n])
            with pytest.raises(RigFileError, match=f"{which}.yaml") as info:
                load_camera_info(d / "left.yaml", d / "right.yaml")
            assert info.value.path == str(d / f"{which}.yaml")


@pytest.mark.parametrize("content", [b"", b"\x00\x01\x02garbage\xff\xfe" * 40,
                                     b"just some text\n", b"%YAML:1.0\n- 1\n- 2\n",
                                     b"<?xml version=\"1.0\"?>\n<opencv_storage>\n<M1>"])
@pytest.mark.parametrize("ext", [".yaml", ".xml", ".json"])
def test_empty_or_garbage_rig_file(tmp_path, content, ext):
    path = tmp_path / f"bad{ext}"
    path.write_bytes(content)
    with pytest.raises(RigFileError, match="bad") as info:
        load_rig(path)
    assert info.value.path == str(path)
    ci = tmp_path / "left.yaml"
    ci.write_bytes(content)
    with pytest.raises(RigFileError, match="left.yaml"):
        load_camera_info(ci, ci)


def _matrix_yaml(key: str, rows: int, cols: int, dt: str, data: str) -> str:
    return (f"{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: {dt}\n"
            f"   data: [ {data} ]\n")


@pytest.mark.parametrize("rows, cols, dt, data, why", [
    (4, 3, "d", "700., 0., 320., 0., 700., 240., 0., 0., 1.", "M1.data"),  # wrong rows
    (3, 4, "d", "700., 0., 320., 0., 700., 240., 0., 0., 1.", "M1.data"),  # wrong cols
    (3, 3, "q", "700., 0., 320., 0., 700., 240., 0., 0., 1.", "M1.dt"),    # unknown dtype
    (3, 3, "d", "700., 0., x, 0., 700., 240., 0., 0., 1.", "M1.data"),     # not a number
    (3, 3, "d", ".nan, 0., 320., 0., 700., 240., 0., 0., 1.", "M1.data"),  # NaN
    (1, 9, "d", "700., 0., 320., 0., 700., 240., 0., 0., 1.", "M1"),       # wrong shape
    ("x", 3, "d", "700., 0., 320.", "M1.rows"),  # FileNode.mat() tried to allocate 51 GB
    (-1, 3, "d", "700., 0., 320.", "M1.rows"),
    (3, 3, '""', "700., 0., 320., 0., 700., 240., 0., 0., 1.", "M1.dt"),
    # three channels, a bad channel count: cv2.FileStorage itself refuses the file
    (1, 3, "3d", "700., 0., 320.", None),
    (1, 1, "999d", "700.", None),
])
def test_malformed_opencv_matrix_names_the_key(tmp_path, stereo, rows, cols, dt, data, why):
    good = tmp_path / "good.yaml"
    save_rig(stereo, good)
    text = good.read_text()
    start = text.index("M1:")
    end = text.index("D1:")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text[:start] + _matrix_yaml("M1", rows, cols, dt, data) + text[end:])
    with pytest.raises(RigFileError, match=r"bad\.yaml: ") as info:
        load_rig(bad)
    assert info.value.key == why and info.value.path == str(bad)


@pytest.mark.parametrize("value", ["0", "-640", "640.5", "wide"])
def test_opencv_image_size_must_be_positive_integer(tmp_path, stereo, value):
    good = tmp_path / "good.yaml"
    save_rig(stereo, good)
    bad = tmp_path / "bad.yaml"
    bad.write_text(good.read_text().replace("image_width: 1280", f"image_width: {value}"))
    with pytest.raises(RigFileError, match=r"bad\.yaml: 'image_width' must be a positive") \
            as info:
        load_rig(bad)
    assert info.value.key == "image_width"


@pytest.mark.parametrize("size", [[0, 0], [-640, 480], [640.5, 480], [640], "640x480",
                                  [True, 480]])
def test_json_image_size_must_be_positive_integers(tmp_path, stereo, size):
    good = tmp_path / "good.json"
    save_rig(stereo, good)
    doc = json.loads(good.read_text())
    doc["right"]["image_size"] = size
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(RigFileError, match=r"bad\.json: right\.image_size must be") as info:
        load_rig(bad)
    assert info.value.key == "right.image_size"


@pytest.mark.parametrize("ext", [".yaml", ".json"])
def test_unknown_image_size_round_trips(tmp_path, stereo, ext):
    """A rig without image size is written without the key (a present one must be > 0)."""
    cams = [CameraModel.from_params(c.params) for c in (stereo.left, stereo.right)]
    sizeless = StereoRig(cams[0], cams[1], stereo.R, stereo.T)
    path = tmp_path / f"rig{ext}"
    save_rig(sizeless, path)
    back = load_rig(path)
    assert back.left.image_size == (0, 0) == back.right.image_size
    assert np.array_equal(back.T, stereo.T)


def test_camera_info_image_size_zero(tmp_path, stereo):
    save_camera_info(stereo, tmp_path)
    left = tmp_path / "left.yaml"
    left.write_text(left.read_text().replace("image_width: 1280", "image_width: 0"))
    with pytest.raises(RigFileError, match=r"left\.yaml: 'image_width' must be a positive"):
        load_camera_info(left, tmp_path / "right.yaml")


def test_missing_or_directory_rig_path_is_a_rig_error(tmp_path):
    with pytest.raises(RigFileNotFoundError, match=r"nothere\.yaml does not exist"):
        load_rig(tmp_path / "nothere.yaml")
    d = tmp_path / "adir.yaml"
    d.mkdir()
    with pytest.raises(RigFileNotFoundError, match=r"adir\.yaml is a directory"):
        load_rig(d)
    with pytest.raises(RigFileNotFoundError, match=r"adir\.yaml is a directory"):
        load_camera_info(d, d)


@pytest.mark.parametrize("key, value", [("meta", [[]]), ("provenance", [1]),
                                        ("uncertainty", True), ("model", 3)])
def test_json_sections_of_the_wrong_type(tmp_path, stereo, key, value):
    """Found by the slow fuzz run: a list as meta was a ValueError from dict()."""
    good = tmp_path / "good.json"
    save_rig(stereo, good)
    doc = json.loads(good.read_text())
    doc[key] = value
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(RigFileError, match=rf"bad\.json: '{key}' must be") as info:
        load_rig(bad)
    assert info.value.key == key
