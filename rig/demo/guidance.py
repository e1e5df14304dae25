"""Stage 5 of the demo: each target is solved by IK and the arm driven to it over CAN;
arrival is confirmed from the drives' reported joints.  With the closed loop the tool
faces the rig, which sees the tool marker beside the target and the gap is closed
(:mod:`rig.mission.loop`); the tool paths between neighbouring targets are kept near the
straight segments (:mod:`guidance.route`).  Base frame; metres, radians, seconds."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from guidance.route import (
    PATH_TOLERANCE,
    open_loop_option,
    path_deviation_mm,
    straight_first,
)
from rig.io.atomic import write_image
from rig.mission.loop import close_the_loop, facing_goals, predicted_tip_sigma

if TYPE_CHECKING:
    from guidance import Puma560
    from rig.demo.arm import Arm
    from rig.demo.camera import TrueScene
    from rig.demo.spec import RobotSpec
    from rig.mission.loop import LoopSetup
    from rig.synth.scenario import Scenario


@dataclass
class Move:
    """Stage 5: one move of the tool tip to a target (base frame; m, rad, s).

    ``goal_base`` is where the rig put the target, ``reached_base`` where the drives' reported
    joints put the tool tip (after the last correction), ``true_base`` the target's true
    position; ``arrival_error`` is reached − goal (m), ``tool_tip_error_mm`` the true tool
    tip (the joints as they settled, see ``robot.repeatability``) − true target (mm), after
    the closed loop, ``open_loop_error_mm`` the same before it; ``corrections`` the moves the
    loop made, ``gaps_mm`` the gap it measured before each (and after the last),
    ``loop_status`` how it ended; ``q`` (6,) the reported joints; ``t_start``, ``t_end``
    simulator times; ``branch`` the IK branch; ``path`` the trajectory's kind of the last
    move (``"line"``: a straight tool line, ``"quintic"``: joint space, see
    ``guidance.trajectory.plan_move``); ``tool_tip_sigma_mm`` the predicted 1σ of the tip's
    error, open and closed loop (:mod:`rig.mission.accuracy`); ``path_deviation_mm`` how far
    the tool tip (FK of the reported joints) left the straight segment from where it was at
    ``t_start`` (the previous target) to ``reached_base``, every move to this target and
    its corrections included.
    """

    target: int
    goal_base: np.ndarray
    reached_base: np.ndarray
    true_base: np.ndarray
    q: np.ndarray
    ik_position_error: float
    arrival_error: float
    tool_tip_error_mm: float
    t_start: float
    t_end: float
    branch: str
    path: str = ""
    open_loop_error_mm: float = float("nan")
    corrections: int = 0
    gaps_mm: list = field(default_factory=list)
    loop_status: str = "off"
    tool_tip_sigma_mm: dict = field(default_factory=dict)
    path_deviation_mm: float = float("nan")


@dataclass
class Guidance:
    """Stage 5: the arm with its tool (``guidance.Puma560``), the moves in target order and
    the closed loop's observations (``loop_steps``: per target, one dict per observation
    with its ``t``, measured ``gap_base`` (m), ``tip_base``, ``target_base`` and
    ``images`` (left, right))."""

    tool_robot: Puma560
    moves: list[Move]
    loop_steps: dict = field(default_factory=dict)


#: The poses of the tool from which the loop tries to see its marker beside a target before
#: it settles for the open-loop move.
VIEWS_TRIED = 3


def _next_pose(arm: Arm, poses):
    """The next pose from :func:`guidance.route.straight_first` (``None`` when there is
    none, or no loop): the drives hold still meanwhile, as the planning takes longer than
    they wait for a SYNC (the next move enables them,
    :meth:`guidance.DriveCommander.move_to_goal`)."""
    if poses is None:
        return None
    arm.cmd.stop()
    return next(poses, None)


def guide_to_targets(robot_spec: RobotSpec, arm: Arm, scen: Scenario,
                     targets_base: dict[int, np.ndarray], loop: LoopSetup | None = None,
                     scene: TrueScene | None = None, progress: bool = False) -> Guidance:
    """Solve each target (base frame, m) by IK for the tool tip and drive the arm there over
    CAN; arrival is confirmed from the drives' reported joints (``robot_spec``'s
    ``arrival_tolerance``).  With a ``loop`` the tool faces the rig (:func:`facing_goals`)
    and the gap the rig measures (in the pairs the true rig takes of the ``scene``) is
    closed (:func:`close_the_loop`).  Each goal is solved once and its path checked once:
    the route's plans (:mod:`guidance.route`) are moved as they are.  Then the arm returns
    to its nominal pose and stops.  ``progress``: a tqdm bar of the targets.

    Long because it is the stage's one story per target: the pose, the route there, the
    moves, the loop, and the retries with another pose when the rig did not see both
    sheets."""
    from guidance import Puma560

    tool_robot = Puma560(tool=scen.T_flange_tool, safe_workspace=arm.robot.safe_workspace)
    arm.cmd.robot = tool_robot  # every move of this stage carries the tool
    camera = None if scene is None else (
        lambda k: (scene.render(k, tool_robot, arm.q_true), arm.sim.time))
    tol, sigma_q = robot_spec.arrival_tolerance, arm.repeatability
    moves, loop_steps = [], {}
    for k, p in tqdm(list(targets_base.items()), desc="guiding", unit="target",
                     disable=not progress):
        t_start = arm.sim.time
        truth = scen.T_base_targets[k][:3, 3]
        start = tool_robot.fk(arm.cmd.q_reported)[:3, 3]
        poses = None if loop is None else straight_first(
            facing_goals(loop, k, p, tool_robot, arm.cmd.q_reported), tool_robot,
            lambda: arm.cmd.q_reported, arm.cmd.cycle_time, arm.cmd.check, from_home=not moves)
        planned = _next_pose(arm, poses)
        status, steps, n = ("off" if loop is None else "no roll of the tool shows its "
                            "marker beside the target"), [], 0
        legs = None  # the target's point, solved and planned by the commander
        if moves and (planned is None or not planned[3] <= 1000 * PATH_TOLERANCE):
            # from a target no facing pose is a straight move away: the open-loop move
            # instead if it is straighter (the loop is worth tenths of a mm, a swing of
            # the arm leaves the segment by up to a metre)
            arm.cmd.stop()  # the drives hold still while it plans
            alt = open_loop_option(tool_robot, arm.cmd.q_reported, p, arm.cmd.cycle_time,
                                   arm.cmd.check)
            if alt is not None and (planned is None or alt[1] < planned[3]):
                legs = alt[0]
                if planned is not None:
                    planned, status = None, ("no pose a straight move away shows the tool's "
                                             "marker beside the target")
        for view in range(1, VIEWS_TRIED + 1):
            if planned is not None:
                legs = planned[2]
            # straight tool lines between neighbouring targets (straight_first or
            # open_loop_option planned and checked them), a joint-space quintic for a far
            # first move; the arm comes to rest after the last
            if legs is None:
                r = arm.move(p, tol, what=f"target {k}")
            for i, plan in enumerate(legs or ()):
                r = arm.move(plan=plan, tolerance=tol, what=f"target {k}",
                             settle=i == len(legs) - 1)
            open_err = 1000 * float(np.linalg.norm(tool_robot.fk(arm.q_true)[:3, 3] - truth))
            if planned is None:
                break
            seen, status, n, last = close_the_loop(loop, arm, camera, k, r.goal, tol, sigma_q)
            steps += seen
            if last is not None:
                r = last
            if "gap_base" in seen[0] or view == VIEWS_TRIED:
                break
            # the planner's judgement (no ground truth) was wrong for this pose, e.g. the
            # marker's stalk hid the target: the next pose it would accept, if a straight
            # move (the tip held on the target) gets there; one on another IK branch
            # would swing the arm about the target (by up to a metre), so then the
            # open-loop move stands
            nxt = _next_pose(arm, poses)
            if nxt is None or not nxt[3] <= 1000 * PATH_TOLERANCE:
                break
            planned = nxt
        if steps:
            loop_steps[k] = steps
            if view > 1 and "gap_base" in steps[-1]:
                status += (f" (from the tool's pose {view}: the rig did not see both sheets "
                           "from the earlier ones)")
        gaps = [1000 * float(np.linalg.norm(s["gap_base"])) for s in steps if "gap_base" in s]
        reached = r.T_reached[:3, 3]
        m = Move(k, p, reached, truth, arm.cmd.q_reported.copy(), r.ik_position_error,
                 r.arrival_error, 1000 * float(np.linalg.norm(tool_robot.fk(arm.q_true)[:3, 3]
                                                              - truth)),
                 t_start, arm.sim.time, r.branch, r.trajectory.kind, open_loop_error_mm=open_err,
                 corrections=n, gaps_mm=gaps, loop_status=status,
                 path_deviation_mm=path_deviation_mm(tool_robot, arm.cmd.record.t,
                                                     arm.cmd.record.q_reported, t_start,
                                                     arm.sim.time, start, reached),
                 tool_tip_sigma_mm=predicted_tip_sigma(loop, k, tool_robot, arm.cmd.q_reported,
                                                       sigma_q, steps[-1] if steps else None))
        moves.append(m)
    arm.cmd.drive_to(arm.robot.qn)
    arm.cmd.stop()
    return Guidance(tool_robot, moves, loop_steps)


def write_loop_images(out: Path, guided: Guidance) -> None:
    """The closed loop's views: ``out/closed_loop/{left,right}/T_I.png`` (target T,
    observation I)."""
    for k, steps in guided.loop_steps.items():
        for i, step in enumerate(steps):
            for side, im in zip(("left", "right"), step["images"], strict=True):
                (out / "closed_loop" / side).mkdir(parents=True, exist_ok=True)
                write_image(out / "closed_loop" / side / f"{k}_{i}.png", im)

