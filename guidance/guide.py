"""``guide_to_target``: move the Puma560's tool point to a target in the base frame.

This is the function behind ``rig guide``: one job of the arm, one move-and-confirm
(:meth:`guidance.commander.DriveCommander.move_to_goal`: IK solved once, the path to it
planned and checked once by :func:`guidance.collision.check_path`: tool point in the safe
workspace, arm clear of the table, the pedestal keep-out and itself). When the start is
known (a simulated arm) that happens before anything is sent on the bus; with real drives
once their joints are read, before they are enabled. A bad goal or an unsafe path moves
nothing. Near goals are reached on a straight tool line, far ones by a joint-space quintic
(:func:`guidance.trajectory.plan_move`).

A job finds the arm as the last one left it: drives faulted by a lost link (the previous
client went away) are reported and reset (:meth:`~DriveCommander.clear_link_faults`), any
other fault is refused; and it leaves the drives at rest, disabled, brakes holding
(:meth:`~DriveCommander.park`), so that their SYNC watchdog has nothing to fault once the
bus goes quiet.
"""

from __future__ import annotations

import time

import numpy as np

from guidance.bus import SIM_REMOTE
from guidance.cia402 import EMCY
from guidance.commander import DriveCommander
from guidance.errors import BusError, GuidanceError, InvalidGoal
from guidance.reports import GuidanceReport
from guidance.robot import Puma560
from guidance.sim import SimulatedPuma560

__all__ = ["guide_to_target"]


def _state_codes(sw: np.ndarray) -> np.ndarray:
    from guidance.cia402 import state_from_statusword

    return np.vectorize(lambda s: int(state_from_statusword(int(s))), otypes=[int])(sw) \
        if sw.size else np.zeros(sw.shape, int)


def guide_to_target(
    target_base_xyz,
    *,
    approach=None,
    robot: Puma560 | None = None,
    bus_config: dict | None = None,
    log_path=None,
    q_start=None,
    simulator: SimulatedPuma560 | None = None,
    cycle_time: float = 0.01,
    position_tolerance: float = 1e-4,
    feedback_timeout: float = 1.0,
    realtime: bool | None = None,
    on_cycle=None,
    commander_options: dict | None = None,
    mode: str = "auto",
    wait: bool = False,
) -> GuidanceReport:
    """Move the tool point to ``target_base_xyz`` over CANopen and confirm arrival.

    Parameters
    ----------
    target_base_xyz : array_like, shape (3,)
        Target of the tool point in the robot base frame (m) (``T_base_cam @ X_cam``).
    approach : array_like, shape (3,), optional
        Direction (base frame) the tool z-axis must point along; free when omitted.
    robot : Puma560, optional
        Model, tool and safe workspace (default ``Puma560()``).
    bus_config : dict, optional
        ``can.Bus`` arguments. When omitted (and no ``simulator``), an in-process
        simulated arm is started on a fresh virtual channel.
    log_path : str or Path, optional
        ``.asc`` / ``.blf`` log of all bus traffic.
    q_start : array_like, shape (6,), optional
        Initial joints of the simulated arm (default ``robot.qn``); with real drives the
        joints are read from them.
    simulator : SimulatedPuma560, optional
        An already started simulator to talk to (its ``bus_config`` is used).
    cycle_time : float
        SYNC period (s).
    position_tolerance : float
        Arrival tolerance of the tool point (m), checked by FK of the reported joints.
    feedback_timeout : float
        Seconds without feedback after which the arm is stopped.
    realtime : bool, optional
        Pace SYNC in wall-clock time (default: True on real interfaces).
    on_cycle : callable, optional
        ``on_cycle(commander, cycle)`` after each bus cycle.
    commander_options : dict, optional
        Extra :class:`DriveCommander` arguments.
    mode : {"auto", "line", "joint"}
        Path to the goal (:func:`guidance.trajectory.plan_move`): ``"auto"`` is a straight
        tool line up to ``line_max_distance`` (commander option, default 0.5 m) of travel,
        a joint-space quintic beyond.
    wait : bool
        With the simulator server (``interface`` ``sim-remote``): wait while another client
        holds the arm, rather than be refused with who holds it.

    Returns
    -------
    GuidanceReport

    Raises
    ------
    InvalidGoal, ForbiddenGoal
        Before anything is sent on the bus.
    Unreachable, UnsafePath, BranchChange
        Before anything is sent on the bus when the start is known (the simulated arm's);
        with real drives, the goal is solved and its path checked once their joints are
        read, before they are enabled.
    BusError
        The bus cannot be opened (for the simulator server: another client holds the arm,
        named in the message, unless ``wait``), or ``wait`` without the simulator server.
    DriveFault
        A drive found in FAULT at the start, other than a lost link (nothing is reset or
        moved), or one the fault reset did not clear.
    DriveFault, EmergencyStop, FeedbackTimeout, HeartbeatLost, ArrivalError
        After the arm was stopped; the partial report is in the exception's ``report``.
    """
    wall0 = time.perf_counter()
    robot = Puma560() if robot is None else robot
    target = np.asarray(target_base_xyz, dtype=float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise InvalidGoal(f"target_base_xyz must be 3 finite coordinates (m), got {target!r}")
    if position_tolerance <= 0:
        raise ValueError("position_tolerance must be positive (m)")
    if wait:
        if bus_config is None or bus_config.get("interface") != SIM_REMOTE:
            raise BusError(f"wait: only the simulator server (interface {SIM_REMOTE!r}) "
                           "has a session to wait for; drop --wait")
        bus_config = {**bus_config, "wait": True}
    q_sim0 = robot.qn.copy() if q_start is None else np.asarray(q_start, dtype=float)
    robot.check_point(target)  # a forbidden goal is refused before anything else
    own_sim = None
    if simulator is not None:
        bus_config = simulator.bus_config
    elif bus_config is None:
        own_sim = SimulatedPuma560(robot, q0=q_sim0, cycle_time=cycle_time)  # not started
        bus_config = own_sim.bus_config
    cmd = DriveCommander(robot, bus_config, cycle_time=cycle_time,
                         feedback_timeout=feedback_timeout, log_path=log_path,
                         realtime=realtime, on_cycle=on_cycle, **dict(commander_options or {}))
    plan = None
    if simulator is not None or own_sim is not None:
        # The start is known (a simulated arm): IK and the path check before the bus.
        q0 = simulator.q.copy() if simulator is not None else q_sim0
        plan = cmd.plan_goal(target, q_start=q0, approach=approach, mode=mode)
    report = GuidanceReport(target=target, log_path=None if log_path is None else str(log_path))
    try:  # the own simulator is closed whatever happens below
        if own_sim is not None:
            own_sim.start()
        try:
            _run(cmd, target, approach, position_tolerance, report, mode, plan)
        finally:
            _fill(report, cmd)
            cmd.close()
            if cmd.log_error is not None:
                report.log_error = f"{type(cmd.log_error).__name__}: {cmd.log_error}"
    finally:
        if own_sim is not None:
            own_sim.close()
        report.wall_time = time.perf_counter() - wall0
    return report


def _run(cmd: DriveCommander, target, approach, position_tolerance, report: GuidanceReport,
         mode: str, plan) -> None:
    """Connect, configure, clear lost-link faults, move and confirm, park; on any exception
    stop the arm and park it."""
    try:
        cmd.connect()
        cmd.configure()  # SDO (encoder resolution first), NMT start; nothing moves yet
        report.faults_cleared = cmd.clear_link_faults()
        report.q_start = cmd.q_reported.copy()
        move = cmd.move_to_goal(target, position_tolerance, plan=plan, approach=approach,
                                mode=mode, target="target")
        report.move, report.ik, report.q_goal = move, move.ik, move.ik.q
        report.trajectory, report.T_reached = move.trajectory, move.T_reached
        report.position_error = move.arrival_error
        cmd.park()
        report.success = True
        report.message = (f"reached within {1e3 * report.position_error:.4f} mm in "
                          f"{report.trajectory.duration:.2f} s of bus time")
        if report.faults_cleared:
            report.message += "; reset at the start: " + ", ".join(
                f"node {n} EMCY 0x{c:04X} ({EMCY(c).name})" for n, c in report.faults_cleared)
    except BaseException as e:
        # Ctrl-C, a CAN error or an on_cycle hook must stop the arm as a fault does.
        cmd.park()
        report.message = str(e) or type(e).__name__
        if isinstance(e, GuidanceError):
            e.report = report
        raise


def _fill(report: GuidanceReport, cmd: DriveCommander) -> None:
    a = cmd.record.arrays()
    report.t, report.q_commanded, report.q_reported = a["t"], a["q_commanded"], a["q_reported"]
    report.qd_reported, report.statusword = a["qd_reported"], a["statusword"]
    report.error_code = a["error_code"]
    report.drive_state = _state_codes(a["statusword"])
    report.malformed_frames, report.unknown_frames = cmd.malformed_frames, cmd.unknown_frames
    if report.T_reached is None and len(report.q_reported):
        report.T_reached = cmd.robot.fk(report.q_reported[-1])
        report.position_error = float(np.linalg.norm(report.T_reached[:3, 3] - report.target))
