"""T_base_cam from configs and JSON files: parsed in rig, validated by check_transform."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rig.errors import RigFileError
from rig.io.registration import T_base_cam_from_config, load_T_base_cam

TRUE_T = np.eye(4)
TRUE_T[:3, :3] = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
TRUE_T[:3, 3] = [0.8, -0.3, 1.1]


def _bad(kind: str) -> np.ndarray:
    T = TRUE_T.copy()
    if kind == "scale 2":
        T[:3, :3] *= 2
    elif kind == "zero rotation":
        T[:3, :3] = 0
    elif kind == "reflection":
        T[:3, 0] *= -1
    elif kind == "last row":
        T[3, 2] = 0.5
    return T


BAD = {"scale 2": "scaled by 2", "zero rotation": "zero rotation", "reflection": "reflection",
       "last row": "last row"}


def test_T_base_cam_from_config():
    T = T_base_cam_from_config({"T_base_cam": TRUE_T.tolist()})
    np.testing.assert_array_equal(T, TRUE_T)
    rv = Rotation.from_matrix(TRUE_T[:3, :3]).as_rotvec()
    T2 = T_base_cam_from_config({"rotation_vector": rv, "translation": TRUE_T[:3, 3]})
    assert np.abs(T2 - TRUE_T).max() < 1e-12
    with pytest.raises(ValueError):
        T_base_cam_from_config({"T_base_cam": np.eye(3).tolist()})
    with pytest.raises(RigFileError, match=r"demo\.toml: rotation_vector must be 3 finite"):
        T_base_cam_from_config({"rotation_vector": [0, np.nan, 0], "translation": [0, 0, 0]},
                               "demo.toml")
    with pytest.raises(RigFileError, match=r"demo\.toml: missing key 'T_base_cam'"):
        T_base_cam_from_config({"translation": [0, 0, 0]}, "demo.toml")


@pytest.mark.parametrize("kind", sorted(BAD))
def test_a_non_rigid_T_base_cam_is_refused_naming_source_and_key(kind, tmp_path):
    with pytest.raises(RigFileError, match=BAD[kind]) as info:
        T_base_cam_from_config({"T_base_cam": _bad(kind).tolist()}, "demo.toml")
    assert str(info.value).startswith("demo.toml: T_base_cam")
    assert info.value.key == "T_base_cam" and "\n" not in str(info.value)
    path = tmp_path / "R.json"
    path.write_text(json.dumps({"T_base_cam": _bad(kind).tolist()}))
    with pytest.raises(RigFileError, match=BAD[kind]) as info:
        load_T_base_cam(path)
    assert str(info.value).startswith(f"{path}: T_base_cam") and info.value.path == str(path)
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps({"meta": {"T_base_cam": _bad(kind).tolist()}}))
    with pytest.raises(RigFileError, match=BAD[kind]) as info:
        load_T_base_cam(rig, "meta.T_base_cam")
    assert str(info.value).startswith(f"{rig}: meta.T_base_cam")


def test_load_T_base_cam_reads_good_files_and_names_bad_ones(tmp_path):
    path = tmp_path / "registration.json"
    path.write_text(json.dumps({"T_base_cam": TRUE_T.tolist(), "marker_flange": [0, 0, 0]}))
    np.testing.assert_array_equal(load_T_base_cam(path), TRUE_T)
    for text, words in (("{", "not valid JSON"), ("[1, 2]", "missing key 'T_base_cam'"),
                        ('{"T_base_cam": "eye"}', "4x4"),
                        ('{"T_base_cam": [[1, 2], [3]]}', "not a 4x4 array of numbers")):
        path.write_text(text)
        with pytest.raises(RigFileError, match=words) as info:
            load_T_base_cam(path)
        assert str(info.value).startswith(str(path))
    with pytest.raises(RigFileError, match="cannot read the registration"):
        load_T_base_cam(tmp_path / "missing.json")
