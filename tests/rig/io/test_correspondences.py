"""Correspondence files of ``rig calibrate-points``: values of the wrong type and deeply
nested JSON are CorrespondenceFileErrors naming the file and the key."""

import json

import numpy as np
import pytest

from rig.cli import main
from rig.errors import CorrespondenceFileError
from rig.io.correspondences import read_correspondences, write_correspondences
from rig.synth.paper_sim import PAPER_CAMERA, simulate_views


def _good_doc():
    obj, img, *_ = simulate_views(PAPER_CAMERA, 3, 0.0, np.random.default_rng(1))
    return {"format": "rig-correspondences", "format_version": 1, "image_size": [768, 576],
            "views": [{"name": f"v{i}", "object_points": X.tolist(), "image_points": u.tolist()}
                      for i, (X, u) in enumerate(zip(obj, img, strict=True))]}


@pytest.mark.parametrize("edit, says", [
    (lambda d: d.update(format_version="2"), "format_version must be a number"),
    (lambda d: d.update(views={"a": 1}), "'views' must be a list"),
    (lambda d: d.update(views=7), "'views' must be a list"),
    (lambda d: d["views"].__setitem__(1, "view"), "views[1] must be an object"),
    (lambda d: d["views"][0].update(image_points=5), "views[0].image_points must be rows"),
    (lambda d: d["views"][0].update(object_points=[[1, 2, 3, 4]]),
     "views[0].object_points must be rows of 2 or 3"),
    (lambda d: d["views"][2].update(image_points=[[1, "a"]]),
     "views[2].image_points must be a list of numbers"),
    (lambda d: d["views"][0].update(name=[1]), "views[0].name must be a string"),
    (lambda d: d.update(image_size="640x480"), "image_size must be [width, height]"),
    (lambda d: d.update(image_size=640), "image_size must be [width, height]"),
    (lambda d: d.update(image_size=[640, -1]), "image_size must be [width, height]"),
    (lambda d: d.update(image_size=[True, 480]), "image_size must be [width, height]"),
])
def test_wrong_types_are_named(tmp_path, edit, says):
    doc = _good_doc()
    edit(doc)
    p = tmp_path / "c.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(CorrespondenceFileError, match="c.json: ") as exc:
        read_correspondences(p)
    assert says in str(exc.value)


def test_a_huge_integer_is_a_named_error(tmp_path):
    # before: OverflowError (int too large to convert to float) from numpy
    doc = _good_doc()
    p = tmp_path / "c.json"
    p.write_text(json.dumps(doc).replace("768", "1" + "0" * 400, 1))
    with pytest.raises(CorrespondenceFileError, match="image_size must be"):
        read_correspondences(p)
    doc["views"][1]["image_points"][0][0] = 10 ** 400
    p.write_text(json.dumps(doc))
    with pytest.raises(CorrespondenceFileError, match=r"views\[1\].image_points must be a list"):
        read_correspondences(p)


def test_deeply_nested_json_is_a_named_error(tmp_path, capsys):
    p = tmp_path / "deep.json"
    p.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(CorrespondenceFileError, match="nested too deeply"):
        read_correspondences(p)
    assert main(["calibrate-points", str(p)]) == 2
    assert "deep.json: not readable JSON" in capsys.readouterr().err


def test_valid_files_still_read_exactly(tmp_path):
    doc = _good_doc()
    p = tmp_path / "c.json"
    doc["image_size"] = [768.0, 576.0]  # integral floats are sizes too
    p.write_text(json.dumps(doc))
    c = read_correspondences(p)
    assert c.image_size == (768, 576) and c.names == ["v0", "v1", "v2"]
    np.testing.assert_array_equal(c.image_points[1], doc["views"][1]["image_points"])
    q = tmp_path / "w.json"
    write_correspondences(q, c.object_points, c.image_points, c.image_size, c.names)
    assert read_correspondences(q).names == c.names
