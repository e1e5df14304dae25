"""Moving the Puma560 over its drives: plans, path checks, arrival checks.

:class:`DriveCommander` is a :class:`guidance.drive_bus.DriveBus` (the CANopen CiA 402 master:
connection, cycles, states, faults) that plans joint or tool-line trajectories
(:func:`guidance.trajectory.plan_move`), checks every one against the arm's collision model
(:func:`guidance.collision.check_path`) before its first setpoint, streams it and confirms the
arrival by forward kinematics. Joints in radians, tool positions in metres.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from guidance.cia402 import CW_ENABLE_OPERATION
from guidance.collision import ArmCollisionModel, check_path
from guidance.drive_bus import LINK_FAULTS, DriveBus
from guidance.errors import ArrivalError, UnsafePath
from guidance.reports import MovePlan, MoveReport
from guidance.trajectory import LINE_MAX_DISTANCE, JointTrajectory, plan_move

__all__ = ["LINK_FAULTS", "DriveCommander"]


class DriveCommander(DriveBus):
    """CANopen master of the six Puma560 joint drives, with planned and checked moves.

    Parameters
    ----------
    robot, bus_config, node_ids, cycle_time, feedback_timeout, heartbeat_period, …
        As :class:`guidance.drive_bus.DriveBus` (all of its parameters).
    line_max_distance : float
        Tool travel (m) up to which :meth:`move_to` plans a straight tool line
        (:func:`guidance.trajectory.plan_move`).
    max_step : float
        Sampling rule of the path check (m, :func:`guidance.collision.check_path`).

    Every trajectory is checked (:func:`guidance.collision.check_path`: tool point in the
    safe workspace, arm capsules clear of the table, the pedestal keep-out and each other)
    before its first setpoint is sent; an unsafe one raises
    :class:`~guidance.errors.UnsafePath` and nothing moves.
    """

    def __init__(self, robot, bus_config, *args, line_max_distance=LINE_MAX_DISTANCE,
                 max_step=0.005, **kwargs):
        super().__init__(robot, bus_config, *args, **kwargs)
        self.line_max_distance = float(line_max_distance)
        self.max_step = float(max_step)
        self._collision: ArmCollisionModel | None = None
        # keys of the last trajectories check_path passed (a few plans may be weighed)
        self._checked: deque = deque(maxlen=16)
        #: Wall seconds spent planning and checking each path (plan, check).
        self.planning_times: list[tuple[float, float]] = []

    # ---------------------------------------------------------------- moves
    @property
    def collision_model(self) -> ArmCollisionModel:
        """Collision model of :attr:`robot` (rebuilt when the robot, tool or workspace change)."""
        if self._collision is None or not self._collision.matches(self.robot):
            # paths checked for another robot, tool or workspace count no more (and a new
            # model may get the id of the old one)
            self._checked.clear()
            self._collision = ArmCollisionModel(self.robot)
        return self._collision

    def _key(self, traj: JointTrajectory):
        return (id(traj), hash(np.asarray(traj.q).tobytes()), id(self._collision))

    def check(self, traj: JointTrajectory) -> None:
        """Check a whole trajectory before any motion (raises :class:`UnsafePath`)."""
        model = self.collision_model
        check_path(self.robot, traj, model, self.max_step)
        self._checked.append(self._key(traj))

    def plan(self, q_goal, *, q_start=None, margin: float = 0.9,
             mode: str = "auto") -> JointTrajectory:
        """Plan and check the move from ``q_start`` (default: the reported joints) to ``q_goal``.

        Parameters
        ----------
        q_goal : array_like, shape (6,)
            Goal joints (rad), within the limits.
        q_start : array_like, shape (6,), optional
            Start joints (rad), e.g. read by SDO before the drives are enabled.
        margin : float
            Fraction of the velocity / acceleration limits to plan for.
        mode : {"auto", "line", "joint"}
            See :func:`guidance.trajectory.plan_move` (threshold ``line_max_distance``).

        Returns
        -------
        JointTrajectory
            Checked: :meth:`stream` sends it without checking again.

        Raises
        ------
        ValueError
            ``q_goal`` not finite or outside the joint limits.
        UnsafePath, BranchChange
            The path collides, leaves the safe workspace, or (``mode="line"``) the line
            cannot stay on one branch.
        """
        q_goal = np.asarray(q_goal, float)
        if q_goal.shape != (6,) or not np.all(np.isfinite(q_goal)):
            raise ValueError("q_goal must be 6 finite joint angles (rad)")
        if not self.robot.within_limits(q_goal):
            lo, hi = self.robot.q_min, self.robot.q_max
            out = (q_goal < lo - 1e-9) | (q_goal > hi + 1e-9)  # as within_limits
            bad = "; ".join(f"joint {i + 1} = {q_goal[i]:.6f} rad not in [{lo[i]:.6f}, "
                            f"{hi[i]:.6f}]" for i in np.flatnonzero(out))
            raise ValueError(f"q_goal is outside the joint limits ({bad}); nothing was moved")
        q0 = self.q_reported.copy() if q_start is None else np.asarray(q_start, float)
        t0 = time.perf_counter()
        traj = plan_move(self.robot, q0, q_goal, self.cycle_time, margin, mode,
                         self.line_max_distance)
        t1 = time.perf_counter()
        self.check(traj)
        self.planning_times.append((t1 - t0, time.perf_counter() - t1))
        return traj

    def move_to(self, q_goal, *, settle_cycles: int = 20, joint_tolerance: float = 1e-5,
                margin: float = 0.9, mode: str = "auto") -> JointTrajectory:
        """Plan (:meth:`plan`: a straight tool line near, a quintic far), check and stream
        (:meth:`stream`, ``settle_cycles`` and ``joint_tolerance`` as there) on drives
        already enabled; returns the trajectory (the streamed samples are in :attr:`record`).

        ``ValueError``, ``UnsafePath``, ``BranchChange`` are raised before anything is sent;
        ``DriveFault``, ``EmergencyStop``, ``FeedbackTimeout``, ``HeartbeatLost``,
        ``ArrivalError`` after stopping the arm. To move from rest, :meth:`drive_to`.
        """
        traj = self.plan(q_goal, margin=margin, mode=mode)
        return self.stream(traj, settle_cycles=settle_cycles, joint_tolerance=joint_tolerance)

    def plan_goal(self, goal, *, q_start=None, approach=None, margin: float = 0.9,
                  mode: str = "auto") -> MovePlan:
        """Solve ``goal`` ((3,) tool point or (4, 4) ``T_base_tool``, base frame, m) by IK
        once, from ``q_start`` (6,) (default: the reported joints), with ``approach`` as
        :meth:`Puma560.ik`; plan and check the path to it once (:meth:`plan`, ``margin`` and
        ``mode`` as there). Needs no bus when ``q_start`` is given (a simulated arm's known
        joints), so that a bad goal or an unsafe path is refused before anything is sent:
        ``InvalidGoal``, ``ForbiddenGoal``, ``Unreachable``, ``UnsafePath``, ``BranchChange``.
        """
        q0 = self.q_reported.copy() if q_start is None else np.asarray(q_start, float)
        ik = self.robot.ik(goal, q_current=q0, approach=approach)
        traj = self.plan(ik.q, q_start=q0, margin=margin, mode=mode)
        return MovePlan(np.array(goal, float), ik, traj, q0.copy())

    def drive_to(self, q_goal=None, *, trajectory: JointTrajectory | None = None,
                 margin: float = 0.9, mode: str = "auto", settle_cycles: int = 20,
                 joint_tolerance: float = 1e-5) -> JointTrajectory:
        """Bring the drives to rest, plan and check the path to ``q_goal`` (6,) (rad) from
        the joints they report (or take ``trajectory``, planned and checked already by
        :meth:`plan` from those joints: not planned nor checked again), then enable them
        and stream it (:meth:`stream`).

        Enabled drives fault (EMCY 0x8700) when no SYNC comes for their watchdog's second,
        and planning (the path, its collision check) can take that long on a loaded
        machine; quick-stopped or disabled, at rest, they are not watched. So the path is
        planned while they hold still and streamed unchanged.
        """
        self.stop()
        traj = self.plan(q_goal, margin=margin, mode=mode) if trajectory is None else trajectory
        self.enable()
        return self.stream(traj, settle_cycles=settle_cycles, joint_tolerance=joint_tolerance)

    def move_to_goal(self, goal=None, tolerance: float = 1e-4, *, plan: MovePlan | None = None,
                     approach=None, mode: str = "auto", target: int | str = "goal",
                     margin: float = 0.9) -> MoveReport:
        """The move-and-confirm: IK and path once, the move over CAN, arrival confirmed.

        The drives are brought to rest, ``goal`` solved and its path planned and checked
        once (:meth:`plan_goal`, unless ``plan`` was made already, e.g. before the bus
        opened), the drives enabled, the path streamed (:meth:`stream`: it must start at
        the reported joints), and the tool point of the reported joints compared with the
        goal's.

        Parameters
        ----------
        goal : array_like, shape (3,) or (4, 4), optional
            Tool point or ``T_base_tool`` (base frame, m); omitted with ``plan``.
        tolerance : float
            Largest arrival error (m) of the tool point.
        plan : MovePlan, optional
            The goal already solved and checked (:meth:`plan_goal` from the joints the arm
            is at); it is neither solved nor checked again.
        approach, mode, margin
            As :meth:`plan_goal`.
        target : int or str
            Label of the goal in messages and in the report.

        Returns
        -------
        MoveReport

        Raises
        ------
        InvalidGoal, ForbiddenGoal, Unreachable, UnsafePath, BranchChange
            Before anything moves.
        DriveFault, EmergencyStop, FeedbackTimeout, HeartbeatLost, ArrivalError
            After stopping the arm.
        """
        if tolerance <= 0:
            raise ValueError("tolerance must be positive (m)")
        self.stop()
        if plan is None:
            plan = self.plan_goal(goal, approach=approach, margin=margin, mode=mode)
        elif self._key(plan.trajectory) not in self._checked:
            self.check(plan.trajectory)  # planned by another commander or changed since
        t0 = self._t
        self.enable()
        self.stream(plan.trajectory)
        q = self.q_reported.copy()
        T = self.robot.fk(q)
        p_goal = plan.goal[:3, 3] if plan.goal.shape == (4, 4) else plan.goal
        err = float(np.linalg.norm(T[:3, 3] - p_goal))
        report = MoveReport(target, plan.goal, plan.ik, plan.trajectory, plan.q_start, q, T,
                            err, t0, self._t)
        if err > tolerance:
            self.stop()
            e = ArrivalError(f"{target}: the drives report the tool point "
                             f"{err * 1000:.3f} mm from the goal (> {tolerance * 1000} mm)")
            e.report = report
            raise e
        return report

    def stream(self, traj: JointTrajectory, *, settle_cycles: int = 20,
               joint_tolerance: float = 1e-5, start_tolerance: float = 1e-4
               ) -> JointTrajectory:
        """Stream a trajectory (one sample per cycle) and wait for the joints to settle.

        A trajectory not checked by :meth:`plan` / :meth:`check` (or changed since) is
        checked first; one sampled at another period than ``cycle_time``, faster than the
        velocity limits, or starting more than ``start_tolerance`` (rad) from the reported
        joints is refused. Nothing is sent when it is refused.

        Parameters
        ----------
        traj : JointTrajectory
        settle_cycles : int
            Cycles to wait at the end for the reported joints to settle.
        joint_tolerance : float
            Max |reported − goal| (rad) to call the move arrived.
        start_tolerance : float
            Max |first sample − reported joints| (rad).

        Returns
        -------
        JointTrajectory
            ``traj``.

        Raises
        ------
        UnsafePath
            Before anything is sent.
        DriveFault, EmergencyStop, FeedbackTimeout, HeartbeatLost, ArrivalError
            After stopping the arm. Any other exception during the move (``KeyboardInterrupt``,
            ``can.CanError``, one raised by ``on_cycle``) also stops the arm first.
        """
        q = np.asarray(traj.q, float)
        if q.ndim != 2 or q.shape[1] != 6 or len(q) < 1 or not np.all(np.isfinite(q)):
            raise ValueError("traj.q must be finite joints of shape (K, 6)")
        if len(q) > 1 and np.abs(np.diff(traj.t) - self.cycle_time).max() > 1e-9:
            raise ValueError(f"traj is not sampled at the cycle time {self.cycle_time} s; plan "
                             "it with dt = cycle_time")
        v = np.abs(np.diff(q, axis=0)).max(0, initial=0.0) / self.cycle_time
        if np.any(v > self.robot.velocity_limits * (1 + 1e-9)):
            j = int(np.argmax(v / self.robot.velocity_limits))
            raise UnsafePath(f"trajectory refused before moving: joint {j + 1} would move at "
                             f"{v[j]:.3f} rad/s > {self.robot.velocity_limits[j]} rad/s",
                             time=0.0, q=q[0].copy())
        start_err = float(np.abs(q[0] - self.q_reported).max())
        if start_err > start_tolerance:
            raise UnsafePath(f"trajectory refused before moving: it starts {start_err:.2e} rad "
                             f"from the reported joints (> {start_tolerance:.0e} rad); plan it "
                             "from the current joints", time=0.0, q=q[0].copy())
        if self._collision is None or not self._collision.matches(self.robot) \
                or self._key(traj) not in self._checked:
            self.check(traj)
        q_goal = q[-1]
        try:
            for k in range(1, len(q)):
                self.cycle(q[k], CW_ENABLE_OPERATION)
                self._check([], require_enabled=True)
            for _ in range(settle_cycles):
                if np.abs(self.q_reported - q_goal).max() <= joint_tolerance:
                    break
                self.cycle(q_goal, CW_ENABLE_OPERATION)
                self._check([], require_enabled=True)
            err = np.abs(self.q_reported - q_goal).max()
            if err > joint_tolerance:
                raise ArrivalError(f"joints settled {err:.2e} rad from the goal "
                                   f"(> {joint_tolerance:.1e} rad)")
        except BaseException:
            # Whatever interrupts the stream (a fault, Ctrl-C, a bus error, an on_cycle
            # hook, a log error) leaves the drives enabled and moving: stop them first.
            self.stop()
            raise
        return traj
