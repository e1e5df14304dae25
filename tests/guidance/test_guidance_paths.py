"""The whole path is safe: collision model, path check before motion, straight tool lines.

Truth: the DH product of ``dh_truth`` (link frames, tool points) and closed-form
capsule distances in numpy; the simulated arm (its joints never change when a path is
refused).
"""

import time

import numpy as np
import pytest
from dh_truth import ALPHA, A, D, dh, fk_dh

from guidance import (
    BranchChange,
    DriveCommander,
    DriveState,
    Puma560,
    SafeWorkspace,
    SimulatedPuma560,
    UnsafePath,
    guide_to_target,
    plan_quintic,
)
from guidance.collision import ArmCollisionModel, check_path, path_samples
from guidance.trajectory import plan_cartesian_line, plan_move


def tool(length):
    T = np.eye(4)
    T[2, 3] = length
    return T


# A start just above a raised table (z_min = 0.3 m) and a far goal above it: the joint-space
# quintic between them dips the tool through the table (found by a random search).
Q_LOW = np.array([-1.795, 0.18, -3.701, -0.333, -0.772, 4.305])
Q_HIGH = np.array([-1.891, 1.869, -0.774, 2.937, 0.092, 1.72])
# A 35 cm probe swung by θ4 through the shoulder (link1) of its own arm.
Q_PROBE = np.array([0.626, 0.305, 0.751, -0.22, 1.721, 0.611])


def connected(robot, sim):
    c = DriveCommander(robot, sim.bus_config).connect()
    c.configure()
    c.enable()
    return c


# ------------------------------------------------------------------ numpy oracle
def link_frames(q):
    """World transforms of the URDF link frames 0..6 (link i = DH frame i-1 turned by θ_i)."""
    F, out = np.eye(4), [np.eye(4)]
    for i in range(6):
        out.append(F @ dh(q[i], 0.0, 0.0, 0.0))  # Rz(θ_i) in DH frame i-1
        F = F @ dh(q[i], D[i], A[i], ALPHA[i])
    return out


def segment_distance(p0, p1, q0, q1):
    """Closest distance of segments [p0, p1] and [q0, q1] (clamped closed form)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    c, b = d1 @ r, d1 @ d2
    den = a * e - b * b
    s = np.clip((b * f - c * e) / den, 0, 1) if den > 1e-14 else 0.0
    t = (b * s + f) / e
    if t < 0:
        t, s = 0.0, np.clip(-c / a, 0, 1)
    elif t > 1:
        t, s = 1.0, np.clip((b - c) / a, 0, 1)
    return float(np.linalg.norm(p0 + s * d1 - q0 - t * d2))


def cylinder_distance(P, radius, height):
    """Signed distance of points (N, 3) to the solid cylinder r < radius, 0 < z < height."""
    rho, z = np.hypot(P[:, 0], P[:, 1]), P[:, 2]
    dr, dz = rho - radius, np.maximum(z - height, -z)
    outside = np.hypot(np.maximum(dr, 0), np.maximum(dz, 0))
    return np.where((dr < 0) & (dz < 0), np.maximum(dr, dz), outside)


def oracle_distances(model, q, ws):
    """Body-pair distances of ``model.pairs`` by the DH frames and closed forms."""
    F = link_frames(q)
    segs = []
    for c in model.capsules:
        T = F[c.joint]
        segs.append((c.body, T[:3, :3] @ c.a + T[:3, 3], T[:3, :3] @ c.b + T[:3, 3], c.radius))
    out = {}
    for bi, pa, pb, ra in segs:
        for bj, qa, qb, rb in segs:
            if (bi, bj) in model.pairs:
                d = segment_distance(pa, pb, qa, qb) - ra - rb
                out[(bi, bj)] = min(out.get((bi, bj), np.inf), d)
        if (bi, "table") in model.pairs:
            out[(bi, "table")] = min(out.get((bi, "table"), np.inf),
                                     min(pa[2], pb[2]) - ra - ws.z_min)
        if (bi, "pedestal keep-out") in model.pairs:
            s = np.linspace(0, 1, 20001)[:, None]
            d = cylinder_distance(pa + s * (pb - pa), ws.pedestal_radius,
                                  ws.pedestal_height).min() - ra
            out[(bi, "pedestal keep-out")] = min(out.get((bi, "pedestal keep-out"), np.inf), d)
    return out


def test_capsule_distances_agree_with_numpy_closed_forms():
    ws = SafeWorkspace(z_min=0.05)
    robot = Puma560(tool=tool(0.35), safe_workspace=ws)
    model = ArmCollisionModel(robot)
    rng = np.random.default_rng(11)
    Q = np.vstack([rng.uniform(robot.q_min, robot.q_max, (40, 6)), Q_PROBE, Q_LOW, robot.qn])
    n_colliding = 0
    for q in Q:
        got, want = model.distances(q), oracle_distances(model, q, ws)
        assert set(got) == set(want) == set(model.pairs)
        for pair, d in want.items():
            if d > 0 or "keep-out" not in pair[1]:
                assert got[pair] == pytest.approx(d, abs=2e-5), (pair, q)
            else:  # penetration into the cylinder: only its sign is compared
                assert got[pair] < 1e-5, (pair, q)
        hit = model.colliding_pair(q)
        colliding = [p for p, d in want.items() if d < -1e-5]
        if all(abs(d) > 1e-5 for d in want.values()):
            assert (hit is None) == (not colliding)
            assert hit is None or hit in colliding
        n_colliding += bool(colliding)
    assert 5 < n_colliding < len(Q) - 5  # both kinds of configuration were tested


def test_adjacent_pairs_are_excluded_and_the_rest_are_checked():
    model = ArmCollisionModel(Puma560(tool=tool(0.1)))
    pairs = {frozenset(p) for p in model.pairs}
    bodies = ["pedestal", "link1", "link2", "link3", "link4", "link5", "tool"]
    for i, a in enumerate(bodies):
        for j, b in enumerate(bodies[i + 1:], i + 1):
            assert (frozenset((a, b)) in pairs) == (j > i + 1), (a, b)
    for b in bodies:
        assert (frozenset((b, "table")) in pairs) == (b != "pedestal")
        assert (frozenset((b, "pedestal keep-out")) in pairs) == (b not in ("pedestal", "link1"))
    # the named poses are collision-free
    for name in ("qz", "qr", "qs", "qn"):
        assert model.colliding_pair(getattr(model.robot, name)) is None


def test_sampling_rule_bounds_every_point_between_checked_configurations():
    robot = Puma560(tool=tool(0.1))
    model = ArmCollisionModel(robot)
    traj = plan_quintic(robot.qn, Q_HIGH, robot.velocity_limits, robot.acceleration_limits,
                        0.01)
    ts, Qs = path_samples(traj, model.reach, max_step=0.005)
    assert np.all(np.diff(ts) >= 0) and len(Qs) > len(traj.q)
    # every streamed sample is among the checked configurations
    assert all(np.any(np.all(Qs == q, axis=1)) for q in traj.q)

    def points(q):  # capsule end points and the tool point, DH truth
        F = link_frames(q)
        P = [F[c.joint][:3, :3] @ c.a + F[c.joint][:3, 3] for c in model.capsules]
        P += [F[c.joint][:3, :3] @ c.b + F[c.joint][:3, 3] for c in model.capsules]
        return np.array(P + [(fk_dh(q) @ tool(0.1))[:3, 3]])

    P = np.array([points(q) for q in Qs])
    assert np.linalg.norm(np.diff(P, axis=0), axis=2).max() <= 0.005


def test_path_through_the_table_is_refused_before_the_bus():
    robot = Puma560(tool=tool(0.1), safe_workspace=SafeWorkspace(z_min=0.3))
    goal = fk_dh(Q_HIGH) @ tool(0.1)
    # goal and start are allowed; only the path is not
    assert robot.safe_workspace.violation(goal[:3, 3]) == ""
    assert (fk_dh(Q_LOW) @ tool(0.1))[2, 3] > 0.3
    with SimulatedPuma560(robot, q0=Q_LOW) as sim:
        with pytest.raises(UnsafePath) as e:
            guide_to_target(goal[:3, 3], robot=robot, simulator=sim)
        time.sleep(0.05)
        assert sim.cycles == 0 and np.array_equal(sim.q, Q_LOW)
    err = e.value
    assert "table" in err.bodies and 0 < err.time
    assert "nothing was sent" in str(err) and f"t = {err.time:.3f} s" in str(err)
    # the reported configuration really is below the table (DH truth): the tool's capsule
    # (radius 15 mm, ending 15 mm short of the tool point) or the wrist reaches under z_min
    F = link_frames(err.q)
    lowest = min((F[5] @ [0, 0, 0, 1])[2] - 0.045 - 0.03, (fk_dh(err.q) @ tool(0.1))[2, 3])
    assert lowest < 0.3


def test_path_is_checked_from_the_drives_joints_before_they_are_enabled():
    # with a bus (real drives) the start is read from the drives: the path is checked then,
    # before any drive is enabled
    robot = Puma560(tool=tool(0.1), safe_workspace=SafeWorkspace(z_min=0.3))
    goal = (fk_dh(Q_HIGH) @ tool(0.1))[:3, 3]
    with SimulatedPuma560(robot, q0=Q_LOW) as sim:
        with pytest.raises(UnsafePath, match="table") as e:
            guide_to_target(goal, robot=robot, bus_config=sim.bus_config)
        time.sleep(0.05)
        np.testing.assert_array_equal(sim.q, Q_LOW)
        assert all(d.state == DriveState.SWITCH_ON_DISABLED for d in sim.drives)
    rep = e.value.report
    assert rep.trajectory is None and not rep.success
    np.testing.assert_allclose(rep.q_start, Q_LOW, atol=1e-6)


def test_commander_refuses_a_colliding_move_and_sends_nothing():
    robot = Puma560(tool=tool(0.1), safe_workspace=SafeWorkspace(z_min=0.3))
    with SimulatedPuma560(robot, q0=Q_LOW) as sim:
        c = connected(robot, sim)
        try:
            n, rows = sim.cycles, len(c.record.t)
            with pytest.raises(UnsafePath, match="table"):
                c.move_to(Q_HIGH)
            time.sleep(0.05)
            assert sim.cycles == n and len(c.record.t) == rows
            np.testing.assert_allclose(sim.q, Q_LOW, atol=1e-6)
        finally:
            c.close()


def test_path_through_the_arm_itself_is_refused_before_anything_moves():
    robot = Puma560(tool=tool(0.35))
    q0, q1 = Q_PROBE.copy(), Q_PROBE.copy()
    q0[3] -= 0.5
    q1[3] += 0.5
    model = ArmCollisionModel(robot)
    assert model.colliding_pair(q0) is None and model.colliding_pair(q1) is None
    assert model.colliding_pair(Q_PROBE) == ("link1", "tool")
    with SimulatedPuma560(robot, q0=q0) as sim:
        c = connected(robot, sim)
        try:
            n = sim.cycles
            with pytest.raises(UnsafePath) as e:
                c.move_to(q1)
            time.sleep(0.05)
            assert sim.cycles == n
            np.testing.assert_allclose(sim.q, q0, atol=1e-6)
            # a hand-made trajectory is checked too before streaming
            traj = plan_quintic(q0, q1, robot.velocity_limits, robot.acceleration_limits,
                                0.01)
            with pytest.raises(UnsafePath):
                c.stream(traj)
            assert sim.cycles == n
        finally:
            c.close()
    assert e.value.bodies == ("link1", "tool")
    # the probe tip at the reported time is within its capsule radius of link1 (DH truth)
    F = link_frames(e.value.q)
    tip = (fk_dh(e.value.q) @ tool(0.35))[:3, 3]
    flange = fk_dh(e.value.q)[:3, 3]
    d_turret = segment_distance(flange + 0.2 * (tip - flange) / 0.35, tip - 0.015 *
                                (tip - flange) / 0.35, F[1][:3, 3] + [0, 0, D[0] - 0.1],
                                F[1][:3, 3] + [0, 0, D[0]])
    d_hub = segment_distance(flange + 0.2 * (tip - flange) / 0.35, tip - 0.015 *
                             (tip - flange) / 0.35, (F[1] @ [0, 0.05, D[0], 1])[:3],
                             (F[1] @ [0, -0.05, D[0], 1])[:3])
    assert min(d_turret, d_hub) < 0.09 + 0.015 + 0.01


def deviation_from_segment(P, a, b):
    u = (b - a) / np.linalg.norm(b - a)
    s = np.clip((P - a) @ u, 0, np.linalg.norm(b - a))
    return np.linalg.norm(P - a - s[:, None] * u, axis=1)


def test_near_move_is_a_straight_tool_line_within_the_limits():
    T_tool = tool(0.1)
    robot = Puma560(tool=T_tool, safe_workspace=SafeWorkspace(z_min=0.05))
    start = (fk_dh(robot.qn) @ T_tool)[:3, 3]
    target = start + np.array([-0.2, 0.25, -0.15])
    rep = guide_to_target(target, robot=robot, q_start=robot.qn)
    assert rep.success and rep.trajectory.kind == "line"
    P_cmd = np.array([(fk_dh(q) @ T_tool)[:3, 3] for q in rep.q_commanded])
    P_rep = np.array([(fk_dh(q) @ T_tool)[:3, 3] for q in rep.q_reported])
    assert deviation_from_segment(P_cmd, start, target).max() < 1e-3
    assert deviation_from_segment(P_rep, start, target).max() < 1e-3
    assert np.linalg.norm(P_rep[-1] - target) < 1e-5
    v = np.diff(rep.q_commanded, axis=0) / 0.01
    a = np.diff(rep.q_commanded, 2, axis=0) / 0.01**2
    assert np.all(np.abs(v) <= 0.9 * robot.velocity_limits + 1e-9)
    assert np.all(np.abs(a) <= 0.9 * robot.acceleration_limits + 1e-6)
    # today's joint-space quintic between the same joints leaves the segment by far more
    quintic = plan_quintic(robot.qn, rep.q_goal, robot.velocity_limits,
                           robot.acceleration_limits, 0.01)
    P_q = np.array([(fk_dh(q) @ T_tool)[:3, 3] for q in quintic.q])
    assert deviation_from_segment(P_q, start, target).max() > 0.01


def test_line_that_needs_another_branch_is_refused_and_auto_falls_back():
    robot = Puma560(tool=tool(0.1))
    q0 = robot.qn
    # The same pose on the wrist-flipped branch (θ4 + π, −θ5, θ6 + π).
    q_flip = q0 + np.array([0.0, 0.0, 0.0, np.pi, 0.0, np.pi])
    q_flip[4] = -q0[4]
    np.testing.assert_allclose(fk_dh(q_flip), fk_dh(q0), atol=1e-12)
    with pytest.raises(BranchChange):
        plan_cartesian_line(robot, q0, q_flip, 0.01)
    traj = plan_move(robot, q0, q_flip, 0.01)
    assert traj.kind == "quintic" and "straight line refused" in traj.note
    far = plan_move(robot, q0, Q_HIGH, 0.01)
    assert far.kind == "quintic" and "line_max_distance" in far.note
    check_path(robot, traj)  # the fallback is a safe path here


def test_stream_refuses_a_trajectory_that_does_not_start_at_the_arm(robot):
    with SimulatedPuma560(robot) as sim:
        c = connected(robot, sim)
        try:
            n = sim.cycles
            q_other = robot.qn + 0.05
            traj = plan_quintic(q_other, robot.qn, robot.velocity_limits,
                                robot.acceleration_limits, 0.01)
            with pytest.raises(UnsafePath, match="starts"):
                c.stream(traj)
            assert sim.cycles == n
        finally:
            c.close()


def test_a_route_planned_before_the_arm_moved_is_planned_again_from_where_it_is():
    """``guidance.route.replanned``: the moves of a route weighed from joints the arm has
    left (seed 777's two straight tool lines, turn then move) are made again from where it
    is, each from where the one before ends, of the same kinds, checked, to the same
    goals; the goals' tool frames are the truth (the DH product of ``dh_truth``)."""
    from guidance.route import open_loop_option, replanned

    robot = Puma560(tool=tool(0.10), safe_workspace=SafeWorkspace(z_min=0.05))
    q0 = np.array([1.146508, 0.589557, -3.907458, 0.605842, 1.018742, 4.592136])
    p = np.array([0.38573453389177126, -0.2391879520681237, 0.3298873311670424])
    cmd = DriveCommander(robot, {"interface": "virtual", "channel": "unused"})  # never opened
    plans, _ = open_loop_option(robot, q0, p, 0.01, cmd.check)
    assert [m.trajectory.kind for m in plans] == ["line", "line"]
    q1 = q0 + np.array([0.01, -0.01, 0.005, 0.0, 0.01, -0.01])  # the arm moved meanwhile
    checked = []
    again = replanned(robot, plans, q1, 0.01, lambda traj: checked.append(traj))
    assert [m.trajectory.kind for m in again] == ["line", "line"]
    assert [id(t) for t in checked] == [id(m.trajectory) for m in again]
    np.testing.assert_array_equal(again[0].trajectory.q[0], q1)
    np.testing.assert_array_equal(again[0].q_start, q1)
    np.testing.assert_allclose(again[1].trajectory.q[0], again[0].trajectory.q[-1], atol=1e-12)
    for old, new in zip(plans, again, strict=True):
        np.testing.assert_array_equal(new.goal, old.goal)
        T = fk_dh(new.trajectory.q[-1]) @ tool(0.10)
        np.testing.assert_allclose(T, new.goal, atol=1e-6)
