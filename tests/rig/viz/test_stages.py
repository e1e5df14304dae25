"""Tests of rig.viz.stages: the layouts and what the stages log, read back from the file."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.camera import CameraModel, rotation_from_rvec
from rig.stereo.rig import StereoRig
from rig.viz.readback import first_screen, read_recording
from rig.viz.recording import FRAME_TIMELINE, SIM_TIMELINE, Recording
from rig.viz.stages import (
    CALIBRATION_PLOTS,
    ROBOT_PLOTS,
    T_WORLD_LEFT_DEFAULT,
    default_blueprint,
    log_targets,
    log_triangulation,
)


def _rig() -> StereoRig:
    cam = CameraModel(800.0, 790.0, 320.0, 240.0, image_size=(640, 480))
    return StereoRig(cam, cam, rotation_from_rvec(np.array([0.0, 0.02, 0.0])),
                     np.array([-0.12, 0.0, 0.0]))


@pytest.mark.parametrize(("timeline", "kw", "first_tab"), [
    (FRAME_TIMELINE, {}, "per-view RMS (px)"),
    (FRAME_TIMELINE, {"robot": False}, "per-view RMS (px)"),
    (SIM_TIMELINE, {"cameras": False, "calibration": False}, "joints (rad)"),
    (SIM_TIMELINE, {}, "joints (rad)"),
])
def test_layouts_name_their_timeline_and_views(tmp_path, timeline, kw, first_tab):
    path = tmp_path / "layout.rrd"
    with Recording(path, blueprint=default_blueprint(timeline, **kw)) as rec:
        rec.log_scalar("plots/per_view_rms/left", 0.1, frame=0)
    fs = first_screen(path)
    assert fs.timeline == timeline
    names = set(fs.views)
    plots = (CALIBRATION_PLOTS if kw.get("calibration", True) else ()) + \
        (ROBOT_PLOTS if kw.get("robot", True) else ())
    assert {n for _k, _o, n in plots} | {"log"} <= names
    assert ({"left camera", "right camera"} <= names) == kw.get("cameras", True)
    world = [n for n, v in fs.views.items() if v["class"] == "3D"]
    assert world == ["world (robot base, Z up)" if kw.get("robot", True)
                     else "world (left camera, Z up)"]
    # the tab shown first is a plot of the timeline the file opens on
    from rig.viz.readback import read_blueprint

    bp = read_blueprint(path)
    tabs = [c for e, c in bp.items() if e.startswith("/container/")
            and int(c["ContainerBlueprint:container_kind"].latest[0]) == 1]
    assert len(tabs) == 1
    first = str(tabs[0]["ContainerBlueprint:contents"].latest[0])
    assert fs.views[first_tab]["path"] == "/" + first


def test_triangulated_points_are_drawn_in_the_world(tmp_path):
    rig = _rig()
    rng = np.random.default_rng(4)
    X_left = rng.uniform([-0.2, -0.1, 0.6], [0.2, 0.1, 1.2], (40, 3))
    tri = rig.triangulate(*rig.project(X_left))
    labels = [f"p{i}" for i in range(40)]
    path = tmp_path / "tri.rrd"
    layout = default_blueprint("log_time", cameras=False, calibration=False, robot=False)
    with Recording(path, blueprint=layout) as rec:
        log_triangulation(rec, rig, tri, labels)
    data = read_recording(path)
    # world = left camera frame turned Z up: x → x, z (forward) → y, y (down) → −z
    X_world = np.c_[X_left[:, 0], X_left[:, 2], -X_left[:, 1]]
    np.testing.assert_allclose(data["points/triangulated"]["Points3D:positions"].latest,
                               X_world, atol=1e-5)
    np.testing.assert_allclose(data["rig/left"]["Transform3D:translation"].latest[0],
                               T_WORLD_LEFT_DEFAULT[:3, 3])
    # the camera centre of the right camera: C = -Rᵀ T in the left frame
    C = -rig.R.T @ rig.T
    np.testing.assert_allclose(data["rig/right"]["Transform3D:translation"].latest[0],
                               [C[0], C[2], -C[1]], atol=1e-6)
    fs = first_screen(path)
    assert fs.labels_3d == []  # 40 labels would pile up: shown on hover only
    assert fs.log_entries == 2 and fs.unprojected_2d == []  # the points; their errors


def test_target_images_need_their_time(tmp_path):
    with Recording(tmp_path / "t.rrd") as rec:
        with pytest.raises(ValueError, match="pass t, the sim_time"):
            log_targets(rec, {}, np.eye(4), images=(np.zeros((4, 4)), np.zeros((4, 4))))


def _hue_deg(rgb) -> float:
    import colorsys

    return 360.0 * colorsys.rgb_to_hsv(*(np.asarray(rgb[:3], float) / 255.0))[0]


def test_both_corner_kinds_are_seen_alike_in_both_cameras(tmp_path):
    """Detected and reprojected corners in both cameras, each kind with one draw order,
    radius and colour whatever the camera; the reprojected (smaller) on top of the detected
    (larger), so that where they coincide both are seen (before, one hid the other, in a
    different order per camera); left and right in colours far apart in hue."""
    from rig.viz.recording import CAMERA_COLORS

    rig = _rig()
    path = tmp_path / "corners.rrd"
    rng = np.random.default_rng(1)
    uv = rng.uniform(50, 400, (20, 2))
    with Recording(path) as rec:
        for cam, model in (("left", rig.left), ("right", rig.right)):
            rec.log_camera(cam, model, np.eye(4))
            rec.log_corners(cam, 0, uv, uv + 0.01)
    data = read_recording(path)
    style = {}
    for cam in ("left", "right"):
        for kind in ("detected", "reprojected"):
            ent = data[f"/rig/{cam}/image/{kind}"]
            assert ent["Points2D:positions"][-1].shape == (20, 2)
            style[cam, kind] = tuple(float(np.ravel(ent[f"Points2D:{c}"][-1])[0])
                                     for c in ("draw_order", "radii", "colors"))
    for kind in ("detected", "reprojected"):
        assert style["left", kind] == style["right", kind], kind
    order_d, radius_d, color_d = style["left", "detected"]
    order_r, radius_r, color_r = style["left", "reprojected"]
    assert order_r > order_d  # the small marker drawn over the large one
    assert abs(radius_r) < 0.6 * abs(radius_d)  # negative radii: UI points
    assert color_r != color_d
    # the frustums in the camera's colours, left and right ≥ 90° apart in hue
    colors = {cam: np.ravel(data[f"/rig/{cam}"]["Pinhole:color"][-1])[0] for cam in
              ("left", "right")}
    assert colors["left"] != colors["right"]
    hue = {cam: _hue_deg(CAMERA_COLORS[cam]) for cam in ("left", "right")}
    d = abs(hue["left"] - hue["right"]) % 360
    assert min(d, 360 - d) >= 90


def test_the_board_is_drawn_as_a_textured_quad(tmp_path):
    """A planar grid's quad spans one square beyond its outer corners, its texture has one
    cell per square (corners + 1 per axis), alternating; a non-grid gets no quad."""
    from rig.viz.recording import board_quad

    nx, ny, sq = 9, 6, 0.035
    P = np.array([[i * sq, j * sq, 0.0] for j in range(ny) for i in range(nx)])
    corners, tex = board_quad(P, pixels_per_square=4)
    np.testing.assert_allclose(corners[[0, 2]], [[-sq, -sq, 0], [nx * sq, ny * sq, 0]],
                               atol=1e-12)
    assert tex.shape == ((ny + 1) * 4, (nx + 1) * 4, 3)
    cells = tex[::4, ::4, 0]
    assert np.all(cells[:, 1:] != cells[:, :-1]) and np.all(cells[1:] != cells[:-1])
    assert board_quad(P[:-1]) is None
    path = tmp_path / "board.rrd"
    with Recording(path) as rec:
        rec.log_board_pose(2, np.eye(4), P)
    mesh = read_recording(path)["/board/plane"]
    np.testing.assert_allclose(mesh["Mesh3D:vertex_positions"][-1], corners, rtol=1e-6)
    assert mesh["Mesh3D:vertex_positions"].times["frame"][-1] == 2


def test_a_multi_line_text_is_one_log_row_per_line(tmp_path):
    """The log view shows a row's first line only: a summary goes in one row per line."""
    path = tmp_path / "rows.rrd"
    with Recording(path) as rec:
        rec.log_text_rows("log/x", "stereo: rms 0.02 px\n\n param left right\n    fx 850 845",
                          frame=0)
    rows = read_recording(path)["/log/x"]["TextLog:text"]
    assert [str(r[0]) for r in rows] == ["stereo: rms 0.02 px", " param left right",
                                        "    fx 850 845"]


def test_a_long_log_line_goes_on_in_rows_between_words(tmp_path):
    """A line longer than a row shows whole: cut between words into indented rows that
    put the same words back, each within the row's width; short lines stay as they are."""
    from rig.viz.recording import LOG_ROW_CHARS

    words = [f"w{i}:{'x' * (i % 7)}" for i in range(60)]
    long = "target 12: " + " ".join(words)
    assert len(long) > 2 * LOG_ROW_CHARS
    path = tmp_path / "long.rrd"
    with Recording(path) as rec:
        rec.log_text_rows("log/x", f"short line\n{long}", frame=0)
    rows = [str(r[0]) for r in read_recording(path)["/log/x"]["TextLog:text"]]
    assert rows[0] == "short line" and len(rows) >= 4
    assert all(len(r) <= LOG_ROW_CHARS for r in rows)
    assert all(r.startswith("    ") for r in rows[2:]) and not rows[1].startswith(" ")
    assert " ".join(r.strip() for r in rows[1:]).split() == long.split()


def test_a_fisheye_map_without_image_corners_is_logged(tmp_path):
    """A fisheye's image corners lie beyond its image circle: its map has no corner figure
    (None), and logging it into the recording says so instead of failing (it raised
    TypeError on ``None:.2f``, after the calibration's work was done)."""
    from rig.viz.stages import log_uncertainty_maps

    sig = np.full((4, 6), np.nan)
    sig[1:3, 2:4] = [[0.05, 0.2], [0.1, 0.3]]
    m = {"camera": "left", "image_size": [960, 600], "distance": 0.316, "centre_px": 0.05,
         "corner_px": None,
         "median_px": 0.15, "median_covered_px": 0.08,
         "grid": {"u": np.arange(6.0), "v": np.arange(4.0), "sigma_px": sig}}
    path = tmp_path / "u.rrd"
    with Recording(path) as rec:
        log_uncertainty_maps(rec, [m])
    rec_ = read_recording(path)
    text = " ".join(str(t) for t in rec_["/log/calibration"]["TextLog:text"].latest)
    assert "left: projection 1σ at 0.316 m" in text and "corner – px" in text


def test_visible_scale_is_a_round_factor_that_shows_the_ellipsoids():
    from rig.viz.stages import TRIANGULATED_RADIUS, visible_scale

    assert visible_scale(np.full((5, 3), 0.05)) == 1.0  # already larger than the points
    half = np.array([[0.0002, 0.0003, 0.0012]] * 4)  # 3σ of a close fisheye corner (m)
    k = visible_scale(half)
    assert k in (5.0, 10.0) and k * 0.0012 >= 2 * TRIANGULATED_RADIUS > k / 2 * 0.0012
    assert visible_scale(np.full((2, 3), np.nan)) == 1.0


def test_triangulation_recording_shows_its_images_and_visible_ellipsoids(tmp_path):
    """With the images the points came from in the camera views (their pixels as detected
    corners), and 3σ ellipsoids drawn at a stated scale where true size hides them."""
    rig = _rig()
    X_left = np.array([[0.0, 0.0, 0.5], [0.05, 0.02, 0.5], [-0.05, 0.01, 0.55]])
    uv = rig.project(X_left)
    tri = rig.triangulate(*uv, pixel_sigma=0.1)
    ims = (np.full((480, 640), 90, np.uint8), np.full((480, 640), 160, np.uint8))
    path = tmp_path / "tri.rrd"
    layout = default_blueprint("log_time", cameras=True, calibration=False, robot=False)
    with Recording(path, blueprint=layout) as rec:
        log_triangulation(rec, rig, tri, ["a", "b", "c"], images=ims, uv=uv)
    data = read_recording(path)
    for cam, px in zip(("left", "right"), uv, strict=True):
        assert f"/rig/{cam}/image" in data
        np.testing.assert_allclose(
            data[f"/rig/{cam}/image/detected"]["Points2D:positions"].latest - 0.5, px,
            atol=1e-3)
    scaled = [e for e in data if e.startswith("/points/uncertainty_3sigma_x")]
    assert len(scaled) == 1
    k = float(scaled[0].rsplit("_x", 1)[1])
    half = data[scaled[0]]["Ellipsoids3D:half_sizes"].latest
    assert k > 1 and np.median(half.max(axis=1)) >= 2 * 0.004
    text = " ".join(str(t) for t in data["/log/triangulation"]["TextLog:text"].latest)
    assert f"drawn ×{k:g}" in text
    fs = first_screen(path)
    assert fs.unprojected_2d == []


def _view_parts(bp, view: dict, part: str) -> dict:
    return {k: r.latest for k, r in bp.get(f"{view['path']}/{part}", {}).items()}


def test_time_series_legends_cover_no_data(tmp_path):
    """Every time-series legend of a layout built on close: hidden for one series; otherwise
    top right, with a y range whose top band (the legend's rows) holds no value."""
    from rig.viz.plot_legend import LEGEND_MARGIN, LEGEND_ROW, plot_height
    from rig.viz.readback import blueprint_views, read_blueprint
    from rig.viz.stages import default_layout

    path = tmp_path / "legend.rrd"
    q = np.linspace(-3.5, 0.7, 6)
    with Recording(path, blueprint=default_layout(SIM_TIMELINE, robot=True)) as rec:
        for k in range(20):  # six joints spanning −3.5…0.7 rad, one IK error, two RMS lines
            rec.log_scalar("plots/joints/reported_rad", q * (1 + 0.01 * k), t=0.1 * k)
            rec.log_scalar("plots/ik/position_error_m", 1e-6 * k, t=0.1 * k)
            rec.log_scalar("plots/per_view_rms/left", 0.3 + 0.01 * k, frame=k)
            rec.log_scalar("plots/per_view_rms/right", 0.2, frame=k)
    assert set(rec.plot_extents) == {"/plots/joints/reported_rad", "/plots/ik/position_error_m",
                                     "/plots/per_view_rms/left", "/plots/per_view_rms/right"}
    bp = read_blueprint(path)
    views = blueprint_views(bp)
    series = {"joints (rad)": (6, q.min() * 1.19, q.max() * 1.19),
              "per-view RMS (px)": (2, 0.2, 0.49)}
    for name, v in views.items():
        if v["class"] != "TimeSeries":
            continue
        legend = _view_parts(bp, v, "PlotLegend")
        if name not in series:  # one series or none: the view's name says what it is
            assert not bool(legend["PlotLegend:visible"][0]), name
            continue
        assert bool(legend["PlotLegend:visible"][0]) and int(legend["PlotLegend:corner"][0]) == 2
        bottom, top = _view_parts(bp, v, "ScalarAxis")["ScalarAxis:range"][0]
        n, lo, hi = series[name]
        # the tabs take 2 of the column's 2 + 2 + 1 shares (cameras, tabs, log)
        band = (n * LEGEND_ROW + LEGEND_MARGIN) / plot_height(2 / 5)
        assert band < 0.7  # the legend fits above the lines
        assert bottom < lo and hi < top - band * (top - bottom) * 0.999, name


def test_a_legend_that_would_fill_its_plot_is_hidden():
    from rig.viz.plot_legend import MAX_SHARE, legend_range, legend_share, time_series_view

    extents = {"/plots/joints/reported_rad": (6, -3.5, 0.7)}
    assert legend_share(6, 127.0) > MAX_SHARE > legend_share(6, 419.0)
    small = time_series_view("/plots/joints", "joints", extents, height=127.0)
    assert small.properties["PlotLegend"].visible.as_arrow_array().to_pylist() == [False]
    bottom, top = legend_range(6, -3.5, 0.7, height=419.0)
    # the legend's share of the height lies above the highest value
    assert (top - 0.7) / (top - bottom) == pytest.approx(legend_share(6, 419.0))
    assert bottom == pytest.approx(-3.5 - 0.05 * 4.2)


def test_the_3d_view_looks_at_what_was_logged(tmp_path):
    """Without a robot the eye looks at the centre of the cameras and points, from behind
    the rig (−y), left and above, as far as the scene is large; a stray point moves it not."""
    from rig.viz.readback import blueprint_views, read_blueprint
    from rig.viz.stages import default_layout

    rig = _rig()
    rng = np.random.default_rng(5)
    X_left = rng.uniform([-0.1, -0.05, 0.25], [0.1, 0.05, 0.3], (54, 3))  # a board at 0.27 m
    X_left[0] = [0.0, 0.0, 40.0]  # one point triangulated far away
    tri = rig.triangulate(*rig.project(X_left))
    path = tmp_path / "tri.rrd"
    with Recording(path, blueprint=default_layout("log_time", cameras=False,
                                                  calibration=False, robot=False)) as rec:
        log_triangulation(rec, rig, tri, [f"p{i}" for i in range(54)])
    bp = read_blueprint(path)
    (view,) = [v for v in blueprint_views(bp).values() if v["class"] == "3D"]
    eye = _view_parts(bp, view, "EyeControls3D")
    target = eye["EyeControls3D:look_target"][0]
    position = eye["EyeControls3D:position"][0]
    # world = left camera turned Z up: the board's centre is at y ≈ 0.27, the rig at y = 0
    assert 0.05 < target[1] < 0.3 and abs(target[2]) < 0.05
    offset = position - target
    assert offset[0] < 0 and offset[1] < 0 and offset[2] > 0
    assert 0.2 < np.linalg.norm(offset) < 1.5


def test_the_drive_state_plot_names_the_states_by_their_values():
    from guidance.cia402 import DriveState

    (name,) = [n for _k, o, n in ROBOT_PLOTS if o == "/plots/drive_state"]
    pairs = [p.strip().split(" ", 1) for p in name.split(": ", 1)[1].rstrip(")").split(",")]
    words = {"enabled": "OPERATION_ENABLED", "on": "SWITCHED_ON", "ready": "READY_TO_SWITCH_ON",
             "disabled": "SWITCH_ON_DISABLED", "quick stop": "QUICK_STOP_ACTIVE",
             "fault": "FAULT"}
    assert {int(v): DriveState[words[w]] for v, w in pairs} == \
        {int(DriveState[s]): DriveState[s] for s in words.values()}


def test_the_arm_fills_its_3d_view_wherever_it_reaches(tmp_path):
    """The robot's 3-D eye looks at the arm's links as they were logged (world = robot base):
    its target is inside the box of the link origins, the eye far enough to see the whole
    arm (its reach, ~1 m) and near enough that it fills the view, from the side and above."""
    from guidance import Puma560
    from rig.viz.readback import blueprint_views, read_blueprint
    from rig.viz.stages import default_layout

    robot = Puma560()
    q = np.array([0.486, 0.537, -3.54, -0.071, 0.762, 0.0])  # reaching to (0.5, 0.1, 0.4)
    path = tmp_path / "arm.rrd"
    with Recording(path, blueprint=default_layout(SIM_TIMELINE, calibration=False,
                                                  cameras=False, robot=True)) as rec:
        rec.log_robot_urdf(robot, use_loader=False)
        for k, s in enumerate(np.linspace(0, 1, 5)):
            rec.log_joint_transforms(robot.joint_names, s * q, t=0.1 * k)
    bp = read_blueprint(path)
    (view,) = [v for v in blueprint_views(bp).values() if v["class"] == "3D"]
    eye = _view_parts(bp, view, "EyeControls3D")
    target = eye["EyeControls3D:look_target"][0]
    position = eye["EyeControls3D:position"][0]
    origins = np.array([T[:3, 3] for s in np.linspace(0, 1, 5)
                        for _l, T in robot.link_placements(s * q)])
    lo, hi = origins.min(axis=0), origins.max(axis=0)
    assert np.all(target > lo - 0.01) and np.all(target < hi + 0.01)
    offset = position - target
    assert offset[1] < 0 and offset[2] > 0  # from −y (the arm's side) and above
    reach = np.linalg.norm(hi - lo)
    assert reach < np.linalg.norm(offset) < 2.5 * reach
