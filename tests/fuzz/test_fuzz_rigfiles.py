"""Fuzz: rig files (OpenCV YAML, the project's JSON) and ROS camera_info files
(:mod:`rig.io.rigfiles`, owned by "harden"), mutated from files that :func:`save_rig` and
:func:`save_camera_info` wrote."""

import json

import numpy as np
import pytest

from rig.io.camera_info import load_camera_info, read_camera_info, save_camera_info
from rig.io.rigfiles import load_rig, save_rig
from rig.stereo.rig import StereoRig
from rig.synth.render import default_rig
from tests.fuzz.fuzzing import BUDGETS, check_parser, file_contents, is_finite, json_contents


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    d = tmp_path_factory.mktemp("seeds")
    rig = default_rig()
    # fixed provenance: the seeds, hence the examples of the default run, are the same in
    # every run (the date and command line would change them)
    rig.meta = {"date": "2026-01-01T00:00:00+00:00", "command_line": ["rig", "calibrate"],
                "package_version": "0.1.0", "inputs": ["left", "right"]}
    save_rig(rig, d / "rig.yaml")
    save_rig(rig, d / "rig.json")
    left, right = save_camera_info(rig, d)
    return {"yaml": (d / "rig.yaml").read_text(), "json": json.loads((d / "rig.json").read_text()),
            "left": left.read_text(), "right": right}


def _valid_camera(cam):
    assert is_finite(cam.K, cam.dist) and cam.fx > 0 and cam.fy > 0


def _valid_rig(rig):
    assert isinstance(rig, StereoRig)
    _valid_camera(rig.left)
    _valid_camera(rig.right)
    assert is_finite(rig.R, rig.T) and rig.baseline > 0
    np.testing.assert_allclose(rig.R @ rig.R.T, np.eye(3), atol=1e-6)
    assert np.linalg.det(rig.R) > 0


def _loader(path, load):
    def parse(content: bytes):
        path.write_bytes(content)
        return load(path)
    return parse


@pytest.mark.parametrize("profile", BUDGETS)
def test_rig_yaml(profile, seeds, tmp_path):
    check_parser(profile, file_contents(seeds["yaml"]), _loader(tmp_path / "rig.yaml", load_rig),
                 _valid_rig)


@pytest.mark.parametrize("profile", BUDGETS)
def test_rig_json(profile, seeds, tmp_path):
    check_parser(profile, json_contents(seeds["json"]), _loader(tmp_path / "rig.json", load_rig),
                 _valid_rig)


@pytest.mark.parametrize("profile", BUDGETS)
def test_camera_info(profile, seeds, tmp_path):
    def valid(info):
        _valid_camera(info["camera"])
        assert info["R_rect"].shape == (3, 3) and info["P"].shape == (3, 4)
        assert is_finite(info["R_rect"], info["P"])

    check_parser(profile, file_contents(seeds["left"]),
                 _loader(tmp_path / "left.yaml", read_camera_info), valid)


@pytest.mark.parametrize("profile", BUDGETS)
def test_camera_info_pair(profile, seeds, tmp_path):
    check_parser(profile, file_contents(seeds["left"]),
                 _loader(tmp_path / "left.yaml", lambda p: load_camera_info(p, seeds["right"])),
                 _valid_rig)
