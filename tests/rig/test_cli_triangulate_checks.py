"""``rig triangulate`` says which points are not points in front of the rig (a wrong match, a
pair behind the cameras) and, with ``--strict``, refuses them (issue 22: a point behind the
cameras with a 46 px error used to come back with exit 0 and no word)."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.camera import CameraModel
from rig.cli import main
from rig.io.rigfiles import save_rig
from rig.stereo.rig import StereoRig


@pytest.fixture()
def rig_and_pairs(tmp_path):
    cam = CameraModel(800.0, 800.0, 320.0, 240.0, image_size=(640, 480))
    rig = StereoRig(cam, cam, np.eye(3), np.array([-0.12, 0.0, 0.0]))
    save_rig(rig, tmp_path / "rig.json")
    X = np.array([[0.05, -0.02, 0.9], [-0.1, 0.05, 1.1]])
    uv_l, uv_r = rig.project(X)
    uv_r = uv_r.copy()
    uv_r[1, 1] += 46.0  # not the same point: 46 px off its epipolar line
    # rays that meet behind the cameras: the right pixel to the right of the left one
    rows = [*zip(uv_l, uv_r, strict=True), (np.array([300.0, 240.0]), np.array([340.0, 240.0]))]
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("u_left,v_left,u_right,v_right\n" + "\n".join(
        ",".join(f"{v:.6f}" for v in np.r_[a, b]) for a, b in rows) + "\n")
    return tmp_path / "rig.json", pairs, X


def test_bad_points_are_warned_one_line_each(rig_and_pairs, tmp_path, capsys):
    rig, pairs, X = rig_and_pairs
    out = tmp_path / "pts.csv"
    assert main(["triangulate", "--rig", str(rig), "--points", str(pairs), "--out",
                 str(out)]) == 0
    captured = capsys.readouterr()
    # the σ's source is said: an assumed noise, not a measured one
    assert "1σ from --sigma 0.3 px, an assumed corner noise" in captured.out
    err = captured.err.strip().splitlines()
    assert len(err) == 2, err  # point 1: the 46 px mismatch; point 2: behind the cameras
    assert any(line.startswith("rig triangulate: warning: point 1: reprojection error")
               for line in err)
    assert any(line.startswith("rig triangulate: warning: point 2: behind a camera")
               for line in err)
    assert not any("point 0" in line for line in err)  # the good one
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[0, 1:4], X[0], atol=1e-9)


def test_strict_refuses_and_writes_nothing(rig_and_pairs, tmp_path, capsys):
    rig, pairs, _ = rig_and_pairs
    out = tmp_path / "pts.csv"
    assert main(["triangulate", "--rig", str(rig), "--points", str(pairs), "--out", str(out),
                 "--strict"]) == 2
    assert "2 of 3 points warned about (--strict); nothing was written" in capsys.readouterr().err
    assert not out.exists()


def test_a_looser_threshold_keeps_the_mismatch_quiet(rig_and_pairs, tmp_path, capsys):
    rig, pairs, _ = rig_and_pairs
    assert main(["triangulate", "--rig", str(rig), "--points", str(pairs), "--max-error",
                 "100"]) == 0
    err = capsys.readouterr().err
    assert "point 1" not in err and "point 2: behind a camera" in err
