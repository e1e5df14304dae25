"""Numbers in files: digits grouped with underscores are refused (Python's float() reads
'1_000' as 1000), and a 300-digit number is quoted compactly in the error."""

from __future__ import annotations

import json

import pytest

from rig.errors import CorrespondenceFileError, PixelPairsFileError, RigFileError


def test_pairs_csv_with_underscores(tmp_path):
    from rig.io.pairs import read_pixel_pairs

    path = tmp_path / "pairs.csv"
    path.write_text("u_left,v_left,u_right,v_right\n1_000,500,550,500\n")
    with pytest.raises(PixelPairsFileError, match=r"pairs.csv:2: expected 4 numbers .*1_000"):
        read_pixel_pairs(path)
    path.write_text("u_left,v_left,u_right,v_right\n1000,500,550,500\n")
    assert read_pixel_pairs(path).uv_left.tolist() == [[1000.0, 500.0]]


def test_zhang_files_with_underscores(tmp_path):
    from rig.io.correspondences import parse_zhang_points, read_correspondences

    (tmp_path / "Model.txt").write_text("0 0 1 0 1 1 0 1\n")
    (tmp_path / "data1.txt").write_text("1_0 0 11 0 11 11 0 11\n")
    with pytest.raises(CorrespondenceFileError, match=r"data1.txt: .*without underscores"):
        read_correspondences(tmp_path, image_size=(64, 48))
    assert parse_zhang_points("10 0 11 0").tolist() == [[10.0, 0.0], [11.0, 0.0]]


def test_a_300_digit_format_version_is_quoted_compactly(tmp_path):
    from rig.io.correspondences import read_correspondences
    from rig.io.rigfiles import load_rig

    path = tmp_path / "c.json"
    path.write_text(json.dumps({"format_version": 10**300, "image_size": [64, 48],
                                "views": []}))
    with pytest.raises(CorrespondenceFileError, match=r"format_version 1.00e\+300\)") as e:
        read_correspondences(path)
    assert len(str(e.value)) < 200
    path = tmp_path / "rig.json"
    path.write_text(json.dumps({"format": "stereo-rig-guidance/stereo-rig",
                                "format_version": 10**300}))
    with pytest.raises(RigFileError) as e:
        load_rig(path)
    assert "000000" not in str(e.value) and len(str(e.value)) < 300, str(e.value)
