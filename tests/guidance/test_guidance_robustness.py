"""The commander and guide_to_target under abnormal conditions: interrupts, failing logs,
idle gaps in real time, stray frames, failing construction, clear error messages.

Every check is made against the simulator's own state (drive states, velocities, limit
excursion), wall-clock durations or thread counts, not against what the commander reports.
"""

import socket
import time

import can
import numpy as np
import pytest
from dh_truth import Q_GOAL, target_of

from guidance import (
    BusError,
    DriveCommander,
    DriveState,
    SimulatedPuma560,
    guide_to_target,
)


def connected(robot, sim, **kw):
    c = DriveCommander(robot, sim.bus_config, **kw).connect()
    c.configure()
    c.enable()
    return c


def assert_stopped_by_commander(sim, t_abort):
    """At rest and no drive enabled, right after the abort, without the sim's watchdog."""
    assert time.monotonic() - t_abort < sim.sync_timeout  # the watchdog cannot have fired
    assert all(code != 0x8700 for d in sim.drives for _, code in d.faults)
    assert [d.state for d in sim.drives if d.state == DriveState.OPERATION_ENABLED] == []
    assert [d.velocity for d in sim.drives] == [0.0] * 6
    assert sim.max_limit_excursion() == 0.0


# ---------------------------------------------------------------- 1. any exception stops
def test_keyboard_interrupt_in_on_cycle_stops_the_arm(robot):
    def hook(c, k):
        if k == 40:
            raise KeyboardInterrupt

    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        with pytest.raises(KeyboardInterrupt):
            guide_to_target(target_of(Q_GOAL), robot=robot, simulator=sim, on_cycle=hook)
        t_abort = time.monotonic()
        assert sim.cycles > 40
        assert_stopped_by_commander(sim, t_abort)
        # It was moving when interrupted and stopped short of the goal.
        assert np.abs(sim.q - Q_GOAL).max() > 0.05


@pytest.mark.parametrize("exc", [can.CanError("bus off"), OSError("disk full")])
def test_move_to_stops_on_any_exception_even_a_hook_failing_every_cycle(robot, exc):
    started = []

    def hook(c, k):
        if started:
            raise exc

    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        c = connected(robot, sim, on_cycle=hook)
        try:
            started.append(True)
            with pytest.raises(type(exc)):
                c.move_to(Q_GOAL)
            t_abort = time.monotonic()
            assert_stopped_by_commander(sim, t_abort)
        finally:
            c.close()


# ---------------------------------------------------------------- 2. log errors, dead receiver
def _fd_count(path):
    import os

    n = 0
    for fd in os.listdir("/proc/self/fd"):
        try:
            n += os.readlink(f"/proc/self/fd/{fd}") == str(path)
        except OSError:
            pass
    return n


def test_failing_log_stops_logging_not_the_move(robot, tmp_path):
    log = tmp_path / "move.asc"

    def break_log(c, k):
        if k == 30:
            c._logger.listener.file.close()  # as a full disk or an I/O error would

    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        with pytest.warns(RuntimeWarning, match="incomplete"):
            rep = guide_to_target(target_of(Q_GOAL), robot=robot, simulator=sim,
                                  log_path=log, on_cycle=break_log)
        assert rep.success and rep.log_error and "closed file" in rep.log_error
        # The whole move was streamed and the arm arrived.
        assert np.abs(sim.q - rep.q_goal).max() < 1e-5
        assert sim.cycles == len(rep.t)
    assert _fd_count(log) == 0


def test_stop_never_raises_on_a_send_error(robot):
    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        c = connected(robot, sim)
        try:
            send = c.network.bus.send

            def bad_send(msg, timeout=None):
                raise ValueError("I/O operation on closed file.")

            c.network.bus.send = bad_send
            c.stop()  # must not raise
            c.network.bus.send = send
            c.stop()
            assert [d.state for d in sim.drives] == [DriveState.QUICK_STOP_ACTIVE] * 6
        finally:
            c.close()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_dead_receive_thread_is_reported_as_such(robot):
    from guidance import BusError

    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        c = connected(robot, sim, feedback_timeout=1.0)
        try:
            def broken_recv(timeout=None):
                raise can.CanOperationError("adapter unplugged")

            c.network.bus.recv = broken_recv  # the receive thread dies on its next read
            time.sleep(0.2)
            assert not c.network.notifier._readers[0].is_alive()
            t0 = time.monotonic()
            with pytest.raises(BusError, match="receive thread stopped"):
                c.cycle()
            assert time.monotonic() - t0 < 0.5  # not a 1 s feedback timeout
            c.stop()  # never raises
        finally:
            with pytest.warns(RuntimeWarning, match="receive thread had stopped"):
                c.close()
        assert c.network is None


# ---------------------------------------------------------------- 3. real-time pacing
def test_realtime_pacing_after_an_idle_gap(robot):
    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        c = connected(robot, sim)
        try:
            c.realtime = True
            for _ in range(5):  # a paced schedule is running...
                c.cycle()
            time.sleep(0.3)  # ...then the arm idles between moves
            n0 = sim.cycles
            t0 = time.monotonic()
            for _ in range(20):
                c.cycle()
            wall = time.monotonic() - t0
            assert sim.cycles - n0 == 20
            assert 0.15 <= wall < 1.0  # ~0.19 s: 20 cycles of 10 ms, not a burst
            c.stop()
        finally:
            c.close()


# ---------------------------------------------------------------- 4. out-of-cycle TPDOs
def test_out_of_cycle_tpdo_does_not_pass_for_the_next_cycles_feedback(robot):
    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        c = connected(robot, sim)
        try:
            q = c.q_reported.copy()
            for k in range(1, 8):
                if k in (1, 4):
                    with sim._lock:  # one extra TPDO set, as inject_fault / estop send
                        for d in sim.drives:
                            d.publish(sim.time)
                    time.sleep(0.05)
                qc = q + np.array([0, 0, 0, 0, 0, 1e-4 * k * k])
                rep = c.cycle(qc)
                # What cycle() returns is the sim's state after this very SYNC.
                np.testing.assert_allclose(rep, sim.q, atol=1e-6)
                np.testing.assert_allclose(rep, sim.history.q[-1], atol=1e-6)
                np.testing.assert_allclose(rep, qc, atol=1e-6)
            c.stop()
        finally:
            c.close()


# ---------------------------------------------------------------- 5. nothing leaks on failure
def test_failing_commander_construction_leaks_no_simulator(robot):
    import threading

    n0 = threading.active_count()
    for opts, error in [({"node_ids": (1, 2, 3)}, ValueError),
                        ({"heartbeat_period": 0}, ValueError),
                        ({"no_such_option": 1}, TypeError)]:
        with pytest.raises(error):
            guide_to_target(target_of(Q_GOAL), robot=robot, commander_options=opts)
    deadline = time.monotonic() + 2.0
    while threading.active_count() > n0 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert threading.active_count() == n0, [t.name for t in threading.enumerate()]


def test_failing_connect_closes_the_log(robot, tmp_path):
    log = tmp_path / "never.asc"
    # an interface that does not exist is refused before anything (the log) is opened
    with pytest.raises(BusError, match="no-such-interface"):
        DriveCommander(robot, {"interface": "no-such-interface"}, log_path=log)
    assert not log.exists()
    # one that exists but cannot be opened (nothing listens on port 1) fails in connect
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # free once closed: the connection is refused
    channel = f"ws://127.0.0.1:{port}/can"
    c = DriveCommander(robot, {"interface": "sim-remote", "channel": channel, "token": "t"},
                       log_path=log)
    with pytest.raises(Exception, match=channel):
        with c:
            pass
    assert _fd_count(log) == 0 and c._logger is None and c.network is None


# ---------------------------------------------------------------- 6. URDF written atomically
def test_urdf_is_written_to_a_temp_file_and_renamed(tmp_path, monkeypatch):
    import guidance.urdf as urdf

    path = tmp_path / "puma560.urdf"
    path.write_text("old")
    with open(path) as reader:  # a reader of the old file keeps the old, complete file
        urdf.write_puma560_urdf(path)
        assert reader.read() == "old"
    assert path.read_text() == urdf.make_puma560_urdf()
    assert [p.name for p in tmp_path.iterdir()] == ["puma560.urdf"]

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(urdf.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        urdf.write_puma560_urdf(path, tool_xyz=(0, 0, 0.1))
    assert path.read_text() == urdf.make_puma560_urdf()  # previous file untouched
    assert [p.name for p in tmp_path.iterdir()] == ["puma560.urdf"]  # no temp file left


# ---------------------------------------------------------------- 8. errors name the drive
def test_enable_names_the_faulted_drives(robot):
    from guidance import DriveFault

    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        c = connected(robot, sim)
        try:
            sim.inject_fault(1, 0x1234)
            sim.inject_fault(4, 0x5678)
            time.sleep(0.05)
            c.stop()
            with pytest.raises(DriveFault) as e:
                c.enable()
            msg = str(e.value)
            assert "node 2" in msg and "0x1234" in msg and "node 5" in msg and "0x5678" in msg
            assert e.value.node_id == 2 and e.value.code == 0x1234
            assert [d.state == DriveState.FAULT for d in sim.drives] == [
                False, True, False, False, True, False]
        finally:
            c.close()


def test_goal_outside_limits_names_joint_value_and_limits(robot):
    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        c = connected(robot, sim)
        try:
            q = c.q_reported.copy()
            q[3] = robot.q_max[3] + 0.5
            n = sim.cycles
            with pytest.raises(ValueError) as e:
                c.move_to(q)
            msg = str(e.value)
            assert f"joint 4 = {q[3]:.6f} rad" in msg
            assert f"[{robot.q_min[3]:.6f}, {robot.q_max[3]:.6f}]" in msg
            assert "joint 1" not in msg and sim.cycles == n
        finally:
            c.close()


def test_read_positions_sdo_abort_is_a_drive_fault_naming_node_and_index(robot):
    import canopen

    from guidance import DriveFault

    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        d = sim.drives[2]
        orig = d.node.get_data

        def refuse(index, subindex, check_readable=False):
            if index == 0x6064:
                raise canopen.SdoAbortedError(0x06010000)  # unsupported access
            return orig(index, subindex, check_readable)

        d.node.get_data = refuse
        c = DriveCommander(robot, sim.bus_config).connect()
        try:
            with pytest.raises(DriveFault, match=r"node 3 .*0x6064") as e:
                c.read_positions()
            assert e.value.node_id == 3
        finally:
            c.close()


def test_sim_test_hooks_before_start_raise_a_clear_error(robot):
    sim = SimulatedPuma560(robot)
    with pytest.raises(RuntimeError, match="start"):
        sim.estop()
    with pytest.raises(RuntimeError, match="start"):
        sim.inject_fault(0)
    assert all(d.state == DriveState.SWITCH_ON_DISABLED for d in sim.drives)
    with sim:
        with pytest.raises(ValueError, match="0-based"):
            sim.inject_fault(6)
