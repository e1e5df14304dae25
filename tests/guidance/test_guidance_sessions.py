"""The arm as a service: one simulator server (python -m guidance.sim_server, 127.0.0.1) serves
job after job, one client at a time; a job finds the arm as the last one left it.

The servers run with a SYNC watchdog of 0.3 s and jobs are spaced by more than that, so
drives left enabled by a job would be faulted (EMCY 0x8700) before the next one; others
follow at once, so a session not yet freed when its client closed would refuse them. Every
server, socket and wait is bounded in time; every server is stopped by its test."""

from __future__ import annotations

import re
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from dh_truth import fk_dh

from guidance import (
    EMCY,
    BusError,
    DriveCommander,
    DriveFault,
    DriveState,
    SimulatedPuma560,
    guide_to_target,
)
from guidance.bus import SIM_REMOTE
from guidance.cia402 import state_from_statusword

ROOT = Path(__file__).resolve().parents[2]
SYNC_TIMEOUT = 0.3  # s, the servers' SYNC watchdog
GAP = 0.45  # s between jobs: longer than the watchdog
#: Two near tool points (short straight lines between them).
TARGETS = (np.array([0.5, 0.1, 0.4]), np.array([0.5, 0.05, 0.43]))
#: A far tool point: seconds of motion from TARGETS.
FAR = np.array([0.35, -0.3, 0.55])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """A simulator server process on 127.0.0.1 (``with``: stopped at the end)."""

    def __init__(self, port: int | None = None):
        self.port = port or _free_port()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "guidance.sim_server", "--host", "127.0.0.1", "--port",
             str(self.port), "--sync-timeout", str(SYNC_TIMEOUT)], cwd=ROOT,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            ready, _, _ = select.select([self.proc.stdout], [], [], 60.0)
            assert ready, "the server printed nothing within 60 s"
            line = self.proc.stdout.readline().strip()
            m = re.match(r"simulated Puma560 on (ws://127\.0\.0\.1:\d+/can) token (\S+)$", line)
            assert m, line
        except BaseException:
            self.stop()
            raise
        self.url, self.token = m.group(1), m.group(2)

    def bus(self, **extra) -> dict:
        return {"interface": SIM_REMOTE, "channel": self.url, "token": self.token, **extra}

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def _job(robot, server: Server, target, **kw):
    rep = guide_to_target(target, robot=robot, bus_config=server.bus(), realtime=False, **kw)
    assert rep.success, rep.message
    assert np.linalg.norm(fk_dh(rep.q_reported[-1])[:3, 3] - target) < 1e-5
    return rep


def test_twenty_jobs_in_a_row_on_one_server(robot):
    with Server() as server:
        last = None
        for k in range(20):
            rep = _job(robot, server, TARGETS[k % 2])
            assert rep.faults_cleared == [], (k, rep.faults_cleared)
            # parked: at rest, switch on disabled (nothing for the watchdog to fault)
            assert np.all(rep.drive_state[-1] == DriveState.SWITCH_ON_DISABLED)
            assert np.all(rep.qd_reported[-1] == 0)
            if last is not None:  # the job started where the last one left the arm
                np.testing.assert_allclose(rep.q_start, last.q_reported[-1], atol=1e-5)
            last = rep
            if k % 2:  # every other job at once: the last one freed the arm as it closed
                time.sleep(GAP)


def test_a_second_client_during_a_move_is_refused_or_waits(robot):
    with Server() as server:
        _job(robot, server, TARGETS[1])
        moving, out = threading.Event(), {}

        def first():
            try:
                out["a"] = guide_to_target(  # a long move (seconds), paced in real time
                    FAR, robot=robot, bus_config=server.bus(), realtime=True,
                    on_cycle=lambda c, k: k == 5 and moving.set())
            except Exception as e:  # noqa: BLE001 - reported below
                out["a"] = e

        a = threading.Thread(target=first, daemon=True)
        a.start()
        assert moving.wait(30), "the first client never started moving"
        with pytest.raises(BusError, match=r"409.*the arm is held by 127\.0\.0\.1:\d+ since "
                                           r"\d\d:\d\d:\d\d UTC.*--wait"):
            guide_to_target(TARGETS[1], robot=robot, bus_config=server.bus(), realtime=False)
        assert a.is_alive()  # the refused client did not end the first one's move
        rep_c = guide_to_target(TARGETS[1], robot=robot, bus_config=server.bus(),
                                realtime=False, wait=True)
        a.join(30)
        rep_a = out["a"]
        assert not a.is_alive() and not isinstance(rep_a, Exception), rep_a
        assert rep_a.success and rep_c.success
        # the waiting client ran after the first: from where it left the arm
        np.testing.assert_allclose(rep_c.q_start, rep_a.q_reported[-1], atol=1e-5)
        assert np.linalg.norm(fk_dh(rep_c.q_reported[-1])[:3, 3] - TARGETS[1]) < 1e-5


KILLED_JOB = """
import sys
import numpy as np
from guidance import Puma560, guide_to_target
cfg = {{"interface": "sim-remote", "channel": "{url}", "token": "{token}"}}
def hook(c, k):
    if k == 40:
        print("moving", flush=True)
guide_to_target(np.array({target}), robot=Puma560(), bus_config=cfg, realtime=True,
                on_cycle=hook)
"""


def _read_arm(robot, server: Server):
    """Joints (6,) and CiA 402 states read by SDO, nothing enabled (None: session held)."""
    try:
        c = DriveCommander(robot, server.bus()).connect()
    except BusError as e:
        assert "409" in str(e)
        return None
    try:
        q = c.read_positions()
        states = [state_from_statusword(node.sdo[0x6041].raw) for node in c.nodes]
        return q, states
    finally:
        c.close()


def test_a_client_killed_mid_move_leaves_the_arm_stopped_and_the_session_free(robot):
    with Server() as server:
        start = _job(robot, server, TARGETS[1]).q_reported[-1]
        proc = subprocess.Popen([sys.executable, "-c", KILLED_JOB.format(
            url=server.url, token=server.token, target=FAR.tolist())], cwd=ROOT,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            assert select.select([proc.stdout], [], [], 60.0)[0], "the job never moved"
            assert proc.stdout.readline().strip() == "moving"
        finally:
            proc.kill()
            proc.wait(10)
        seen = None
        deadline = time.monotonic() + 5.0
        while seen is None and time.monotonic() < deadline:  # the server notices the kill
            seen = _read_arm(robot, server)
            time.sleep(0.05)
        assert seen is not None, "the session was not freed within 5 s"
        q1, states = seen
        time.sleep(2 * SYNC_TIMEOUT)
        q2, _ = _read_arm(robot, server)  # at once: the last read freed the arm as it closed
        np.testing.assert_array_equal(q1, q2)  # stopped
        assert np.abs(q1 - start).max() > 0.05  # ... on its way: it had moved
        assert all(s == DriveState.QUICK_STOP_ACTIVE for s in states), states  # no fault
        rep = _job(robot, server, TARGETS[0])
        assert rep.faults_cleared == []
        np.testing.assert_allclose(rep.q_start, q1, atol=1e-5)


def test_a_server_restarted_between_jobs(robot):
    port = _free_port()
    with Server(port) as server:
        _job(robot, server, TARGETS[0])
        old_token = server.token
    with Server(port) as server:  # a new simulator on the same port, a new token
        assert server.token != old_token
        rep = _job(robot, server, TARGETS[1])
        np.testing.assert_allclose(rep.q_start, robot.qn, atol=1e-5)  # a fresh arm


def test_a_lost_link_fault_is_reported_and_reset_at_the_start(robot):
    with SimulatedPuma560(robot, sync_timeout=SYNC_TIMEOUT) as sim:
        c = DriveCommander(robot, sim.bus_config).connect()
        try:
            c.configure()
            c.enable()  # ... and the master goes away with the drives enabled
        finally:
            c.close()
        deadline = time.monotonic() + 5.0
        while not all(d.state == DriveState.FAULT for d in sim.drives):
            assert time.monotonic() < deadline, "the watchdog did not fault the drives"
            time.sleep(0.05)
        q0 = sim.q.copy()
        rep = guide_to_target(TARGETS[0], robot=robot, simulator=sim)
        assert rep.success
        assert rep.faults_cleared == [(n, EMCY.SYNC_LOST) for n in range(1, 7)]
        assert "reset at the start: node 1 EMCY 0x8700" in rep.message
        np.testing.assert_allclose(rep.q_start, q0, atol=1e-5)
        # the reset went through the CiA 402 sequence: FAULT, then switch on disabled
        first = rep.drive_state[0]
        assert np.all(first == DriveState.FAULT)
        assert np.all(rep.drive_state[-1] == DriveState.SWITCH_ON_DISABLED)


def test_any_other_fault_at_the_start_is_named_and_left_alone(robot):
    with SimulatedPuma560(robot) as sim:
        sim.estop()
        q0, n0 = sim.q.copy(), sim.cycles
        with pytest.raises(DriveFault, match=r"at the start of the job: node 1 \(joint 1, error "
                                             r"code 0xFF10 EMERGENCY_STOP\).*nothing was moved"):
            guide_to_target(TARGETS[0], robot=robot, simulator=sim)
        assert all(d.state == DriveState.FAULT for d in sim.drives)  # not reset
        assert np.array_equal(sim.q, q0) and 0 < sim.cycles - n0 < 10
        _, _, _, states = sim.history.arrays()
        assert np.all(states[-(sim.cycles - n0):] == DriveState.FAULT)  # never left it


def test_a_fault_whose_cause_stays_is_not_cleared(robot):
    """A lost-link fault that the reset does not clear (the drive faults again at once):
    refused, nothing enabled."""
    with SimulatedPuma560(robot) as sim:
        d = sim.drives[3]
        d.fault(EMCY.SYNC_LOST, sim.time)
        d.state = DriveState.FAULT
        reset = d._controlword

        def stays(cw):
            reset(cw)
            if d.state != DriveState.FAULT:
                d.state = DriveState.FAULT  # the cause is still there
        d._controlword = stays
        with pytest.raises(DriveFault, match=r"after the fault reset: node 4 .*not gone"):
            guide_to_target(TARGETS[0], robot=robot, simulator=sim)
        assert not any(x.state == DriveState.OPERATION_ENABLED for x in sim.drives)


def test_the_simulators_history_is_bounded(robot):
    with SimulatedPuma560(robot, history_limit=200) as sim:
        for k in range(4):
            guide_to_target(TARGETS[k % 2], robot=robot, simulator=sim)
        assert sim.cycles > 200 and len(sim.history.t) == 200
        t, q, _, _ = sim.history.arrays()
        assert q.shape == (200, 6) and t[-1] == pytest.approx(sim.time)
        assert sim.max_limit_excursion() == 0.0


def test_rig_guide_in_a_row_and_refused_while_the_arm_is_held(robot, capsys, monkeypatch):
    from rig.cli import main

    with Server() as server:
        monkeypatch.setenv("GUIDANCE_SIM_TOKEN", server.token)
        args = ["guide", "--interface", "sim-remote", "--channel", server.url, "--target"]
        for target in TARGETS:
            assert main(args + [str(v) for v in target]) == 0, capsys.readouterr().err
            time.sleep(GAP)
        holder = DriveCommander(robot, server.bus()).connect()
        try:
            assert main(args + ["0.5", "0.1", "0.4"]) == 2
            err = capsys.readouterr().err.strip()
            assert re.fullmatch(r"rig guide: error: BusError: .*409 Conflict.*the arm is held by "
                                r"127\.0\.0\.1:\d+ since .* UTC .*rig guide --wait\)\)", err), err
        finally:
            holder.close()


def test_park_disables_the_drives_only_on_fresh_feedback_of_rest(robot):
    with SimulatedPuma560(robot, sync_timeout=5.0) as sim:
        c = DriveCommander(robot, sim.bus_config).connect()
        try:
            c.configure()
            c.enable()
            for d in sim.drives:
                d.mute = True  # no feedback: the drives cannot be known at rest
            c.park()
            assert all(d.state == DriveState.QUICK_STOP_ACTIVE for d in sim.drives)
            for d in sim.drives:
                d.mute = False
            c.park()
            assert all(d.state == DriveState.SWITCH_ON_DISABLED for d in sim.drives)
            assert all(d.velocity == 0.0 for d in sim.drives)
        finally:
            c.close()
