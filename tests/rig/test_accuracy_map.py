"""``rig accuracy``: the workspace map of the predicted tool-tip 1σ, against an independent
evaluation of :mod:`rig.mission.accuracy` at its points, OpenCV's projection and the IK."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from rig.cli import main
from rig.mission.accuracy import (
    closed_loop_tip_covariance,
    open_loop_tip_covariance,
    repeatability_covariance,
)
from rig.mission.accuracy_map import R_FACE_UP, accuracy_map, load_registration

TOOL = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1]])


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The demo's true rig and a registration solved from its planned marker visits
    (triangulation noise 0.2 mm), written with the project's writers."""
    from guidance import Puma560, SafeWorkspace, register_rig_to_base
    from rig.demo import load_config
    from rig.demo.registration import plan_visits
    from rig.io.registration import save_registration
    from rig.io.rigfiles import save_rig
    from rig.synth.scenario import build_scenario

    spec = load_config()
    rng = np.random.default_rng(5)
    scen = build_scenario(spec, rng)
    arm = Puma560(safe_workspace=SafeWorkspace(z_min=0.05))
    q = np.array(plan_visits(spec.registration, arm, scen, rng, arm.qn))
    Tf = arm.fk_batch(q, frame="flange")
    p_base = np.einsum("nij,j->ni", Tf[:, :3, :3], scen.marker_offset) + Tf[:, :3, 3]
    T = scen.T_base_cam
    p_cam = (p_base - T[:3, 3]) @ T[:3, :3] + rng.normal(0, 2e-4, p_base.shape)
    reg = register_rig_to_base(p_cam, q, arm)
    tmp = tmp_path_factory.mktemp("accuracy")
    save_rig(scen.rig, tmp / "rig.yaml")
    save_registration(tmp / "registration.json", reg, q)
    tool_robot = Puma560(tool=TOOL, safe_workspace=SafeWorkspace(z_min=0.05))
    return tmp, scen.rig, reg, tool_robot


@pytest.fixture(scope="module")
def amap(inputs):
    _, rig, reg, robot = inputs
    return accuracy_map(rig, reg.T_base_cam, reg.covariance, robot, z=(0.1, 0.4),
                        spacing=0.08, pixel_sigma=0.07, repeatability=3e-5)


def test_registration_covariance_comes_back_from_the_visits(inputs, tmp_path):
    """A registration file without its covariance (as rig demo wrote them before): the
    covariance derived from its visits is the solver's."""
    import json

    tmp, _, reg, robot = inputs
    doc = json.loads((tmp / "registration.json").read_text())
    T, cov = load_registration(tmp / "registration.json", robot)
    np.testing.assert_allclose(cov, reg.covariance, rtol=0, atol=1e-12 * np.abs(cov).max())
    del doc["covariance"]
    (tmp_path / "old.json").write_text(json.dumps(doc))
    _, cov_old = load_registration(tmp_path / "old.json", robot)
    np.testing.assert_allclose(cov_old, reg.covariance, rtol=1e-9,
                               atol=1e-9 * np.abs(cov).max())


def test_map_equals_the_prediction_evaluated_at_its_points(inputs, amap):
    """At a few points: a sheet's 9 saddles projected and triangulated, the IK of the tool
    pointing down and rig.mission.accuracy's covariances, computed here point by point."""
    _, rig, reg, robot = inputs
    R, t = reg.T_base_cam[:3, :3], reg.T_base_cam[:3, 3]
    idx = np.argwhere(amap.marker_seen)
    assert len(idx) > 20
    saddles = np.array([[a, b, 0.0] for b in (-1, 0, 1) for a in (-1, 0, 1)]) * 0.025
    for k in idx[np.linspace(0, len(idx) - 1, 4).astype(int)]:
        k = tuple(k)
        p = amap.points[k]
        cov_sheet = []
        for centre in (p, p + R_FACE_UP @ np.array([0.16, 0.0, 0.02])):
            c_cam = (centre - t) @ R
            if centre is p:
                R_sheet = R.T @ R_FACE_UP
            else:  # the marker faces the left camera: z along the line of sight
                z = c_cam / np.linalg.norm(c_cam)
                x = np.cross(-(R.T @ [0, 0, 1.0]), z)
                x /= np.linalg.norm(x)
                R_sheet = np.column_stack([x, np.cross(z, x), z])
            X = saddles @ R_sheet.T + c_cam
            uv_l, uv_r = rig.project(X)
            tri = rig.triangulate(uv_l, uv_r, pixel_sigma=0.07)
            np.testing.assert_allclose(tri.X_left.mean(axis=0), c_cam, atol=1e-9)
            cov_sheet.append(tri.cov_left.sum(axis=0) / 81)  # the mean of 9, over 9
        goal = np.eye(4)
        goal[:3, :3], goal[:3, 3] = R_FACE_UP, p
        q = robot.ik(goal).q
        cov_arm = repeatability_covariance(robot, q, 3e-5)
        c_open = open_loop_tip_covariance(R, cov_sheet[0], reg.covariance, (p - t) @ R, cov_arm)
        c_closed = closed_loop_tip_covariance(R, cov_sheet[0], cov_sheet[1], reg.covariance,
                                              R_FACE_UP @ [0.16, 0.0, 0.02], cov_arm)
        for c, xyz, norm in ((c_open, amap.sigma_open_xyz_mm, amap.sigma_open_mm),
                             (c_closed, amap.sigma_closed_xyz_mm, amap.sigma_closed_mm)):
            np.testing.assert_allclose(xyz[k], 1000 * np.sqrt(np.diag(c)), rtol=1e-6)
            np.testing.assert_allclose(norm[k], 1000 * np.sqrt(np.trace(c)), rtol=1e-6)


def test_points_outside_a_camera_are_masked(inputs, amap):
    """``seen_left`` / ``seen_right`` against OpenCV's projection of every grid point
    (sheets face up, the cameras look down on them: seen = in front and inside)."""
    _, rig, reg, _ = inputs
    p_cam = (amap.points.reshape(-1, 3) - reg.T_base_cam[:3, 3]) @ reg.T_base_cam[:3, :3]
    for cam, X, seen in ((rig.left, p_cam, amap.seen_left),
                         (rig.right, p_cam @ rig.R.T + rig.T.reshape(3), amap.seen_right)):
        K, D = cam.to_opencv()
        uv = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, D)[0].reshape(-1, 2)
        w, h = cam.image_size
        inside = (X[:, 2] > 0.05) & (uv[:, 0] >= 0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0) \
            & (uv[:, 1] <= h)
        assert 0 < inside.sum() < len(inside)
        np.testing.assert_array_equal(seen.reshape(-1), inside)
    assert not np.any(amap.mask & ~(amap.seen_left & amap.seen_right & amap.reachable))
    assert np.all(np.isnan(amap.sigma_open_mm[~amap.mask]))
    assert np.all(np.isfinite(amap.sigma_open_mm[amap.mask]))


def test_reachable_points_are_those_the_ik_reaches(inputs, amap):
    """Reachable grid points: the tool tip gets there pointing down (single-goal IK, FK
    back); beyond 1 m of the shoulder or inside the pedestal's keep-out it does not."""
    from guidance import ForbiddenGoal, Unreachable

    _, _, _, robot = inputs
    P = amap.points.reshape(-1, 3)
    reach = amap.reachable.reshape(-1)
    assert 0 < reach.sum() < len(reach)
    for i in np.linspace(0, len(P) - 1, 25).astype(int):
        goal = np.eye(4)
        goal[:3, :3], goal[:3, 3] = R_FACE_UP, P[i]
        try:
            T = robot.fk(robot.ik(goal).q)
            ok = np.allclose(T, goal, atol=1e-8)
        except (Unreachable, ForbiddenGoal):
            ok = False
        assert ok == reach[i], P[i]
    r = np.hypot(P[:, 0], P[:, 1])
    assert not reach[r > 1.0].any() and not reach[r < 0.2].any()


def test_closed_loop_needs_the_tool_marker_in_view(inputs, amap):
    """The closed loop is predicted where the marker beside the tip is in both images."""
    assert amap.marker_seen.sum() < amap.mask.sum() or amap.marker_seen.all()
    assert np.all(np.isnan(amap.sigma_closed_mm[amap.mask & ~amap.marker_seen]))
    assert np.all(np.isfinite(amap.sigma_closed_mm[amap.marker_seen]))


def test_cli_writes_map_plot_and_recording(inputs, tmp_path, capsys):
    from rig.viz.readback import first_screen, read_recording

    d, rig, reg, robot = inputs
    out = tmp_path / "map.npz"
    assert main(["accuracy", "--rig", str(d / "rig.yaml"), "--registration",
                 str(d / "registration.json"), "--out", str(out), "--recording",
                 str(tmp_path / "map.rrd"), "--spacing", "0.1", "--z", "0.3",
                 "--tolerance", "1.0"]) == 0
    text = capsys.readouterr().out
    assert "open loop: predicted 1σ" in text and "within 1 mm" in text
    m = np.load(out)
    api = accuracy_map(rig, reg.T_base_cam, reg.covariance, robot, z=(0.3,), spacing=0.1,
                       pixel_sigma=0.06)
    for name in ("mask", "seen_left", "reachable", "points"):
        np.testing.assert_array_equal(m[name], getattr(api, name))
    np.testing.assert_allclose(m["sigma_open_mm"], api.sigma_open_mm, rtol=1e-9)
    im = cv2.imread(str(tmp_path / "map.png"))
    assert im is not None and im.shape[0] > 300
    fs = first_screen(tmp_path / "map.rrd")
    views = {v["origin"]: n for n, v in fs.views.items()}
    assert views["/plot"] == "map (PNG)" and views["/legend"] == "legend"
    rec = read_recording(tmp_path / "map.rrd")
    n_points = len(rec["/accuracy/open_loop"]["Points3D:positions"].latest)
    assert n_points == int(m["mask"].sum())
    three_d = [v for v in fs.views.values() if v["class"] == "3D"]
    assert len(three_d) == 2 and all(any("/accuracy/" in c for c in v["contents"])
                                     for v in three_d)
    # no 2-D entity inside a 3-D view's contents without a pinhole (the viewer's badge)
    assert [e for e in fs.unprojected_2d if not e.startswith(("/plot", "/legend"))] == []
    assert "/rig/left" in rec and "/robot_base" in rec
    assert any(lab.endswith(" mm") for lab in fs.labels_3d)  # the colour bar's ticks


def test_the_closed_loop_and_the_clipping_are_explained(amap):
    """The closed loop's line counts where it beats the open loop on this map, and the
    colour scale's clipping is stated with the values it cuts (issue 22: 'says nothing
    about why one would close it; its colour range is clipped without saying so')."""
    import re

    from rig.cli.accuracy import closed_loop_text
    from rig.viz.accuracy_map import clipping_text, colour_scale

    both = amap.marker_seen & np.isfinite(amap.sigma_closed_mm)
    better = int((amap.sigma_closed_mm[both] < amap.sigma_open_mm[both]).sum())
    assert f"here at {better} of {int(both.sum())} points" in closed_loop_text(amap)
    lo, hi = colour_scale(amap)
    v = np.concatenate([amap.sigma_open_mm[amap.mask], amap.sigma_closed_mm[amap.marker_seen]])
    v = v[np.isfinite(v)]
    text = clipping_text(amap)
    if v.min() < lo or v.max() > hi:
        got = [float(x) for x in re.findall(r"(\d+\.\d+)", text)]
        np.testing.assert_allclose(got, [lo, hi, v.min(), v.max()], atol=0.006)
    else:
        assert text is None


def _run(capsys, *argv) -> tuple[int, str]:
    code = main(["accuracy", *argv])
    return code, capsys.readouterr().err.strip()


def test_bad_inputs_are_one_line_errors(inputs, tmp_path, capsys):
    import json

    from rig.io.rigfiles import save_rig

    d, rig, reg, _ = inputs
    args = ["--out", str(tmp_path / "m.npz"), "--spacing", "0.2"]
    code, err = _run(capsys, "--rig", str(d / "rig.yaml"), "--registration",
                     str(tmp_path / "nope.json"), *args)
    assert code == 2 and "nope.json" in err and len(err.splitlines()) == 1
    code, err = _run(capsys, "--rig", str(tmp_path / "nope.yaml"), "--registration",
                     str(d / "registration.json"), *args)
    assert code == 2 and "nope.yaml" in err and len(err.splitlines()) == 1
    doc = json.loads((d / "registration.json").read_text())
    for k in ("covariance", "q_visits"):
        del doc[k]
    (tmp_path / "bare.json").write_text(json.dumps(doc))
    code, err = _run(capsys, "--rig", str(d / "rig.yaml"), "--registration",
                     str(tmp_path / "bare.json"), *args)
    assert code == 2 and "bare.json" in err and "q_visits" in err
    # a rig with a 4× longer lens could not have seen the registration's marker visits
    narrow = dataclasses.replace(rig.left, fx=4 * rig.left.fx, fy=4 * rig.left.fy)
    other = type(rig)(narrow, dataclasses.replace(rig.right, fx=4 * rig.right.fx,
                                                  fy=4 * rig.right.fy), rig.R, rig.T)
    save_rig(other, tmp_path / "other.yaml")
    code, err = _run(capsys, "--rig", str(tmp_path / "other.yaml"), "--registration",
                     str(d / "registration.json"), *args)
    assert code == 2 and "not made with this rig" in err, err
    code, err = _run(capsys, "--rig", str(d / "rig.yaml"), "--registration",
                     str(d / "registration.json"), "--x", "1", "-1", *args)
    assert code == 2 and "--x" in err
    code, err = _run(capsys, "--rig", str(d / "rig.yaml"), "--registration",
                     str(d / "registration.json"), "--out", str(tmp_path / "m.txt"))
    assert code == 2 and "--out" in err
    code, err = _run(capsys, "--rig", str(d / "rig.yaml"), "--registration",
                     str(d / "registration.json"), "--z", "3.0", *args)
    assert code == 2 and "no point of the grid" in err
    assert not (tmp_path / "m.npz").exists()


def test_the_map_counts_the_calibrations_covariance(inputs, amap):
    """The rig with a calibration covariance: the open loop's variance grows by the sheet
    centre's calibration error, which 300 rigs drawn from that covariance reproduce (within
    15 % per axis, at two points); closed loop the error the target and the marker share
    cancels, and what is left is less than open loop's."""
    from calibration.calibrate import model_parameters
    from calibration.camera import intrinsic_names
    from calibration.poses import rotation_from_rvec, rvec_from_rotation
    from rig.stereo.rig import StereoRig

    _, rig, reg, robot = inputs
    names = [f"{s}.{n}" for s in ("left", "right")
             for _, n in model_parameters("mao2004", getattr(rig, s).lens)]
    names += ["rvec.x", "rvec.y", "rvec.z", "T.x", "T.y", "T.z"]
    sd = {"fx": 0.8, "fy": 0.8, "cx": 0.6, "cy": 0.6, "k1": 2e-3, "k2": 5e-3, "p1": 2e-4,
          "p2": 2e-4, "k3": 5e-3, "x": 3e-4, "y": 3e-4, "z": 3e-4}
    sig = np.array([sd[n.split(".")[1]] for n in names])
    sig[-3:] = 2e-4  # T in m
    cov = np.diag(sig**2)
    cal = StereoRig(rig.left, rig.right, rig.R, rig.T,
                    uncertainty={"covariance_names": names, "covariance": cov.tolist()})
    cmap = accuracy_map(cal, reg.T_base_cam, reg.covariance, robot, z=(0.1, 0.4),
                        spacing=0.08, pixel_sigma=0.07, repeatability=3e-5)
    ok = amap.mask
    assert np.all(cmap.sigma_open_mm[ok] >= amap.sigma_open_mm[ok])
    both = amap.marker_seen
    grow_open = cmap.sigma_open_mm[both] ** 2 - amap.sigma_open_mm[both] ** 2
    grow_closed = cmap.sigma_closed_mm[both] ** 2 - amap.sigma_closed_mm[both] ** 2
    assert np.all(grow_open > 0) and np.all(grow_closed < grow_open)
    R, t = reg.T_base_cam[:3, :3], reg.T_base_cam[:3, 3]
    saddles = np.array([[a, b, 0.0] for b in (-1, 0, 1) for a in (-1, 0, 1)]) * 0.025
    rng = np.random.default_rng(3)
    lens_names = {s: intrinsic_names(getattr(rig, s).lens) for s in ("left", "right")}
    drawn = []
    for d in rng.normal(size=(300, len(names))) * sig:
        p = {s: np.array(getattr(rig, s).params, float) for s in ("left", "right")}
        r, T = rvec_from_rotation(rig.R), np.array(rig.T, float)
        for n, v in zip(names, d, strict=True):
            side, key = n.split(".")
            if side in p:
                p[side][lens_names[side].index(key)] += v
            elif side == "rvec":
                r["xyz".index(key)] += v
            else:
                T["xyz".index(key)] += v
        cams = [type(rig.left).from_params(p[s], getattr(rig, s).image_size,
                                           getattr(rig, s).lens) for s in ("left", "right")]
        drawn.append(StereoRig(*cams, rotation_from_rvec(r), T))
    idx = np.argwhere(amap.mask)
    for k in idx[[0, len(idx) // 2]]:
        k = tuple(k)
        c_cam = (amap.points[k] - t) @ R
        uv_l, uv_r = rig.project(saddles @ (R.T @ R_FACE_UP).T + c_cam)
        X = np.array([d.triangulate(uv_l, uv_r).X_left.mean(axis=0) for d in drawn]) @ R.T
        mc = X.var(axis=0, ddof=1) * 1e6  # mm², base axes
        grow = cmap.sigma_open_xyz_mm[k] ** 2 - amap.sigma_open_xyz_mm[k] ** 2
        np.testing.assert_allclose(np.sqrt(grow), np.sqrt(mc), rtol=0.15)
