"""Tests of rig.viz.readback: the stored blueprint and the first screen of a file."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb

from calibration.camera import CameraModel
from rig.viz.readback import blueprint_views, first_screen, read_blueprint
from rig.viz.recording import Recording


def _layout():
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial3DView(origin="/", name="world"),
                       rrb.Spatial2DView(origin="/rig/left", name="left camera"),
                       rrb.TextLogView(origin="/log", name="log")),
        rrb.TimePanel(timeline="frame"),
    )


def _write(path):
    cam = CameraModel(800.0, 800.0, 320.0, 240.0, image_size=(640, 480))
    image = np.zeros((480, 640), np.uint8)
    with Recording(path, blueprint=_layout()) as rec:
        rec.log_camera("left", cam, np.eye(4))
        rec.log_image("left", image, frame=0)                   # on frame, under the pinhole
        rec.log_corners("left", 0, [[10.0, 20.0]], [[10.5, 20.5]])
        rec.log("loose/image", rr.Image(image), t=1.0)         # 2-D without a pinhole
        rec.log_points3d("a", np.zeros((3, 3)), labels=["p0", "p1", "p2"])
        rec.log_points3d("b", np.ones((2, 3)), labels=["q0", "q1"], show_labels=False)
        rec.log_scalar("plots/s", 1.0, t=0.5)                   # sim_time only
        rec.log_text("log/x", "on frame", frame=2)
        rec.log_text("log/x", "on both", frame=3, t=2.0)
        rec.log_text("log/x", "on sim_time", t=3.0)
        rec.log_text("log/x", "on no timeline")


def test_first_screen_of_a_known_file(tmp_path):
    path = tmp_path / "known.rrd"
    _write(path)
    views = blueprint_views(read_blueprint(path))
    assert {n: (v["class"], v["origin"]) for n, v in views.items()} == {
        "world": ("3D", "/"), "left camera": ("2D", "/rig/left"), "log": ("TextLog", "/log")}
    fs = first_screen(path)
    assert fs.timeline == "frame"
    assert fs.shown["left camera"] == ["/rig/left", "/rig/left/image",
                                       "/rig/left/image/detected",
                                       "/rig/left/image/reprojected",
                                       "/rig/left/image/residuals"]
    assert "/plots/s" not in fs.shown["world"] and "/loose/image" not in fs.shown["world"]
    assert sorted(fs.labels_3d) == ["p0", "p1", "p2"]
    assert fs.log_entries == 2
    assert fs.unprojected_2d == ["/loose/image"]


def test_a_file_without_blueprint_is_named(tmp_path):
    path = tmp_path / "bare.rrd"
    with Recording(path) as rec:
        rec.log_points3d("p", [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="bare.rrd holds no blueprint"):
        read_blueprint(path)
