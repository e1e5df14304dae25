"""The demo's arm: the simulated Puma560 on its CAN bus, the commander driving it, and where
the arm really comes to rest (the simulator's joints off by the arm's repeatability, which
its encoders do not see).

Every move goes through the commander's move-and-confirm
(:meth:`guidance.DriveCommander.move_to_goal`: a goal solved by IK and its path planned and
checked once, while the drives hold still, or a :class:`guidance.MovePlan` made so already,
then streamed and confirmed from the reported joints) or its
:meth:`~guidance.DriveCommander.drive_to` for joint goals; :meth:`Arm.move` adds only the
simulated truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # Pinocchio and python-can wait until the registration stage needs them
    from guidance import DriveCommander, MovePlan, MoveReport, Puma560, SimulatedPuma560
    from rig.demo.spec import RobotSpec


@dataclass
class Arm:
    """The simulated Puma560 on its CAN bus and the commander driving it (stages 3 and 5).

    ``robot`` is the bare arm (flange, no tool) with the table's safe workspace;
    ``repeatability`` (rad, 1σ per joint) and ``rng`` draw where the arm really stops,
    ``q_true`` (6,) the joints where it stopped last (:meth:`settle`).
    """

    robot: Puma560
    sim: SimulatedPuma560
    cmd: DriveCommander | None
    repeatability: float = 0.0
    rng: object = None
    q_true: np.ndarray | None = None

    def move(self, goal=None, tolerance: float = 1e-4, *, plan: MovePlan | None = None,
             what: int | str = "goal", settle: bool = True) -> MoveReport:
        """The commander's move-and-confirm to ``goal`` ((3,) or (4, 4), base frame, m; IK
        and path once, ``"auto"`` mode) or along ``plan`` (solved and checked already:
        moved as it is), arrival within ``tolerance`` (m) from the reported joints, ``what``
        naming it; then, unless ``settle`` is false (a leg the arm moves on from), where
        the arm really came to rest (:meth:`settle`).

        ``BranchChange``, ``UnsafePath``, an unreachable goal: raised before anything moves;
        a failed arrival: ``ArrivalError`` after the arm is stopped."""
        r = self.cmd.move_to_goal(goal, tolerance, plan=plan, target=what)
        if settle:
            self.settle()
        return r

    def settle(self) -> np.ndarray:
        """The joints (6,) where the arm really stopped (also kept in :attr:`q_true`): the
        simulator's, off by the arm's repeatability that its encoders do not see."""
        sigma_q = self.repeatability
        self.q_true = self.sim.q.copy() + (self.rng.normal(0.0, sigma_q, 6) if sigma_q > 0
                                           else 0.0)
        return self.q_true


def connect_arm(robot_spec: RobotSpec, out: Path, rng) -> Arm:
    """Start the simulated drives, connect, configure and enable them; bus traffic goes to
    ``out/can.asc``; ``rng`` draws the arm's repeatability (``robot_spec.repeatability``) as
    it settles. On failure whatever was started is released before the error goes on."""
    from guidance import DriveCommander, Puma560, SimulatedPuma560
    from guidance.robot import SafeWorkspace

    robot = Puma560(safe_workspace=SafeWorkspace(z_min=robot_spec.table_height))
    cycle = robot_spec.cycle_time
    bus = dict(robot_spec.bus)
    sim_bus = None if bus.get("interface") == "virtual" and "channel" not in bus else bus
    arm = Arm(robot, SimulatedPuma560(robot, bus_config=sim_bus, cycle_time=cycle).start(), None,
              robot_spec.repeatability, rng)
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
