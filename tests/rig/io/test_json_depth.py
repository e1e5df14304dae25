"""JSON files nested 100,000 deep: one named error (or, for the detection cache, a warning
and a rebuilt cache), never a RecursionError."""

from __future__ import annotations

import json

import pytest

from rig.errors import CorrespondenceFileError, RigFileError
from rig.io.jsontext import MAX_DEPTH, json_depth, loads

DEEP = "[" * 100_000 + "]" * 100_000


def test_depth_is_counted_outside_strings():
    assert json_depth('{"a": [1, {"b": "[[[[[[\\"[["}]}') == (3, 10)
    assert json_depth("17") == (0, -1)
    doc = {"T": [[1.0] * 4] * 4, "meta": {"views": [[0, 1]], "name": "{[{["}}
    assert loads(json.dumps(doc)) == doc
    at_limit = "[" * MAX_DEPTH + "]" * MAX_DEPTH
    assert json_depth(at_limit)[0] == MAX_DEPTH and loads(at_limit) is not None
    with pytest.raises(json.JSONDecodeError, match=r"nested too deeply \(65 levels.*char 64"):
        loads("[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1))


def test_registration_nested_deep(tmp_path):
    from rig.io.registration import load_T_base_cam

    path = tmp_path / "registration.json"
    path.write_text('{"T_base_cam": ' + DEEP + "}")
    with pytest.raises(RigFileError, match="registration.json: the registration is not "
                                           "valid JSON .nested too deeply .100001 levels"):
        load_T_base_cam(path)


def test_rig_json_nested_deep(tmp_path):
    from rig.io.rigfiles import load_rig

    path = tmp_path / "rig.json"
    path.write_text(DEEP)
    with pytest.raises(RigFileError, match="rig.json: not valid JSON .nested too deeply "
                                           ".100000 levels"):
        load_rig(path)


def test_correspondences_nested_deep(tmp_path):
    from rig.io.correspondences import read_correspondences

    path = tmp_path / "c.json"
    path.write_text('{"views": ' + DEEP + "}")
    with pytest.raises(CorrespondenceFileError, match="c.json: not readable JSON"):
        read_correspondences(path)


def test_detection_cache_nested_deep_is_rebuilt(tmp_path, capsys):
    from rig.io.corner_cache import load_cache

    path = tmp_path / "detections_cache.json"
    path.write_text('{"version": 1, "pairs": ' + DEEP + "}")
    assert load_cache(path)["pairs"] == {}
    err = capsys.readouterr().err
    assert "unreadable detection cache ignored (nested too deeply (100001" in err


def test_guide_registration_nested_deep(tmp_path, capsys):
    from rig.cli import main

    path = tmp_path / "registration.json"
    path.write_text(DEEP)
    assert main(["guide", "--frame", "camera", "--registration", str(path),
                 "--target", "0.1", "0", "0.8"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "registration.json" in err[0] and "nested" in err[0], err
