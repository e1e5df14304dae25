"""The closed loop's geometry (rig.mission.closed_loop) and the predicted tool-tip accuracy
(rig.mission.accuracy), against constructed truths and Monte Carlo with Pinocchio's FK."""

import numpy as np
import pytest

from calibration.poses import invert_transform, look_at, rotation_from_rvec
from rig.mission.accuracy import (
    closed_loop_tip_covariance,
    pixel_sigma_from_residuals,
    registration_point_covariance,
    repeatability_covariance,
)
from rig.mission.closed_loop import facing_tool_goal, tool_marker_pose, tool_tip_gap

T_BASE_CAM = look_at(np.array([1.62, -0.62, 1.05]), np.array([0.45, 0.0, 0.42]))


def test_gap_is_target_minus_tool_tip_and_ignores_the_translation_error():
    rng = np.random.default_rng(0)
    p_tm = np.array([0.16, 0.0, 0.02])
    for _ in range(20):
        T_base_tool = np.eye(4)
        T_base_tool[:3, :3] = rotation_from_rvec(rng.normal(size=3))
        T_base_tool[:3, 3] = rng.uniform(0.3, 0.6, 3)
        target_base = T_base_tool[:3, 3] + rng.normal(0, 0.003, 3)
        T_cam_base = invert_transform(T_BASE_CAM)
        X_marker = (T_cam_base @ T_base_tool @ np.append(p_tm, 1.0))[:3]
        X_target = (T_cam_base @ np.append(target_base, 1.0))[:3]
        # a registration off by 5 mm in translation only: the gap does not see it
        T_est = T_BASE_CAM.copy()
        T_est[:3, 3] += [0.005, -0.003, 0.002]
        g = tool_tip_gap(X_target, X_marker, T_est[:3, :3], T_base_tool[:3, :3], p_tm)
        np.testing.assert_allclose(g, target_base - T_base_tool[:3, 3], atol=1e-12)
        # off by 1 mrad in rotation: the error is the lever turned, ~1e-3 × 16 cm at most
        T_est[:3, :3] = rotation_from_rvec(np.array([0.0, 1e-3, 0.0])) @ T_BASE_CAM[:3, :3]
        g = tool_tip_gap(X_target, X_marker, T_est[:3, :3], T_base_tool[:3, :3], p_tm)
        assert np.linalg.norm(g - (target_base - T_base_tool[:3, 3])) < 1e-3 * 0.17


@pytest.mark.parametrize("tilt, azimuth, roll", [(0.0, 0.0, 0.0), (0.5, 1.0, 2.0),
                                                 (1.0, 4.0, -1.0)])
def test_facing_goal_points_the_tool_at_the_camera(tilt, azimuth, roll):
    p = np.array([0.45, 0.05, 0.4])
    T = facing_tool_goal(p, T_BASE_CAM, roll, tilt, azimuth)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    to_cam = (T_BASE_CAM[:3, 3] - p) / np.linalg.norm(T_BASE_CAM[:3, 3] - p)
    assert np.arccos(np.clip(R[:, 2] @ to_cam, -1, 1)) == pytest.approx(tilt, abs=1e-9)
    np.testing.assert_allclose(T[:3, 3], p)


def test_tool_marker_faces_the_tilted_direction():
    for tilt in (0.0, np.deg2rad(40)):
        T = tool_marker_pose([0.16, 0.0, 0.02], tilt)
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # the printed face looks along −z of the sheet frame
        np.testing.assert_allclose(-R[:, 2], [0.0, -np.sin(tilt), np.cos(tilt)], atol=1e-12)
        np.testing.assert_allclose(R[:, 0], [1.0, 0.0, 0.0])


def test_repeatability_covariance_against_monte_carlo_fk():
    from guidance import Puma560

    tool = np.eye(4)
    tool[2, 3] = 0.1
    robot = Puma560(tool=tool)
    q = np.deg2rad([20.0, 30.0, -200.0, 40.0, 80.0, 10.0])
    sigma_q = 2e-4
    cov = repeatability_covariance(robot, q, sigma_q)
    rng = np.random.default_rng(1)
    Q = q + rng.normal(0, sigma_q, (4000, 6))
    P = robot.fk_batch(Q)[:, :3, 3]  # the DH product: independent of Pinocchio's Jacobian
    emp = np.cov(P.T)
    assert np.sqrt(np.trace(cov)) == pytest.approx(np.sqrt(np.trace(emp)), rel=0.05)
    np.testing.assert_allclose(cov, emp, atol=0.1 * np.abs(emp).max())


def test_registration_and_lever_covariances_against_monte_carlo():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(9, 9))
    cov_reg = 1e-7 * (A @ A.T + np.eye(9))
    R, p_cam = T_BASE_CAM[:3, :3], np.array([0.1, -0.05, 1.4])
    d = rng.multivariate_normal(np.zeros(9), cov_reg, 20000)
    rot = np.array([rotation_from_rvec(v) for v in d[:, :3]])
    X = np.einsum("nij,j->ni", rot, R @ p_cam) + d[:, 3:6]  # X_base = exp([δθ]) R p + t + δt
    emp = np.cov(X.T)
    cov = registration_point_covariance(cov_reg, R, p_cam)
    np.testing.assert_allclose(cov, emp, atol=0.05 * np.abs(emp).max())
    # closed loop, only the rotation acting on the lever counts (no camera noise, no arm)
    lever = np.array([0.1, 0.12, -0.03])
    emp_l = np.cov((np.einsum("nij,j->ni", rot, lever) - lever).T)
    cov_l = closed_loop_tip_covariance(R, np.zeros((3, 3)), np.zeros((3, 3)), cov_reg, lever,
                                       np.zeros((3, 3)))
    np.testing.assert_allclose(cov_l, emp_l, atol=0.05 * np.abs(emp_l).max())


def test_pixel_sigma_from_triangulation_residuals():
    from rig.stereo.targets import triangulate_targets
    from rig.synth.render import default_rig

    rig = default_rig()
    rng = np.random.default_rng(4)
    sigma = 0.2
    fl, fr = {}, {}
    for k in range(60):
        X = rng.uniform([-0.3, -0.2, 1.0], [0.3, 0.2, 1.6], (9, 3))
        fl[k] = rig.left.project(X) + rng.normal(0, sigma, (9, 2))
        fr[k] = rig.right.project(X @ rig.R.T + rig.T) + rng.normal(0, sigma, (9, 2))
    found = triangulate_targets(rig, fl, fr)
    est = pixel_sigma_from_residuals([t.reprojection_error for t in found.values()],
                                     [len(t.saddles) for t in found.values()])
    assert est == pytest.approx(sigma, rel=0.1)


# ---------------------------------------------------------------------------------------
# The loop's own logic (rig.mission.loop.close_the_loop) on a stand-in arm whose tip goes exactly
# where it is sent, and a rig whose looks are the true gap plus a scripted error: a wrong
# motion is the worst bug a guidance loop can have.
# ---------------------------------------------------------------------------------------

class _Tip:
    """Joints (6,) whose first three are the tool tip (base frame, m)."""

    @staticmethod
    def fk(q):
        T = np.eye(4)
        T[:3, 3] = q[:3]
        return T


class _Arm:
    """The arm as the loop moves it (``move``, ``cmd.stop``, ``cmd.q_reported``,
    ``cmd.robot``): the tip goes exactly where it is sent and stays there (``q_true``)."""

    def __init__(self, q):
        self.q_true = np.asarray(q, float).copy()
        self.cmd = _Cmd(self)

    def move(self, goal, tolerance, what="goal"):  # the commander's move-and-confirm
        self.q_true = np.r_[goal[:3, 3], 0.0, 0.0, 0.0]


class _Cmd:
    robot = _Tip()

    def __init__(self, arm):
        self.arm = arm

    @property
    def q_reported(self):
        return self.arm.q_true.copy()

    def stop(self):
        pass


def _run_loop(monkeypatch, errors_mm, start_mm, sigma_open=0.5, sigma_closed=0.1):
    """Close the loop from a tip ``start_mm`` (3,) off a target at the origin, each look
    off the true gap by the next of ``errors_mm`` (3,); returns the loop's outcome and the
    true tip."""
    from types import SimpleNamespace

    import rig.mission.loop as loop_module

    looks = iter(np.asarray(errors_mm, float) / 1000)
    arm = _Arm(np.r_[np.asarray(start_mm, float) / 1000, 0, 0, 0])

    def camera(k):  # a stand-in pair: the true tip, which the stand-in look measures
        return arm.q_true[:3].copy(), 0.0

    def observe(loop, k, tool_robot, q_reported, images):
        return {"gap_base": -images + next(looks)}

    monkeypatch.setattr(loop_module, "observe_gap", observe)
    monkeypatch.setattr(loop_module, "predicted_tip_sigma", lambda *a: {
        "open_loop": {"norm": sigma_open}, "closed_loop": {"norm": sigma_closed}})
    loop = SimpleNamespace(tolerance=1e-4, max_corrections=3, max_step=0.01)
    steps, status, n, _ = loop_module.close_the_loop(loop, arm, camera, 10, np.eye(4), 1e-4,
                                                     0.0)
    return arm.q_true[:3] * 1000, status, n


def test_loop_converges_to_within_its_looks_error(monkeypatch):
    err = [[0.05, -0.02, 0.03]] * 4  # a constant bias of the looks: it stays, nothing more
    tip, status, n = _run_loop(monkeypatch, err, [0.6, -0.4, 0.3])
    assert status == "closed" and n == 1
    np.testing.assert_allclose(tip, err[0], atol=1e-9)


def test_loop_stops_when_the_gap_stops_shrinking(monkeypatch):
    # the second look is off by 0.4 mm the other way: the gap it measures is no smaller
    # than the first, so the looks disagree by more than the gap and the loop stops
    tip, status, n = _run_loop(monkeypatch, [[0.0, 0.0, 0.1], [0.0, 0.0, -0.4],
                                             [0.0, 0.0, 0.1]], [0.0, 0.0, 0.3])
    assert n == 1 and "did not shrink" in status
    np.testing.assert_allclose(tip, [0.0, 0.0, 0.1], atol=1e-9)  # not moved by the 2nd


def test_loop_refuses_a_gap_the_open_loop_move_cannot_have_left(monkeypatch):
    # 1σ 0.5 mm open loop: a 4 mm gap (a mis-sighting) is not moved by
    tip, status, n = _run_loop(monkeypatch, [[0.0, 4.0, 0.0]], [0.2, 0.0, 0.0])
    assert n == 0 and "exceeds 5σ" in status
    np.testing.assert_allclose(tip, [0.2, 0.0, 0.0], atol=1e-12)
