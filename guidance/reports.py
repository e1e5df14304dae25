"""What the arm did, as report objects: the bus record of a commander (one row per SYNC), a
move solved and checked once, one move-and-confirm, and a guided move of ``rig guide``.

Plain dataclasses of numpy arrays, the types guidance logging (:mod:`rig.viz.stages`) takes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from guidance.robot import IKSolution
from guidance.trajectory import JointTrajectory

__all__ = ["GuidanceReport", "MovePlan", "MoveRecord", "MoveReport"]


@dataclass
class MoveRecord:
    """Per-cycle record of the bus traffic of a commander (one row per SYNC).

    Attributes
    ----------
    t : ndarray, shape (K,)
        Bus time (s) of each SYNC.
    q_commanded, q_reported, qd_reported : ndarray, shape (K, 6)
        Setpoints sent (rad) and actual positions (rad) / velocities (rad/s) reported.
    statusword : ndarray of int, shape (K, 6)
    error_code : ndarray of int, shape (K, 6)
    """

    t: list = field(default_factory=list)
    q_commanded: list = field(default_factory=list)
    q_reported: list = field(default_factory=list)
    qd_reported: list = field(default_factory=list)
    statusword: list = field(default_factory=list)
    error_code: list = field(default_factory=list)

    def arrays(self) -> dict:
        """The record as a dict of arrays."""
        return {
            "t": np.asarray(self.t, float),
            "q_commanded": np.asarray(self.q_commanded, float).reshape(-1, 6),
            "q_reported": np.asarray(self.q_reported, float).reshape(-1, 6),
            "qd_reported": np.asarray(self.qd_reported, float).reshape(-1, 6),
            "statusword": np.asarray(self.statusword, int).reshape(-1, 6),
            "error_code": np.asarray(self.error_code, int).reshape(-1, 6),
        }


@dataclass
class MovePlan:
    """A move to one goal, solved and checked once (:meth:`DriveCommander.plan_goal`).

    Attributes
    ----------
    goal : ndarray, shape (3,) or (4, 4)
        Tool point or ``T_base_tool`` (base frame, m).
    ik : IKSolution
        The joints of the goal, nearest ``q_start``.
    trajectory : JointTrajectory
        From ``q_start`` to ``ik.q``; passed :func:`guidance.collision.check_path`.
    q_start : ndarray, shape (6,)
        The joints it starts from (rad): the arm must be there when it is streamed.
    """

    goal: np.ndarray
    ik: IKSolution
    trajectory: JointTrajectory
    q_start: np.ndarray


@dataclass
class MoveReport:
    """What one move-and-confirm did (:meth:`DriveCommander.move_to_goal`).

    Attributes
    ----------
    target : int or str
        The goal's label in logs and messages (e.g. the target's index).
    goal : ndarray, shape (3,) or (4, 4)
        Tool point or ``T_base_tool`` asked for (base frame, m).
    ik : IKSolution
    trajectory : JointTrajectory
        The path streamed.
    q_start, q_reached : ndarray, shape (6,)
        Joints before the move and as the drives reported them at its end (rad).
    T_reached : ndarray, shape (4, 4)
        FK of ``q_reached`` (``T_base_tool``).
    arrival_error : float
        |tool point reached − goal point| (m), from the reported joints.
    t_start, t_end : float
        Bus time (s) of the first and last cycle of the move.
    """

    target: int | str
    goal: np.ndarray
    ik: IKSolution
    trajectory: JointTrajectory
    q_start: np.ndarray
    q_reached: np.ndarray
    T_reached: np.ndarray
    arrival_error: float
    t_start: float
    t_end: float

    @property
    def branch(self) -> str:
        """The IK branch of the goal joints (:attr:`IKSolution.branch`)."""
        return self.ik.branch

    @property
    def ik_position_error(self) -> float:
        """Distance (m) of the IK solution's tool point to the goal point."""
        return self.ik.position_error

    @property
    def tool_tip_error_mm(self) -> float:
        """``arrival_error`` in mm (the tool tip the drives report, to the goal)."""
        return 1000.0 * self.arrival_error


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
    move : MoveReport or None
        The move-and-confirm (None when the job ended before it).
    faults_cleared : list of (int, int)
        ``(node id, EMCY code)`` of the lost-link faults found and reset at the start.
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
    move: MoveReport | None = None
    faults_cleared: list = field(default_factory=list)
