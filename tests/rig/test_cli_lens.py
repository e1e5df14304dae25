"""``--lens`` on the command line: calibrate-points fits the lens asked for."""

from __future__ import annotations

import json

import numpy as np

from calibration import CameraModel
from rig.cli import main
from rig.io.correspondences import write_correspondences
from rig.synth.paper_sim import simulate_views

FISHEYE = CameraModel(300, 300.6, 380, 290, dist=(0.05, -0.01, 0.003, -0.001),
                      image_size=(768, 576), lens="fisheye")


def test_calibrate_points_with_a_fisheye_lens(tmp_path, capsys):
    obj, img, *_ = simulate_views(FISHEYE, 8, 0.0, np.random.default_rng(5))
    path = tmp_path / "fisheye.json"
    write_correspondences(path, obj, img, FISHEYE.image_size)
    out = tmp_path / "result.json"
    assert main(["calibrate-points", str(path), "--lens", "fisheye", "--out", str(out)]) == 0
    cam = json.loads(out.read_text())["mao2004"]["camera"]
    assert cam["lens"] == "fisheye" and cam["dist_order"] == "k1 k2 k3 k4"
    np.testing.assert_allclose(cam["dist"], FISHEYE.dist, atol=1e-7)
    np.testing.assert_allclose(cam["fx"], FISHEYE.fx, rtol=1e-8)
    assert json.loads(out.read_text())["mao2004"]["rms"] < 1e-6
    # the paper's lens (the default) cannot fit it: its residual says so
    assert main(["calibrate-points", str(path), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())["mao2004"]
    assert doc["camera"]["lens"] == "k1k2p1p2" and doc["rms"] > 0.1  # 1e5 × the fisheye fit
