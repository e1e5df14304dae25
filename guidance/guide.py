"""``guide_to_target``: move the Puma560's tool point to a target in the base frame.

This is the function behind ``rig guide``. The goal is validated (finite, inside the safe
workspace, reachable) and the whole path to it planned and checked
(:func:`guidance.collision.check_path`: tool point in the safe workspace, arm clear of the
table, the pedestal keep-out and itself) before anything is sent on the bus; a bad goal or
an unsafe path moves nothing. Near goals are reached on a straight tool line, far ones by a
joint-space quintic (:func:`guidance.trajectory.plan_move`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from guidance.collision import check_path
from guidance.commander import DriveCommander
from guidance.errors import ArrivalError, GuidanceError, InvalidGoal
from guidance.robot import IKSolution, Puma560
from guidance.sim import SimulatedPuma560
from guidance.trajectory import LINE_MAX_DISTANCE, JointTrajectory, plan_move

__all__ = ["GuidanceReport", "guide_to_target"]


@dataclass
class GuidanceReport:
    """What a guided move did (arrays ready for plotting, one row per bus cycle).

    Attributes
    ----------
    target : ndarray, shape (3,)
        Goal of the tool point, base frame (m).
    q_start, q_goal : ndarray, shape (6,)
        Joints read from the drives before the move and the IK solution (rad).
    ik : IKSolution
    T_reached : ndarray, shape (4, 4)
        FK of the last reported joints (``T_base_tool``).
    position_error : float
        |tool point reached − target| (m).
    t : ndarray, shape (K,)
        Bus time of each cycle (s).
    q_commanded, q_reported, qd_reported : ndarray, shape (K, 6)
        Setpoints sent and actual values reported (rad, rad/s).
    statusword, error_code : ndarray of int, shape (K, 6)
    drive_state : ndarray of int, shape (K, 6)
        CiA 402 state (:class:`guidance.cia402.DriveState` values) decoded per cycle.
    trajectory : JointTrajectory
        The planned trajectory.
    success : bool
    message : str
    log_path : str or None
    log_error : str or None
        Why the CAN log stopped early (disk full, I/O error); None when it is complete.
        Logging errors never stop the move (a ``RuntimeWarning`` is issued as well).
    malformed_frames, unknown_frames : int
        Frames the commander received and ignored.
    wall_time : float
        Seconds of wall time the call took.
    """

    target: np.ndarray
    q_start: np.ndarray | None = None
    q_goal: np.ndarray | None = None
    ik: IKSolution | None = None
    T_reached: np.ndarray | None = None
    position_error: float = float("nan")
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    q_commanded: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    q_reported: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    qd_reported: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    statusword: np.ndarray = field(default_factory=lambda: np.zeros((0, 6), int))
    error_code: np.ndarray = field(default_factory=lambda: np.zeros((0, 6), int))
    drive_state: np.ndarray = field(default_factory=lambda: np.zeros((0, 6), int))
    trajectory: JointTrajectory | None = None
    success: bool = False
    message: str = ""
    log_path: str | None = None
    log_error: str | None = None
    malformed_frames: int = 0
    unknown_frames: int = 0
    wall_time: float = 0.0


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

    Returns
    -------
    GuidanceReport

    Raises
    ------
    InvalidGoal, ForbiddenGoal, Unreachable, UnsafePath, BranchChange
        Before anything is sent on the bus when the start is known (the simulated arm's);
        with real drives, the path is checked once their joints are read, before they are
        enabled.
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
    q_sim0 = robot.qn.copy() if q_start is None else np.asarray(q_start, dtype=float)
    # Reject bad goals before touching the bus (raises ForbiddenGoal / Unreachable).
    robot.ik(target, q_current=q_sim0, approach=approach)
    opts = dict(commander_options or {})
    if simulator is not None or bus_config is None:
        # The start is known (a simulated arm): refuse an unsafe path before the bus too.
        _check_path_from(robot, simulator.q.copy() if simulator is not None else q_sim0,
                         target, approach, cycle_time, mode, opts)

    own_sim = None
    if simulator is not None:
        bus_config = simulator.bus_config
    elif bus_config is None:
        own_sim = SimulatedPuma560(robot, q0=q_sim0, cycle_time=cycle_time).start()
        bus_config = own_sim.bus_config
    report = GuidanceReport(target=target, log_path=None if log_path is None else str(log_path))
    try:  # the own simulator is closed whatever happens below, DriveCommander(...) included
        cmd = DriveCommander(robot, bus_config, cycle_time=cycle_time,
                             feedback_timeout=feedback_timeout, log_path=log_path,
                             realtime=realtime, on_cycle=on_cycle, **opts)
        try:
            _run(cmd, robot, target, approach, position_tolerance, report, mode)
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


def _check_path_from(robot: Puma560, q0, target, approach, cycle_time: float, mode: str,
                     opts: dict) -> None:
    """Plan the move from ``q0`` as the commander will and check it (raises UnsafePath)."""
    ik = robot.ik(target, q_current=q0, approach=approach)
    traj = plan_move(robot, q0, ik.q, cycle_time, mode=mode,
                     line_max_distance=opts.get("line_max_distance", LINE_MAX_DISTANCE))
    check_path(robot, traj, max_step=opts.get("max_step", 0.005))


def _run(cmd: DriveCommander, robot: Puma560, target, approach, position_tolerance,
         report: GuidanceReport, mode: str) -> None:
    """Connect, configure, plan and check the path, enable and move; stop on any exception."""
    try:
        cmd.connect()
        cmd.configure()  # SDO (encoder resolution first), NMT start; nothing moves yet
        q0 = cmd.read_positions()
        report.q_start = q0
        ik = robot.ik(target, q_current=q0, approach=approach)
        report.ik, report.q_goal = ik, ik.q
        # The whole path is planned and checked from the joints read before enabling.
        report.trajectory = cmd.plan(ik.q, q_start=q0, mode=mode)
        cmd.enable()
        cmd.stream(report.trajectory)
        T = robot.fk(cmd.q_reported)
        report.T_reached = T
        report.position_error = float(np.linalg.norm(T[:3, 3] - target))
        if report.position_error > position_tolerance:
            cmd.stop()
            raise ArrivalError(f"tool point settled {report.position_error:.2e} m from the "
                               f"target (> {position_tolerance:.1e} m)")
        report.success = True
        report.message = (f"reached within {report.position_error:.2e} m in "
                          f"{report.trajectory.duration:.2f} s of bus time")
    except BaseException as e:
        # Ctrl-C, a CAN error or an on_cycle hook must stop the arm as a fault does.
        cmd.stop()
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
