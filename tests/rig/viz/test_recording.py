"""Tests of rig.viz.recording: write .rrd files headless, read them back, verify them."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from calibration.camera import CameraModel
from calibration.poses import transform_from_rvec
from rig.viz.readback import has_footer, read_recording
from rig.viz.recording import (
    PIXEL_OFFSET,
    Recording,
    ellipsoid_axes,
    quaternion_xyzw_from_matrix,
)
from rig.viz.viewer import rerun_executable, verify_rrd

REPO = Path(__file__).resolve().parents[3]

TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base_link">
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <link name="link1">
    <visual><origin xyz="0 0 0.25"/><geometry><box size="0.05 0.05 0.5"/></geometry></visual>
  </link>
  <link name="link2">
    <visual><origin xyz="0.15 0 0"/><geometry><sphere radius="0.03"/></geometry></visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0.2"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0.05 0.5" rpy="0.1 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
</robot>
"""


@pytest.fixture
def urdf(tmp_path) -> Path:
    p = tmp_path / "two_link.urdf"
    p.write_text(TWO_LINK_URDF)
    return p


def _robot(urdf_path: Path):
    """The robot read from the URDF (what guidance.Puma560 is for the real arm)."""
    from guidance.urdf_robot import UrdfRobot

    return UrdfRobot(urdf_path)


def _camera() -> CameraModel:
    return CameraModel(812.5, 808.25, 321.75, 243.5, dist=[-0.2, 0.05, 1e-3, -5e-4],
                       skew=0.75, image_size=(640, 480))


def _pose(rvec, t) -> np.ndarray:
    return transform_from_rvec(np.asarray(rvec, dtype=float), np.asarray(t, dtype=float))


def _mat3(values) -> np.ndarray:
    """A stored Mat3x3 (column-major, 9 values) as a 3×3 matrix."""
    return np.asarray(values, dtype=float).reshape(3, 3).T


# --------------------------------------------------------------------------------------


def test_values_round_trip(tmp_path, urdf):
    path = tmp_path / "run.rrd"
    cam = _camera()
    T_world_left = _pose([0.1, -0.2, 0.05], [0.3, -0.1, 1.2])
    T_world_right = _pose([0.12, -0.18, 0.02], [0.3, -0.22, 1.2])
    rng = np.random.default_rng(0)
    detected = rng.uniform(0, 600, (12, 2))
    reprojected = detected + rng.normal(0, 0.3, (12, 2))
    points = np.array([[0.5, -0.25, 0.125], [0.75, 0.0, 0.5]])
    A = rng.normal(size=(2, 3, 3))
    cov = A @ np.swapaxes(A, 1, 2) * 1e-6
    image = (rng.uniform(0, 255, (480, 640))).astype(np.uint8)
    names = ["joint1", "joint2"]
    qs = [np.array([0.0, 0.0]), np.array([0.4, -0.7])]

    with Recording(path, application_id="stereo-rig-test") as rec:
        rec.log_camera("left", cam, T_world_left, image=image)
        rec.log_camera("right", cam, T_world_right)
        rec.log_corners("left", 3, detected, reprojected, exaggerate=20)
        rec.log_board_pose(3, T_world_left @ _pose([0, 0.3, 0], [0, 0, 0.8]),
                           rng.uniform(0, 0.2, (6, 3)))
        rec.log_points3d("targets/points", points, colors=[255, 0, 0], radii=0.01)
        rec.log_ellipsoids("targets/uncertainty", points, cov, n_sigma=3)
        rec.log_robot_urdf(_robot(urdf))
        for k, q in enumerate(qs):
            rec.log_joint_transforms(names, q, t=0.5 * k)
        rec.log_path3d("robot/tool/commanded", rng.uniform(size=(5, 3)), t=np.arange(5) * 0.1)
        rec.log_path3d("robot/tool/reported", rng.uniform(size=(5, 3)), t=0.4)
        for f, v in enumerate([0.31, 0.27, 0.25]):
            rec.log_scalar("plots/rms/left", v, frame=f)
        rec.log_scalar("plots/joints", qs[1], t=0.5)
        rec.log_text("log/pipeline", "calibration done", "warning")
        counts, edges = rec.log_histogram("plots/residual_histogram",
                                          np.linalg.norm(detected - reprojected, axis=1), bins=8)
    assert rec.closed

    data = read_recording(path)

    # World axes at the root.
    assert "/" in data
    np.testing.assert_array_equal(data["/"]["ViewCoordinates:xyz"][-1],
                                  [rr.ViewCoordinates.RIGHT_HAND_Z_UP.as_arrow_array()
                                   .to_pylist()[0]])

    # Pinhole: K with the half-pixel shift, resolution, RDF; camera pose.
    K = cam.K.copy()
    K[:2, 2] += PIXEL_OFFSET
    left = data["rig/left"]
    np.testing.assert_allclose(_mat3(left["Pinhole:image_from_camera"][-1][0]), K, rtol=1e-6)
    np.testing.assert_allclose(left["Pinhole:resolution"][-1][0], [640, 480])
    np.testing.assert_array_equal(left["Pinhole:camera_xyz"][-1][0],
                                  rr.ViewCoordinates.RDF.as_arrow_array().to_pylist()[0])
    np.testing.assert_allclose(_mat3(left["Transform3D:mat3x3"][-1][0]), T_world_left[:3, :3],
                               atol=1e-6)
    np.testing.assert_allclose(left["Transform3D:translation"][-1][0], T_world_left[:3, 3],
                               rtol=1e-6)
    np.testing.assert_allclose(data["rig/right"]["Transform3D:translation"][-1][0],
                               T_world_right[:3, 3], rtol=1e-6)
    buf = data["rig/left/image"]["Image:buffer"][-1][0]
    np.testing.assert_array_equal(np.asarray(buf, dtype=np.uint8).reshape(480, 640), image)

    # Corners (shifted by half a pixel) and residual arrows (exaggerated).
    img = "rig/left/image"
    np.testing.assert_allclose(data[f"{img}/detected"]["Points2D:positions"][-1],
                               detected + PIXEL_OFFSET, rtol=1e-6)
    np.testing.assert_allclose(data[f"{img}/reprojected"]["Points2D:positions"][-1],
                               reprojected + PIXEL_OFFSET, rtol=1e-6)
    np.testing.assert_allclose(data[f"{img}/residuals"]["Arrows2D:vectors"][-1],
                               20 * (detected - reprojected), rtol=1e-4, atol=1e-3)
    assert data[f"{img}/detected"]["Points2D:positions"].times["frame"][-1] == 3

    # 3D point position.
    np.testing.assert_allclose(data["targets/points"]["Points3D:positions"][-1], points,
                               rtol=1e-6)

    # Ellipsoid half sizes and orientation: R diag((h/3)²) Rᵀ == cov.
    ell = data["targets/uncertainty"]
    half = np.asarray(ell["Ellipsoids3D:half_sizes"][-1], dtype=float)
    w = np.linalg.eigvalsh(cov)
    np.testing.assert_allclose(half, 3 * np.sqrt(w), rtol=1e-5)
    quats = np.asarray(ell["Ellipsoids3D:quaternions"][-1], dtype=float)
    for qx, h, C in zip(quats, half, cov, strict=True):
        R = _rotation_from_quaternion(qx)
        np.testing.assert_allclose(R @ np.diag((h / 3) ** 2) @ R.T, C, rtol=1e-4,
                                   atol=1e-5 * np.abs(C).max())
    np.testing.assert_allclose(ell["Ellipsoids3D:centers"][-1], points, rtol=1e-6)

    # Scalars on the frame timeline, in order.
    rms = data["plots/rms/left"]["Scalars:scalars"]
    assert [float(v[0]) for v in rms] == [0.31, 0.27, 0.25]
    np.testing.assert_array_equal(rms.times["frame"], [0, 1, 2])
    joints = data["plots/joints"]["Scalars:scalars"]
    np.testing.assert_allclose(joints[-1], qs[1])
    np.testing.assert_allclose(joints.times["sim_time"], [0.5])

    # Text log and histogram.
    assert data["log/pipeline"]["TextLog:text"][-1][0] == "calibration done"
    assert data["log/pipeline"]["TextLog:level"][-1][0] == "WARN"
    hist = data["plots/residual_histogram"]
    np.testing.assert_allclose(hist["BarChart:values"][-1][0], counts)
    np.testing.assert_allclose(hist["BarChart:abscissa"][-1][0],
                               0.5 * (edges[:-1] + edges[1:]))
    assert counts.sum() == 12

    # Paths: the commanded one grows over sim_time.
    strips = data["robot/tool/commanded"]["LineStrips3D:strips"]
    assert [len(s[0]) for s in strips] == [1, 2, 3, 4, 5]
    np.testing.assert_allclose(strips.times["sim_time"], np.arange(5) * 0.1, atol=1e-9)
    assert data["robot/tool/reported"]["LineStrips3D:strips"].times["sim_time"][-1] == 0.4


def _rotation_from_quaternion(q) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def test_urdf_loader_and_joint_animation(tmp_path, urdf):
    path = tmp_path / "robot.rrd"
    names = ["joint1", "joint2"]
    q = np.array([0.4, -0.7])
    T_world_base = _pose([0, 0, 0.3], [0.1, 0.2, 0.0])
    with Recording(path) as rec:
        rec.log_robot_urdf(_robot(urdf), T_world_base=T_world_base)
        rec.log_joint_transforms(names, q, t=1.25)
        Ts = rec.joint_transforms(names, q)
    data = read_recording(path)

    # The loader's geometry and static joint transforms, in frames robot/<link>.
    assert "robot/two_link/visual_geometries/link1/visual_0" in data
    geo = data["robot/two_link/visual_geometries/link1/visual_0"]
    assert geo["CoordinateFrame:frame"][-1][0] == "robot/link1"
    np.testing.assert_allclose(geo["Boxes3D:half_sizes"][-1][0], [0.025, 0.025, 0.25])
    tf_static = data["robot/tf_static"]
    assert sorted(v[0] for v in tf_static["Transform3D:child_frame"]) == ["robot/link1",
                                                                          "robot/link2"]
    # The base is attached to the world root frame.
    base = data["robot/world_from_base"]
    assert base["Transform3D:parent_frame"][-1][0] == "tf#/"
    assert base["Transform3D:child_frame"][-1][0] == "robot/base_link"
    np.testing.assert_allclose(base["Transform3D:translation"][-1][0], [0.1, 0.2, 0.0])

    # Joint transforms (pinocchio FK) equal rerun's own URDF joint model at the same q.
    tree = rr.urdf.UrdfTree.from_file_path(urdf)
    for name, value in zip(names, q, strict=True):
        ent = data[f"robot/joint_transforms/{name}"]
        joint = tree.get_joint_by_name(name)
        assert ent["Transform3D:parent_frame"][-1][0] == f"robot/{joint.parent_link}"
        assert ent["Transform3D:child_frame"][-1][0] == f"robot/{joint.child_link}"
        np.testing.assert_allclose(ent["Transform3D:translation"].times["sim_time"], [1.25])
        ref = joint.compute_transform(float(value))
        ref_t = np.asarray(ref.translation.as_arrow_array().to_pylist()[0])
        ref_q = np.asarray(ref.quaternion.as_arrow_array().to_pylist()[0])
        np.testing.assert_allclose(ent["Transform3D:translation"][-1][0], ref_t, atol=1e-6)
        np.testing.assert_allclose(_mat3(ent["Transform3D:mat3x3"][-1][0]),
                                   _rotation_from_quaternion(ref_q), atol=1e-6)
        np.testing.assert_allclose(Ts[name][:3, 3], ref_t, atol=1e-6)


def test_the_arm_is_drawn_with_the_robots_own_model(tmp_path):
    """With guidance's Puma560 model, the logged joint transforms chained from the base
    reach the flange pose of the robot's forward kinematics (the independent DH product)."""
    from guidance import Puma560
    from guidance.dh import dh_fk

    robot = Puma560()
    names = [f"joint{i}" for i in range(1, 7)]
    q = np.array([0.3, -0.6, 0.9, -0.4, 0.7, 1.1])
    path = tmp_path / "puma.rrd"
    with Recording(path) as rec:
        rec.log_robot_urdf(robot, use_loader=False)
        rec.log_joint_transforms(names, q, t=0.5)
    data = read_recording(path)
    T_base_flange = np.eye(4)
    for name in names:
        ent = data[f"robot/joint_transforms/{name}"]
        T = np.eye(4)
        T[:3, :3] = _mat3(ent["Transform3D:mat3x3"][-1][0])
        T[:3, 3] = ent["Transform3D:translation"][-1][0]
        T_base_flange = T_base_flange @ T
    np.testing.assert_allclose(T_base_flange, dh_fk(q[None])[0], atol=1e-5)
    np.testing.assert_allclose(T_base_flange, robot.fk_flange(q), atol=1e-5)


def test_the_robots_joint_tree_is_the_urdfs(urdf):
    """The tree the robot gives (read by Pinocchio) is the URDF's as rerun reads it, and its
    link placements chain along it (the drawing reads no URDF of its own)."""
    from guidance import Puma560
    from guidance.dh import dh_fk
    from guidance.robot import DEFAULT_URDF

    for path, robot in ((urdf, _robot(urdf)), (DEFAULT_URDF, Puma560())):
        tree = rr.urdf.UrdfTree.from_file_path(path)
        assert robot.urdf_path == Path(path)
        assert robot.joints == {j.name: (j.parent_link, j.child_link) for j in tree.joints()}
        assert robot.root_link == tree.root_link().name
    q = np.array([0.3, -0.6, 0.9, -0.4, 0.7, 1.1])
    P = dict(robot.link_placements(q))
    np.testing.assert_allclose(P["base_link"], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(P["flange"], dh_fk(q[None])[0], atol=1e-9)
    with pytest.raises(ValueError, match="6 joint values"):
        robot.link_placements(q[:5])


def test_urdf_fallback_draws_links(tmp_path, urdf):
    path = tmp_path / "fallback.rrd"
    with Recording(path) as rec:
        rec.log_robot_urdf(_robot(urdf), use_loader=False)
        rec.log_joint_transforms(["joint2"], [0.3], t=0.0)
    data = read_recording(path)
    link1 = data["robot/links/link1"]
    assert link1["CoordinateFrame:frame"][-1][0] == "robot/link1"
    strip = link1["LineStrips3D:strips"][-1][0]
    np.testing.assert_allclose(strip[-1], [0, 0.05, 0.5], atol=1e-6)
    assert "robot/tf_static/joint1" in data
    assert "robot/joint_transforms/joint2" in data


def test_keyboard_interrupt_closes_file(tmp_path):
    path = tmp_path / "interrupted.rrd"
    with pytest.raises(KeyboardInterrupt):
        with Recording(path) as rec:
            for i in range(50):
                rec.log_scalar("plots/x", float(i), frame=i)
                if i == 20:
                    raise KeyboardInterrupt
    assert rec.closed
    assert has_footer(path)
    values = read_recording(path)["plots/x"]["Scalars:scalars"]
    assert [float(v[0]) for v in values] == [float(i) for i in range(21)]
    if rerun_executable() is not None:
        verify_rrd(path)
    with pytest.raises(RuntimeError, match="closed"):
        rec.log_scalar("plots/x", 0.0, frame=99)


def test_sigint_in_subprocess_leaves_complete_file(tmp_path):
    """A real Ctrl-C (SIGINT) while logging: the with block still writes the footer."""
    path = tmp_path / "sigint.rrd"
    ready = tmp_path / "ready"
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(REPO)!r})
        import rerun as rr
        rr.set_strict_mode(True)
        from rig.viz.recording import Recording
        with Recording({str(path)!r}) as rec:
            i = 0
            while True:
                rec.log_scalar("plots/x", float(i), frame=i)
                if i == 10:
                    open({str(ready)!r}, "w").close()
                i += 1
                time.sleep(0.002)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 20
    while not ready.exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "the child never started logging"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=20)
    assert proc.returncode != 0 and b"KeyboardInterrupt" in err
    assert has_footer(path)
    values = read_recording(path)["plots/x"]["Scalars:scalars"]
    assert len(values) > 10
    assert [float(v[0]) for v in values] == [float(i) for i in range(len(values))]
    if rerun_executable() is not None:
        verify_rrd(path)


def test_ellipsoid_axes_and_quaternions():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 3, 3))
    cov = A @ np.swapaxes(A, 1, 2)
    half, R = ellipsoid_axes(cov, n_sigma=2)
    assert np.allclose(np.linalg.det(R), 1)
    np.testing.assert_allclose(R @ (np.eye(3) * (half[:, None, :] / 2) ** 2) @ np.swapaxes(R, 1, 2),
                               cov, atol=1e-10)
    q = quaternion_xyzw_from_matrix(R)
    for qi, Ri in zip(q, R, strict=True):
        np.testing.assert_allclose(_rotation_from_quaternion(qi), Ri, atol=1e-12)
    # 180° rotations (trace -1) are handled.
    Rz = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(np.abs(quaternion_xyzw_from_matrix(Rz)), [0, 0, 1, 0],
                               atol=1e-12)
    with pytest.raises(ValueError, match="semi-definite"):
        ellipsoid_axes(-np.eye(3)[None])


def test_input_validation(tmp_path):
    with Recording(tmp_path / "bad.rrd") as rec:
        with pytest.raises(ValueError, match="4x4"):
            rec.log_camera("left", _camera(), np.eye(3))
        with pytest.raises(ValueError, match="rotation"):
            rec.log_board_pose(0, np.diag([2.0, 1, 1, 1]), np.zeros((3, 3)))
        with pytest.raises(ValueError, match="differ"):
            rec.log_corners("left", 0, np.zeros((3, 2)), np.zeros((4, 2)))
        with pytest.raises(ValueError, match="level"):
            rec.log_text("log", "x", "loud")
        with pytest.raises(RuntimeError, match="log_robot_urdf"):
            rec.log_joint_transforms(["j"], [0.0], t=0.0)


def test_a_good_recording_is_replaced_only_by_a_complete_one(tmp_path):
    """The stream goes to a temporary file; the destination changes only at close()."""
    path = tmp_path / "run.rrd"
    with Recording(path) as rec:
        rec.log_points3d("points/old", np.zeros((1, 3)))
    before = path.read_bytes()
    rec = Recording(path)
    rec.log_points3d("points/new", np.ones((2, 3)))
    rec.flush()
    assert path.read_bytes() == before  # still the previous, complete recording
    assert has_footer(path)
    rec.close()
    data = read_recording(path)
    assert "points/new" in data and "points/old" not in data
    assert not list(tmp_path.glob(".run.rrd.*"))  # no temporary file left behind
