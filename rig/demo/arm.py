"""The demo's arm: the simulated Puma560 on its CAN bus, the commander driving it, and every
move the demo makes (plan while the drives hold still, stream, confirm from the reported
joints, settle within the arm's repeatability).

All of the demo's motion goes through :meth:`Arm.drive_to`, :meth:`Arm.move_checked` and
:meth:`Arm.settle`, here only, so that the stages and the closed loop
(:func:`rig.mission.loop.close_the_loop`, which takes the arm as it is given) move the arm
one way.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # Pinocchio and python-can wait until the registration stage needs them
    from guidance import DriveCommander, Puma560, SimulatedPuma560
    from rig.demo.spec import RobotSpec


@dataclass
class Arm:
    """The simulated Puma560 on its CAN bus and the commander driving it (stages 3 and 5).

    ``robot`` is the bare arm (flange, no tool) with the table's safe workspace.
    """

    robot: Puma560
    sim: SimulatedPuma560
    cmd: DriveCommander | None

    def drive_to(self, q_goal, mode: str = "auto"):
        """Plan (``mode`` as :meth:`guidance.DriveCommander.plan`) and check the move to
        ``q_goal`` (6,) (rad) while the drives hold still, then enable them and stream it;
        returns the ``JointTrajectory``.

        Enabled drives fault (EMCY 0x8700 SYNC_LOST) when no SYNC comes for their
        watchdog's second, and planning (IK, the path, its collision check) takes that long
        on a loaded machine; quick-stopped, at rest, they are not watched.  So, as
        ``guidance.guide`` plans before it enables, the path is checked before anything
        moves and streamed unchanged (``stream`` refuses one that does not start at the
        reported joints)."""
        self.cmd.stop()
        traj = self.cmd.plan(q_goal, mode=mode)
        self.cmd.enable()
        return self.cmd.stream(traj)

    def move_checked(self, tool_robot, goal, tol: float, what: str, mode: str = "auto"):
        """IK of ``tool_robot`` for ``goal`` ((3,) or (4, 4)) while the drives hold still,
        drive there (:meth:`drive_to` with ``mode``; a straight line refused for a branch
        change becomes a joint-space move), confirm from the reported joints within
        ``tol`` (m); returns ``(IKSolution, reached (3,), arrival error (m), trajectory
        kind)``."""
        from guidance import BranchChange

        p = np.asarray(goal, float)
        p = p[:3, 3] if p.shape == (4, 4) else p
        self.cmd.stop()
        ik = tool_robot.ik(goal, q_current=self.cmd.q_reported)
        try:
            traj = self.drive_to(ik.q, mode)
        except BranchChange:  # refused as it was planned, before anything moved
            if mode != "line":
                raise
            traj = self.drive_to(ik.q, "joint")
        reached = tool_robot.fk(self.cmd.q_reported)[:3, 3]
        arrival = float(np.linalg.norm(reached - p))
        if arrival > tol:
            raise RuntimeError(f"{what}: the drives report the tool tip {arrival * 1000:.3f} "
                               f"mm from the goal (> {tol * 1000} mm)")
        return ik, reached, arrival, traj.kind

    def settle(self, sigma_q: float, rng) -> np.ndarray:
        """The joints (6,) where the arm really stopped: the simulator's, off by the arm's
        repeatability (``sigma_q`` rad, 1σ per joint) that its encoders do not see."""
        return self.sim.q.copy() + (rng.normal(0.0, sigma_q, 6) if sigma_q > 0 else 0.0)


def connect_arm(robot_spec: RobotSpec, out: Path) -> Arm:
    """Start the simulated drives, connect, configure and enable them; bus traffic goes to
    ``out/can.asc``. On failure whatever was started is released before the error goes on."""
    from guidance import DriveCommander, Puma560, SimulatedPuma560
    from guidance.robot import SafeWorkspace

    robot = Puma560(safe_workspace=SafeWorkspace(z_min=robot_spec.table_height))
    cycle = robot_spec.cycle_time
    bus = dict(robot_spec.bus)
    sim_bus = None if bus.get("interface") == "virtual" and "channel" not in bus else bus
    arm = Arm(robot, SimulatedPuma560(robot, bus_config=sim_bus, cycle_time=cycle).start(), None)
    try:
        arm.cmd = DriveCommander(robot, arm.sim.bus_config, cycle_time=cycle,
                                 log_path=out / "can.asc")
        arm.cmd.connect()
        arm.cmd.configure()
        arm.cmd.enable()
    except BaseException:
        release_arm(arm)
        raise
    return arm


def release_arm(arm: Arm, stop: bool = True) -> None:
    """Quick-stop the arm (unless ``stop`` is false: it already holds still), close the bus
    and the simulator; each release on its own, so that one failing does not skip the rest."""
    try:
        if arm.cmd is not None:
            try:
                if stop:
                    arm.cmd.stop()
            finally:
                arm.cmd.close()
    finally:
        arm.sim.close()
