"""CANopen: simulated CiA 402 drives, the commander, guide_to_target, faults and bad frames.

Every move runs on an in-process virtual bus with the SYNC-stepped simulator, so a full
move takes a small fraction of a second of wall time (measured in tests/bench, not asserted here).
"""

import re
import time

import can
import numpy as np
import pytest
from dh_truth import HI, LO, Q_GOAL, fk_dh, target_of

from guidance import (
    EMCY,
    DriveCommander,
    DriveFault,
    DriveState,
    EmergencyStop,
    FeedbackTimeout,
    ForbiddenGoal,
    HeartbeatLost,
    InvalidGoal,
    SimulatedPuma560,
    Unreachable,
    guide_to_target,
    plan_quintic,
    read_log,
    replay_log,
)
from guidance.sim import SimulatedDrive


def assert_stopped(sim, robot):
    """At rest, no drive enabled, no joint ever beyond its limit."""
    assert all(d.velocity == 0.0 for d in sim.drives)
    assert all(d.state != DriveState.OPERATION_ENABLED for d in sim.drives)
    assert sim.max_limit_excursion() == 0.0
    _, q, _, _ = sim.history.arrays()
    assert np.all(q >= LO - 1e-12) and np.all(q <= HI + 1e-12)


def test_plan_quintic_respects_limits(robot):
    q0, q1 = robot.qn, Q_GOAL
    tr = plan_quintic(q0, q1, robot.velocity_limits, robot.acceleration_limits, 0.01)
    np.testing.assert_array_equal(tr.q[0], q0)
    np.testing.assert_array_equal(tr.q[-1], q1)
    v = np.diff(tr.q, axis=0) / 0.01
    a = np.diff(tr.q, 2, axis=0) / 0.01**2
    assert np.all(np.abs(v) <= 0.9 * robot.velocity_limits + 1e-9)
    assert np.all(np.abs(a) <= 0.9 * robot.acceleration_limits + 1e-6)
    # The limiting joint uses most of its allowance (the duration is not padded).
    assert np.max(np.abs(tr.qd) / robot.velocity_limits) > 0.85 or np.max(
        np.abs(tr.qdd) / robot.acceleration_limits) > 0.85


def test_guide_to_target_full_move_logged(robot, tmp_path):
    log = tmp_path / "move.asc"
    target = target_of(Q_GOAL)
    rep = guide_to_target(target, robot=robot, log_path=log, q_start=robot.qn)
    assert rep.success
    # Arrival confirmed by FK (independent DH) of the reported joints.
    assert np.linalg.norm(fk_dh(rep.q_reported[-1])[:3, 3] - target) < 1e-5
    assert rep.position_error < 1e-5
    K = len(rep.t)
    assert rep.q_commanded.shape == rep.q_reported.shape == rep.drive_state.shape == (K, 6)
    assert K > rep.trajectory.duration / 0.01  # streamed every sample
    v = np.diff(rep.q_commanded, axis=0) / 0.01
    assert np.all(np.abs(v) <= robot.velocity_limits * 1.0001)
    # enabled until the goal was confirmed, then parked: at rest, switch on disabled
    end = int(np.searchsorted(rep.t, rep.move.t_end))
    assert np.all(rep.drive_state[end] == DriveState.OPERATION_ENABLED)
    assert np.all(rep.drive_state[-1] == DriveState.SWITCH_ON_DISABLED)
    assert end + 1 < K and np.all(rep.qd_reported[end + 1:] == 0)
    np.testing.assert_allclose(rep.q_reported[-1], rep.q_reported[end], atol=1e-5)
    assert rep.malformed_frames == 0 and rep.unknown_frames == 0
    # The log decodes to the same setpoints and feedback (to one encoder count).
    dec = read_log(log)
    assert dec["q_commanded"].shape == (K, 6)
    np.testing.assert_allclose(dec["q_commanded"], rep.q_commanded, atol=1e-6)
    np.testing.assert_allclose(dec["q_reported"], rep.q_reported, atol=1e-6)
    # Replaying the commander's frames into a fresh simulator reproduces the move.
    with SimulatedPuma560(robot, q0=robot.qn) as sim:
        with can.Bus(**sim.bus_config) as bus:
            n = replay_log(log, bus)
        deadline = time.monotonic() + 5
        while sim.cycles < K and time.monotonic() < deadline:
            time.sleep(0.01)
        assert n > K and sim.cycles == K
        np.testing.assert_allclose(sim.q, rep.q_reported[-1], atol=1e-6)


def test_blf_log(robot, tmp_path):
    log = tmp_path / "move.blf"
    rep = guide_to_target(target_of(Q_GOAL), robot=robot, log_path=log)
    dec = read_log(log)
    np.testing.assert_allclose(dec["q_reported"][-1], rep.q_reported[-1], atol=1e-6)


@pytest.mark.parametrize("target, error", [
    ((2.5, 0.0, 1.0), Unreachable),
    ((0.6, 0.0, -0.05), ForbiddenGoal),
    ((0.05, -0.1, 0.3), ForbiddenGoal),
    ((np.nan, 0.0, 1.0), InvalidGoal),
])
def test_bad_goal_moves_nothing(robot, target, error):
    with SimulatedPuma560(robot) as sim:
        q0 = sim.q.copy()
        with pytest.raises(error):
            guide_to_target(target, robot=robot, simulator=sim)
        time.sleep(0.05)
        assert sim.cycles == 0 and np.array_equal(sim.q, q0)
        assert sim.unknown_frames == 0 and sim.malformed_frames == 0
        assert all(d.state == DriveState.SWITCH_ON_DISABLED for d in sim.drives)


def connected(robot, sim, **kw):
    c = DriveCommander(robot, sim.bus_config, **kw).connect()
    c.configure()
    c.enable()
    return c


def test_setpoint_beyond_limit_faults_and_joint_never_passes(robot):
    q0 = robot.qn.copy()
    q0[1] = robot.q_max[1] - 0.002
    with SimulatedPuma560(robot, q0=q0) as sim:
        c = connected(robot, sim)
        try:
            q = c.q_reported.copy()
            q[1] = robot.q_max[1] + 0.002
            with pytest.raises(DriveFault) as e:
                c.cycle(q)
            assert e.value.code == EMCY.POSITION_LIMIT and e.value.node_id == 2
            c.stop()
            # move_to refuses a goal beyond the limits before sending anything (the
            # velocity-jump fault is test_velocity_jump_faults_without_moving).
            n = sim.cycles
            with pytest.raises(ValueError, match="outside the joint limits"):
                c.move_to(q)
            time.sleep(0.05)
            assert sim.cycles == n
        finally:
            c.close()
        assert sim.drives[1].position <= robot.q_max[1]
        assert abs(sim.drives[1].position - q0[1]) < 1e-6
        assert_stopped(sim, robot)


def test_velocity_jump_faults_without_moving(robot):
    with SimulatedPuma560(robot) as sim:
        c = connected(robot, sim)
        try:
            q = c.q_reported + np.array([0, 0, 0.3, 0, 0, 0])  # 30 rad/s for one cycle
            with pytest.raises(DriveFault) as e:
                c.cycle(q)
            assert e.value.code == EMCY.VELOCITY_LIMIT and e.value.node_id == 3
            c.stop()
        finally:
            c.close()
        np.testing.assert_allclose(sim.q, robot.qn, atol=1e-6)
        assert_stopped(sim, robot)


def test_malformed_and_unknown_frames_are_counted_and_ignored(robot):
    target = target_of(Q_GOAL)
    clean = guide_to_target(target, robot=robot)
    with SimulatedPuma560(robot) as sim, can.Bus(**sim.bus_config) as spy:
        def inject(cmd, k):
            if k % 10 == 5:
                spy.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
                # RPDO to node 2 of the wrong length: would be a wild target if decoded.
                spy.send(can.Message(arbitration_id=0x202, data=b"\x0f\x00\xff\x7f",
                                     is_extended_id=False))
                spy.send(can.Message(arbitration_id=0x080, data=b"\x01\x02", is_extended_id=False))
                spy.send(can.Message(arbitration_id=0x602, data=b"\x40", is_extended_id=False))
                spy.send(can.Message(arbitration_id=0x000, data=b"\x80", is_extended_id=False))
                # A short TPDO1 "from" node 4, towards the commander.
                spy.send(can.Message(arbitration_id=0x184, data=b"\x27\x00\x00",
                                     is_extended_id=False))
        rep = guide_to_target(target, robot=robot, simulator=sim, on_cycle=inject)
        time.sleep(0.05)
        n = len(rep.t) // 10
        assert rep.success and n >= 5
        assert sim.unknown_frames >= n
        assert sim.malformed_frames >= n  # malformed SYNCs
        assert sum(d.malformed_frames for d in sim.drives) >= 3 * n  # RPDO, SDO, NMT
        assert rep.malformed_frames >= n and rep.unknown_frames >= n
        # Nothing acted on: the move is the same as without the junk.
        assert len(rep.t) == len(clean.t)
        np.testing.assert_array_equal(rep.q_reported, clean.q_reported)
        np.testing.assert_array_equal(sim.drives[1].node.nmt.state, "OPERATIONAL")


def run_with_hook(robot, hook, **kw):
    with SimulatedPuma560(robot, sync_timeout=kw.pop("sync_timeout", 1.0)) as sim:
        with pytest.raises(Exception) as e:
            guide_to_target(target_of(Q_GOAL), robot=robot, simulator=sim,
                            on_cycle=lambda c, k: hook(sim, c, k), **kw)
        return sim, e.value


def test_drive_fault_mid_trajectory_stops_the_arm(robot):
    sim, err = run_with_hook(robot, lambda sim, c, k: k == 40 and sim.inject_fault(2))
    assert isinstance(err, DriveFault) and err.node_id == 3 and err.code == EMCY.INJECTED
    assert_stopped(sim, robot)
    rep = err.report
    assert not rep.success and len(rep.t) > 40
    assert np.any(rep.drive_state == DriveState.FAULT_REACTION_ACTIVE) or np.any(
        rep.drive_state == DriveState.FAULT)
    # The other drives were quick-stopped, then parked at rest (switch on disabled, the
    # brakes holding); the faulted one ended in FAULT.
    assert sim.drives[2].state == DriveState.FAULT
    for i in (0, 1, 3, 4, 5):
        assert sim.drives[i].state == DriveState.SWITCH_ON_DISABLED
        qs = np.flatnonzero(rep.drive_state[:, i] == DriveState.QUICK_STOP_ACTIVE)
        off = np.flatnonzero(rep.drive_state[:, i] == DriveState.SWITCH_ON_DISABLED)
        assert qs.size and off.size and off[-1] > qs[-1]  # disabled after the quick stop
        assert rep.qd_reported[qs[-1], i] == 0  # ... once at rest


def test_estop_mid_trajectory(robot):
    sim, err = run_with_hook(robot, lambda sim, c, k: k == 35 and sim.estop())
    assert isinstance(err, EmergencyStop) and err.code == EMCY.EMERGENCY_STOP
    assert_stopped(sim, robot)
    assert all(d.state == DriveState.FAULT for d in sim.drives)
    # The arm was moving when the e-stop opened and stopped short of the goal.
    assert np.abs(sim.q - Q_GOAL).max() > 0.05


def test_silent_drives_mid_trajectory_time_out(robot):
    def mute(sim, c, k):
        if k == 30:
            for d in sim.drives:
                d.mute = True

    t0 = time.perf_counter()
    sim, err = run_with_hook(robot, mute, feedback_timeout=0.3, sync_timeout=0.2)
    assert isinstance(err, FeedbackTimeout) and "no feedback" in str(err)
    assert time.perf_counter() - t0 < 10.0  # timed out, did not wait for the whole move
    time.sleep(0.5)  # SYNC stopped: the simulated drives' watchdog stops the arm
    assert_stopped(sim, robot)


def test_silent_bus_raises_clear_error(robot):
    cfg = {"interface": "virtual", "channel": "nobody-here"}
    with pytest.raises(FeedbackTimeout, match="does not answer"):
        guide_to_target(target_of(Q_GOAL), robot=robot, bus_config=cfg)


def test_lost_heartbeat_stops_the_arm(robot):
    def kill(sim, c, k):
        if k == 30:
            sim.drives[4].mute_heartbeat = True

    sim, err = run_with_hook(robot, kill)
    assert isinstance(err, HeartbeatLost) and "node 5" in str(err)
    assert_stopped(sim, robot)
    # Detected just after the consumer time (3.5 heartbeat periods of 0.1 s) of bus time.
    age = float(re.search(r"none for ([0-9.]+) s", str(err)).group(1))
    assert 0.35 <= age <= 0.36 + 1e-9


def test_sync_stop_watchdog_quick_stops(robot):
    with SimulatedPuma560(robot, sync_timeout=0.15) as sim:
        c = connected(robot, sim)
        try:
            q = c.q_reported
            for k in range(1, 21):  # accelerate joint 1 at 2 rad/s², then stop SYNC
                c.cycle(q + np.array([1.0 * (0.01 * k) ** 2, 0, 0, 0, 0, 0]))
            assert sim.drives[0].velocity > 0
            time.sleep(0.5)
            assert all(d.state == DriveState.FAULT for d in sim.drives)
            assert any(code == EMCY.SYNC_LOST for _, _, code in c.emcy_log)
        finally:
            c.close()
        assert_stopped(sim, robot)


def test_setpoint_watchdog(robot):
    with SimulatedPuma560(robot) as sim:
        c = connected(robot, sim)
        try:
            for _ in range(3):  # SYNC without setpoints
                c.network.send_message(0x080, b"")
            time.sleep(0.1)
        finally:
            c.close()
        assert all(d.error_code == EMCY.RPDO_TIMEOUT for d in sim.drives)
        assert_stopped(sim, robot)


def test_cia402_state_machine():
    d = SimulatedDrive(1, 0.0, -1.0, 1.0, 2.0, 4.0)
    seq = [(0x06, DriveState.READY_TO_SWITCH_ON), (0x07, DriveState.SWITCHED_ON),
           (0x0F, DriveState.OPERATION_ENABLED), (0x07, DriveState.SWITCHED_ON),
           (0x0F, DriveState.OPERATION_ENABLED), (0x02, DriveState.QUICK_STOP_ACTIVE),
           (0x0F, DriveState.QUICK_STOP_ACTIVE), (0x00, DriveState.SWITCH_ON_DISABLED),
           (0x0F, DriveState.SWITCH_ON_DISABLED)]
    for cw, want in seq:
        d._controlword(cw)
        assert d.state == want, (hex(cw), d.state)
    d.fault(EMCY.INJECTED, 0.0)
    d.step(0.01, 0.01)
    assert d.state == DriveState.FAULT and d.statusword & 0x4F == 0x08
    d._controlword(0x00)
    d._controlword(0x80)  # rising edge of fault reset
    assert d.state == DriveState.SWITCH_ON_DISABLED and d.error_code == 0


def test_fault_ramp_never_passes_the_limit():
    d = SimulatedDrive(1, 0.99, -1.0, 1.0, 2.0, 4.0)
    d.state, d.velocity = DriveState.OPERATION_ENABLED, 2.0  # 0.01 rad short, 2 rad/s
    d.fault(EMCY.INJECTED, 0.0)  # stopping distance v^2 / (2 * 20) = 0.1 rad
    qs = []
    for k in range(50):
        d.step(0.01, 0.01 * k)
        qs.append(d.position)
    assert max(qs) == 1.0 and d.velocity == 0.0 and d.state == DriveState.FAULT


def test_guide_with_approach_axis(robot):
    target = target_of(Q_GOAL)
    a = fk_dh(Q_GOAL)[:3, 2]
    rep = guide_to_target(target, robot=robot, approach=a)
    T = fk_dh(rep.q_reported[-1])
    assert rep.success and np.linalg.norm(T[:3, 3] - target) < 1e-5
    assert np.arccos(np.clip(T[:3, 2] @ a, -1, 1)) < 1e-5


@pytest.mark.parametrize("mode", ["auto", "joint"])
def test_one_goal_is_solved_once_and_its_path_checked_once(robot, monkeypatch, mode):
    """``rig guide``'s trip: the goal's IK once, the path's collision check once (before the
    bus for a simulated arm), whatever else the trip does (fault check, enable, stream)."""
    import guidance.commander as commander
    from guidance import Puma560

    calls = {"ik": 0, "check_path": 0}
    ik, check = Puma560.ik, commander.check_path

    def counted_ik(self, *a, **kw):
        calls["ik"] += 1
        return ik(self, *a, **kw)

    def counted_check(*a, **kw):
        calls["check_path"] += 1
        return check(*a, **kw)

    monkeypatch.setattr(Puma560, "ik", counted_ik)
    monkeypatch.setattr(commander, "check_path", counted_check)
    rep = guide_to_target(target_of(Q_GOAL), robot=robot, mode=mode)
    assert rep.success and (mode != "joint" or rep.trajectory.kind == "quintic")
    assert calls == {"ik": 1, "check_path": 1}, calls


def test_a_plan_weighed_among_others_is_moved_unchecked_a_new_tool_checks_again(robot,
                                                                              monkeypatch):
    import guidance.commander as commander
    from guidance import Puma560

    n = {"check_path": 0}
    check = commander.check_path

    def counted(*a, **kw):
        n["check_path"] += 1
        return check(*a, **kw)

    monkeypatch.setattr(commander, "check_path", counted)
    with SimulatedPuma560(robot) as sim:
        c = DriveCommander(robot, sim.bus_config)
        q0 = sim.q.copy()
        a = c.plan_goal(target_of(Q_GOAL), q_start=q0)
        c.plan_goal(target_of(Q_GOAL) + [0.0, 0.05, -0.05], q_start=q0)  # weighed, not taken
        assert n["check_path"] == 2
        with c.connect():
            c.configure()
            rep = c.move_to_goal(plan=a, target="a")
            assert n["check_path"] == 2 and rep.arrival_error < 1e-5  # a not checked again
            b = c.plan_goal(target_of(Q_GOAL) + [0.0, 0.0, -0.05])
            assert n["check_path"] == 3
            tool = np.eye(4)
            tool[2, 3] = 0.1
            c.robot = Puma560(tool=tool)  # b was checked for the bare arm
            c.move_to_goal(plan=b, tolerance=1.0)
            assert n["check_path"] == 4  # ... so it is checked again, for the tool
            c.park()
