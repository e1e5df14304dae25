"""A rig of two splined cameras through rectification, triangulation and its files.

Oracles: points placed in 3D and projected by the cameras (the triangulation must find
them again, the rectified rows of a correspondence must agree), and the files read back.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from calibration.camera import CameraModel, intrinsic_names
from calibration.poses import rotation_from_rvec
from rig.cli import main
from rig.io.rigfiles import load_json, save_json, save_opencv
from rig.stereo.rectify import rectify_points
from rig.stereo.rig import StereoRig
from rig.stereo.triangulate import triangulate

SIZE = (640, 400)
LENS = "splined-8x6-fov110x75"


def _camera(seed, c):
    n = len(intrinsic_names(LENS))
    p = np.random.default_rng(seed).normal(0, 0.01, n)
    p[:5] = 330, 331, c[0], c[1], 0.0
    return CameraModel.from_params(p, SIZE, LENS)


def _rig():
    R = rotation_from_rvec(np.array([0.01, -0.03, 0.005]))
    return StereoRig(_camera(0, (322, 198)), _camera(1, (318, 203)), R,
                     np.array([-0.1, 0.002, 0.001]))


def _points(rig, n=200, seed=2):
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-0.6, 0.6, (n, 2)), rng.uniform(0.8, 3.0, n)]
    uv_l = rig.left.project(X)
    uv_r = rig.right.project(X @ rig.R.T + rig.T)
    ok = np.all((uv_l > 0) & (uv_l < SIZE) & (uv_r > 0) & (uv_r < SIZE), axis=1)
    return X[ok], uv_l[ok], uv_r[ok]


def test_triangulation_finds_the_points_again():
    rig = _rig()
    X, uv_l, uv_r = _points(rig)
    assert len(X) > 100
    tri = triangulate(rig, uv_l, uv_r)
    assert tri.in_lens.all() and tri.converged.all()
    np.testing.assert_allclose(tri.X_left, X, atol=1e-7)


def test_rectified_rows_of_a_correspondence_agree():
    rig = _rig()
    _, uv_l, uv_r = _points(rig)
    for rect in (None, rig.chosen_rectification(maps=True)):
        ql, qr = rectify_points(rig, uv_l, uv_r, rect)
        assert np.abs(ql[:, 1] - qr[:, 1]).max() < 1e-6
    # the maps send a rectified pixel to the source pixel of its ray
    rect = rig.chosen_rectification(maps=True)
    mx, my = rect.map_left
    assert mx.shape == (rect.image_size[1], rect.image_size[0])
    ql, _ = rectify_points(rig, uv_l, uv_r, rect)
    inside = np.all((ql > 1) & (ql < np.array(rect.image_size) - 2), axis=1)
    back = np.stack([cv2.remap(m, ql[inside, None, :].astype(np.float32), None,
                               cv2.INTER_LINEAR)[:, 0] for m in (mx, my)], axis=-1)
    np.testing.assert_allclose(back, uv_l[inside], atol=0.05)


def test_files_carry_the_splined_lens_and_the_yaml_its_stand_in(tmp_path):
    rig = _rig()
    back = load_json(save_json(rig, tmp_path / "rig.json"))
    assert back.left.lens == LENS
    np.testing.assert_allclose(back.right.params, rig.right.params)
    text = save_opencv(rig, tmp_path / "rig.yaml").read_text()
    assert "nearest" in text and LENS in text
    fs = cv2.FileStorage(str(tmp_path / "rig.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("lens").string() in ("rational", "fisheye")


@pytest.mark.slow
def test_a_splined_rig_says_the_curvature_weight_both_cameras_use(tmp_path):
    # rig.json carries the left camera's choice (the right is fitted at the same weight),
    # and the weight it reports is the one in both lenses' names
    seq = tmp_path / "seq"
    assert main(["synth", "--out", str(seq), "--frames", "10", "--seed", "4", "--quiet"]) == 0
    out = tmp_path / "rig.json"
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", "chessboard:9x6:0.035", "--lens", "splined", "--out", str(out),
                 "--quiet", "--no-report"]) == 0
    doc = json.loads(out.read_text())
    weight = doc["meta"]["spline_weight"]
    rig = load_json(out)
    assert rig.left.lens == rig.right.lens
    assert rig.left.lens.endswith(f"-curv{weight['chosen']:.4g}")
    w = np.array(weight["weights"])
    i = int(np.argmin(np.abs(np.log(w / weight["chosen"]))))
    assert abs(w[i] / weight["chosen"] - 1) < 1e-3  # one of the candidates
    heldout = np.array(weight["heldout_rms_px"])
    assert heldout[i] <= 1.1 * heldout.min()  # and one that predicts left-out views well
