"""IK: FK round trips, nearest-solution choice, singularities, bad goals."""

import numpy as np
import pytest
from dh_truth import HI, LO, fk_dh
from scipy.optimize import brentq

from guidance import ForbiddenGoal, InvalidGoal, Puma560, SafeWorkspace, Unreachable

A2, A3, D1, D3, D4 = 0.4318, 0.0203, 0.67183, 0.15005, 0.4318


@pytest.fixture(scope="module")
def robot():
    return Puma560(safe_workspace=None)


def pose_errors(T, G):
    pe = np.linalg.norm(T[:3, 3] - G[:3, 3])
    c = np.clip((np.trace(G[:3, :3].T @ T[:3, :3]) - 1) / 2, -1, 1)
    return pe, np.arccos(c) if c < 1 - 1e-8 else np.linalg.norm(G[:3, :3] - T[:3, :3])


def test_full_pose_round_trip_returns_the_generating_joints(robot):
    rng = np.random.default_rng(10)
    for q in rng.uniform(LO, HI, (200, 6)):
        G = fk_dh(q)
        s = robot.ik(G, q_current=q)
        pe, re = pose_errors(fk_dh(s.q), G)
        assert pe < 1e-10 and re < 1e-9
        assert s.position_error < 1e-10 and s.rotation_error < 1e-10
        assert np.all(s.q >= LO - 1e-12) and np.all(s.q <= HI + 1e-12)
        assert np.abs(s.q - q).max() < 1e-8


def test_nearest_solution_is_chosen(robot):
    rng = np.random.default_rng(11)
    for q_true in rng.uniform(LO, HI, (100, 6)):
        q_cur = np.clip(q_true + rng.normal(0, 0.8, 6), LO, HI)
        s = robot.ik(fk_dh(q_true), q_current=q_cur)
        pe, re = pose_errors(fk_dh(s.q), fk_dh(q_true))
        assert pe < 1e-10 and re < 1e-9
        # q_true is one valid solution: the chosen one cannot be farther from q_cur.
        assert np.linalg.norm(s.q - q_cur) <= np.linalg.norm(q_true - q_cur) + 1e-9
        assert np.all(s.q >= LO - 1e-12) and np.all(s.q <= HI + 1e-12)


def test_wrist_flip_is_found_when_it_is_nearer(robot):
    q = np.array([0.3, 0.6, -0.9, -0.4, 0.8, 0.2])
    # Wrist flip: Rz(q4 + pi) Ry(q5) Rz(q6 + pi) = Rz(q4) Ry(-q5) Rz(q6), same pose.
    q_flip = q + np.array([0, 0, 0, np.pi, 0, np.pi])
    q_flip[4] = -q[4]
    assert np.abs(fk_dh(q_flip) - fk_dh(q)).max() < 1e-12
    assert np.all(q_flip >= LO) and np.all(q_flip <= HI)
    s = robot.ik(fk_dh(q), q_current=q_flip + 0.01)
    np.testing.assert_allclose(s.q, q_flip, atol=1e-9)
    assert s.n_solutions >= 2
    s2 = robot.ik(fk_dh(q), q_current=q)
    np.testing.assert_allclose(s2.q, q, atol=1e-9)
    # Third field of "shoulder-elbow-wrist" ("noflip" also ends with "flip").
    assert s.branch.split("-")[2] == "flip" and s2.branch.split("-")[2] == "noflip"
    assert s.branch.split("-")[:2] == s2.branch.split("-")[:2]


def test_wrist_singularity_keeps_current_theta4(robot):
    q = np.array([0.4, 0.7, -1.2, 0.9, 0.0, -0.5])  # θ5 = 0: only θ4 + θ6 matters
    q_cur = np.array([0.35, 0.65, -1.1, 0.3, 0.1, 0.0])
    s = robot.ik(fk_dh(q), q_current=q_cur)
    pe, re = pose_errors(fk_dh(s.q), fk_dh(q))
    assert pe < 1e-10 and re < 1e-9
    assert abs(s.q[3] - q_cur[3]) < 1e-9
    assert abs((s.q[3] + s.q[5]) - (q[3] + q[5])) < 1e-9


def test_shoulder_singularity_wrist_on_the_d3_cylinder(robot):
    q3 = -1.0
    phi = np.arctan2(D4, A3)
    L3 = np.hypot(A3, D4)
    # x(q2) = a2 cos q2 + L3 cos(q2 + q3 + phi) = 0: wrist centre at r_xy = d3.
    q2 = brentq(lambda t: A2 * np.cos(t) + L3 * np.cos(t + q3 + phi), 0.0, np.pi)
    q = np.array([0.2, q2, q3, 0.5, 0.6, 0.1])
    G = fk_dh(q)
    assert abs(np.hypot(*G[:2, 3]) - D3) < 1e-12  # independent check of the construction
    s = robot.ik(G, q_current=q)
    pe, re = pose_errors(fk_dh(s.q), G)
    assert pe < 1e-10 and re < 1e-9


def test_unreachable_reports_distance_to_workspace(robot):
    G = np.eye(4)
    G[:3, 3] = (2.0, 0.3, 1.0)
    r_out = np.hypot(D3, A2 + np.hypot(A3, D4))
    expected = np.linalg.norm(G[:3, 3] - (0, 0, D1)) - r_out
    with pytest.raises(Unreachable) as e:
        robot.ik(G)
    assert abs(e.value.distance - expected) < 1e-9
    with pytest.raises(Unreachable) as e:
        robot.ik(np.array([2.0, 0.3, 1.0]))
    assert abs(e.value.distance - expected) < 1e-9
    # Directly above the shoulder, inside the r_xy < d3 cylinder: at least (d3 - r_xy) away.
    with pytest.raises(Unreachable) as e:
        robot.ik(np.array([0.0, 0.0, 1.2]))
    assert e.value.distance >= D3 - 1e-9


def test_forbidden_goals_raise_before_solving():
    robot = Puma560(safe_workspace=SafeWorkspace(z_min=0.05, pedestal_radius=0.25,
                                                 pedestal_height=0.6))
    with pytest.raises(ForbiddenGoal, match="below the table"):
        robot.ik(np.array([0.6, 0.0, 0.01]))
    with pytest.raises(ForbiddenGoal, match="pedestal"):
        robot.ik(np.array([0.1, -0.15, 0.4]))
    G = np.eye(4)
    G[:3, 3] = (0.5, 0.2, -0.1)
    with pytest.raises(ForbiddenGoal):
        robot.ik(G)


@pytest.mark.parametrize("goal", [np.array([np.nan, 0.0, 1.0]), np.full((4, 4), np.nan),
                                  np.zeros(4), np.eye(3)])
def test_invalid_goals(robot, goal):
    with pytest.raises(InvalidGoal):
        robot.ik(goal)


def test_position_goal_without_tool_keeps_the_wrist(robot):
    rng = np.random.default_rng(12)
    for q in rng.uniform(LO, HI, (30, 6)):
        p = fk_dh(q)[:3, 3]
        q_cur = np.clip(q + rng.normal(0, 0.3, 6), LO, HI)
        s = robot.ik(p, q_current=q_cur)
        assert np.linalg.norm(fk_dh(s.q)[:3, 3] - p) < 1e-10
        assert np.isnan(s.rotation_error) and s.kind == "position"
        np.testing.assert_array_equal(s.q[3:], q_cur[3:])


def test_position_and_approach_goals_with_a_tool():
    T_tool = np.eye(4)
    T_tool[:3, 3] = (0.0, 0.03, 0.12)
    robot = Puma560(tool=T_tool, safe_workspace=None)
    rng = np.random.default_rng(13)
    for q in rng.uniform(LO, HI, (15, 6)):
        T = fk_dh(q) @ T_tool
        q_cur = np.clip(q + rng.normal(0, 0.3, 6), LO, HI)
        s = robot.ik(T[:3, 3], q_current=q_cur)
        assert np.linalg.norm((fk_dh(s.q) @ T_tool)[:3, 3] - T[:3, 3]) < 1e-10
        a = T[:3, 2]
        s = robot.ik(T[:3, 3], q_current=q_cur, approach=a)
        Ts = fk_dh(s.q) @ T_tool
        assert np.linalg.norm(Ts[:3, 3] - T[:3, 3]) < 1e-10
        assert np.linalg.norm(Ts[:3, 2] - a) < 1e-9
        assert np.all(s.q >= LO - 1e-12) and np.all(s.q <= HI + 1e-12)


def test_batch_matches_single_and_fk(robot):
    rng = np.random.default_rng(14)
    Q = rng.uniform(LO, HI, (300, 6))
    G = np.array([fk_dh(q) for q in Q])
    b = robot.ik_batch(G, Q)
    assert b.success.all()
    for i in range(0, 300, 7):
        pe, re = pose_errors(fk_dh(b.q[i]), G[i])
        assert pe < 1e-10 and re < 1e-9
    np.testing.assert_allclose(b.q, Q, atol=1e-8)
    assert np.all(b.q >= LO - 1e-12) and np.all(b.q <= HI + 1e-12)
    # Unreachable and NaN goals are flagged, not raised, in a batch.
    G2 = G[:3].copy()
    G2[0, :3, 3] = (3.0, 0.0, 0.0)
    G2[1, 0, 0] = np.nan
    b2 = robot.ik_batch(G2)
    np.testing.assert_array_equal(b2.success, [False, False, True])
    assert b2.distance[0] > 1.0 and np.isnan(b2.q[0]).all()


def test_batch_of_points(robot):
    rng = np.random.default_rng(15)
    Q = rng.uniform(LO, HI, (20, 6))
    P = np.array([fk_dh(q)[:3, 3] for q in Q])
    P[3] = (3.0, 0.0, 0.5)
    b = robot.ik_batch(P, Q)
    assert b.success.sum() == 19 and not b.success[3] and b.distance[3] > 1.0
    for i in np.flatnonzero(b.success):
        assert np.linalg.norm(fk_dh(b.q[i])[:3, 3] - P[i]) < 1e-10


@pytest.mark.parametrize("eps", [0.0, 1e-12, 1e-9, 1e-6])
def test_near_singular_wrist_and_stretched_elbow(robot, eps):
    rng = np.random.default_rng(16)
    phi = np.arctan2(D4, A3)
    for k in range(20):
        q = rng.uniform(LO, HI)
        q[4] = eps * (1 if k % 3 else -1)  # θ5 ≈ 0
        if k % 2:
            q[2] = -phi + eps  # elbow stretched: wrist centre on the outer sphere
        G = fk_dh(q)
        s = robot.ik(G, q_current=q)
        pe, re = pose_errors(fk_dh(s.q), G)
        assert pe < 1e-9 and re < 1e-9
        assert np.all(s.q >= LO - 1e-12) and np.all(s.q <= HI + 1e-12)


def test_the_branch_is_one_name_of_the_joints_for_every_kind_of_goal(robot):
    """``IKSolution.branch`` is a str for pose, point and approach goals alike, the name of
    the signs of its own joints; a batch gives the signs of each row."""
    from guidance.closed_form_ik import branch_name, branch_signs

    q = np.array([0.4, -0.5, 0.6, 0.3, 0.8, -0.2])
    T = fk_dh(q)
    down = np.array([0.0, 0.0, -1.0])
    sols = [robot.ik(T, q_current=q), robot.ik(T[:3, 3], q_current=q),
            robot.ik(np.array([0.5, 0.1, 0.3]), q_current=robot.qn, approach=down)]
    assert [s.kind for s in sols] == ["pose", "position", "approach"]
    for s in sols:
        assert isinstance(s.branch, str) and s.branch == branch_name(branch_signs(s.q))
    b = robot.ik_batch(T[None])
    np.testing.assert_array_equal(b.branch_signs[0], branch_signs(sols[0].q))
    assert branch_name(b.branch_signs[0]) == sols[0].branch
