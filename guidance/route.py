"""Routes of the tool tip that stay near the straight segment between two places.

A move between neighbouring goals should keep the tool tip within a few centimetres of the
straight segment between them.  A straight tool line does (within 1 mm); a joint-space
quintic between IK solutions on different branches (a wrist flip, the shoulder turned back)
or across a singularity or a joint limit can swing the tip a metre away.  These functions
choose, for a robot (:class:`guidance.Puma560` with its tool) at joints ``q0``, the legs of
a move that stays near the segment, measure how far each candidate leaves it, and order
candidate goals by that.  Paths are checked with a ``check(traj)`` that raises
:class:`guidance.UnsafePath` (e.g. :meth:`guidance.DriveCommander.check`, the collision
capsules and the safe workspace).

Base frame; metres, radians, seconds; deviations in mm.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np
import pinocchio as pin

from guidance.errors import BranchChange, ForbiddenGoal, Unreachable, UnsafePath
from guidance.reports import MovePlan
from guidance.trajectory import plan_move

#: How far (m) the planned tool tip may leave the straight segment of a move from one
#: goal to the next (or between poses at one goal) for the move to count as straight.
#: Neighbouring targets allow 5 cm; a straight tool line keeps within 1 mm, so 1 cm tells
#: a line from a swing of the arm with room to spare.
PATH_TOLERANCE = 0.01

#: Turns (rotation vectors in the tool frame, rad) of the tool's orientation that
#: :func:`open_loop_option` tries when neither the kept nor the IK's orientation gives a
#: straight move: turned about its tip first, the tool may then move along the segment
#: where the kept orientation runs the wrist into its singularity or the elbow into its
#: limit (near the arm's base with the tool facing away, a few of these turns do where
#: neither of the first two does).
OPEN_LOOP_TURNS = tuple(np.deg2rad(a) * np.eye(3)[axis] for a in (30, -30, 60, -60, 90, -90)
                        for axis in range(3))


def segment_deviation_mm(P: np.ndarray, a, b) -> float:
    """The largest distance (mm) of the points ``P`` (N, 3) from the segment ``a``–``b``
    (3,) (m)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    s = np.clip((P - a) @ d / max(float(d @ d), 1e-18), 0.0, 1.0)
    return 1000 * float(np.linalg.norm(P - a - s[:, None] * d, axis=1).max(initial=0.0))


def line_or_none(robot, dt: float, q0, q1):
    """The straight tool line from ``q0`` to ``q1`` (6,) (:func:`guidance.trajectory.
    plan_move`, ``mode="line"``), None when the arm cannot follow it."""
    try:
        return plan_move(robot, q0, q1, dt, mode="line")
    except (BranchChange, UnsafePath):
        return None


def path_option(robot, q0, T_goal, dt: float, ik=None):
    """How the tool gets from joints ``q0`` (6,) to ``T_goal`` (4, 4) along the straight
    segment between the tips, if it can: ``(IKSolution, plans, deviation (mm))``, ``plans``
    the :class:`~guidance.reports.MovePlan` of each move to make in turn (each from the
    joints the one before ends at, the first from ``q0``), ``dt`` the trajectories' sample
    period (s); ``ik`` the IK of ``T_goal`` already solved from ``q0`` (not solved again).

    One straight tool line; else two, one turning the tool about its tip and one moving it
    with its orientation fixed, in either order (a line that turns and moves at once can
    run into a joint limit: an elbow folded to its limit by a pose facing the rig); else a
    joint-space quintic, ``deviation`` how far its tip leaves the segment.  None when
    ``T_goal`` is out of reach.  The paths are not yet checked for collisions
    (:func:`collision_free`); once they are, the plans are moved as they are
    (:meth:`guidance.DriveCommander.move_to_goal` with ``plan``: not solved nor checked
    again)."""
    q0 = np.array(q0, float)
    T0 = robot.fk(q0)
    if ik is None:
        try:
            ik = robot.ik(T_goal, q_current=q0)
        except (Unreachable, ForbiddenGoal):
            return None

    def dev(plans):
        P = np.vstack([robot.fk_batch(m.trajectory.q)[:, :3, 3] for m in plans])
        return segment_deviation_mm(P, T0[:3, 3], T_goal[:3, 3])

    line = line_or_none(robot, dt, q0, ik.q)
    if line is not None:
        plans = [MovePlan(T_goal, ik, line, q0)]
        return ik, plans, dev(plans)
    for R, t in ((T0[:3, :3], T_goal[:3, 3]), (T_goal[:3, :3], T0[:3, 3])):
        V = np.eye(4)
        V[:3, :3], V[:3, 3] = R, t
        try:
            ik_v = robot.ik(V, q_current=q0)
            ik_g = robot.ik(T_goal, q_current=ik_v.q)
        except (Unreachable, ForbiddenGoal):
            continue
        first = line_or_none(robot, dt, q0, ik_v.q)
        second = None if first is None else line_or_none(robot, dt, ik_v.q, ik_g.q)
        if second is not None:
            plans = [MovePlan(V, ik_v, first, q0), MovePlan(T_goal, ik_g, second, ik_v.q.copy())]
            return ik_g, plans, dev(plans)
    plans = [MovePlan(T_goal, ik, plan_move(robot, q0, ik.q, dt, mode="joint"), q0)]
    return ik, plans, dev(plans)


def collision_free(check: Callable, plans) -> bool:
    """Whether ``check`` (raises ``UnsafePath``) passes the trajectory of every
    :class:`~guidance.reports.MovePlan` of ``plans``."""
    try:
        for m in plans:
            check(m.trajectory)
    except UnsafePath:
        return False
    return True


def replanned(robot, plans, q0, dt: float, check: Callable) -> list:
    """The moves of ``plans`` made again from joints ``q0`` (6,) (the arm moved since they
    were planned): each goal solved from where the one before ends, a straight tool line
    again a line (a joint-space move where the line would change branch), a quintic a
    quintic; each path passes ``check`` (else its ``UnsafePath``)."""
    out, q = [], np.array(q0, float)
    for m in plans:
        ik = robot.ik(m.goal, q_current=q)
        try:
            traj = plan_move(robot, q, ik.q, dt,
                             mode="line" if m.trajectory.kind == "line" else "joint")
        except BranchChange:
            traj = plan_move(robot, q, ik.q, dt, mode="joint")
        check(traj)
        out.append(MovePlan(m.goal, ik, traj, q))
        q = ik.q.copy()
    return out


def straight_first(poses: Iterable, robot, joints: Callable[[], np.ndarray], dt: float,
                   check: Callable, from_home: bool) -> Iterator:
    """``(T_base_tool, IKSolution, plans, deviation_mm)`` for each ``(T_base_tool,
    IKSolution, q_from)`` of ``poses`` (the IK solved from joints ``q_from``, reused while
    the arm is still there) whose path from ``joints()`` (the arm's joints when the pose is
    drawn; :func:`path_option`) passes ``check``, reordered: those whose tool tip stays
    within :data:`PATH_TOLERANCE` of the straight segment as they come, then the others,
    least deviation first.  The ``plans`` (:class:`~guidance.reports.MovePlan`) start at
    ``joints()`` as each is drawn and have passed ``check``: they are moved as they are.

    The best pose for another reason (e.g. facing a camera) may lie on another IK branch
    than the arm's, or its line may cross a singularity or a joint limit: its joint-space
    quintic can leave the segment by a metre, so the straight ones go first.  The first
    pose (``from_home``: the arm at its nominal pose, not at a neighbouring goal) is taken
    as it comes (one move, ``"auto"``: a line when near, else a quintic; deviation NaN;
    its ``check`` raises)."""
    later = []
    for T_goal, ik, q_from in poses:
        q0 = joints()
        if not np.array_equal(q0, q_from):
            ik = None
        if from_home:
            from_home = False
            if ik is None:
                ik = robot.ik(T_goal, q_current=q0)
            traj = plan_move(robot, q0, ik.q, dt, mode="auto")
            check(traj)
            yield T_goal, ik, [MovePlan(T_goal, ik, traj, q0)], float("nan")
            continue
        opt = path_option(robot, q0, T_goal, dt, ik)
        if opt is None:
            continue
        if opt[2] <= 1000 * PATH_TOLERANCE:
            if collision_free(check, opt[1]):
                yield T_goal, *opt
        else:
            later.append((T_goal, q0, opt))
    # from where the arm is now (it may have moved since they were drawn)
    q0 = joints()
    opts = [(T, o if np.array_equal(q, q0) else path_option(robot, q0, T, dt))
            for T, q, o in later]
    for T_goal, opt in sorted(((T, o) for T, o in opts if o is not None),
                              key=lambda c: c[1][2]):
        if collision_free(check, opt[1]):
            plans = opt[1]
            q = joints()
            if not np.array_equal(q, q0):  # the arm moved since these were weighed
                plans = replanned(robot, plans, q, dt, check)
            yield T_goal, opt[0], plans, opt[2]


def open_loop_option(robot, q, p, dt: float, check: Callable):
    """``(plans, deviation_mm)`` (:func:`path_option`) of the tool tip's move from joints
    ``q`` (6,) to ``p`` (3,) (base frame, m), the tool's orientation kept, else the one of
    the tool-point IK nearest the joints (an elbow at its limit may not keep it), else the
    kept one turned by :data:`OPEN_LOOP_TURNS`: the first within :data:`PATH_TOLERANCE` of
    the straight segment, else the one that leaves it least; its path passes ``check``.
    None when none does."""
    kept = robot.fk(q)
    kept[:3, 3] = p

    def cands():
        yield kept
        try:
            yield robot.fk(robot.ik(p, q_current=q).q)
        except (Unreachable, ForbiddenGoal):
            pass
        for rvec in OPEN_LOOP_TURNS:
            T = kept.copy()
            T[:3, :3] = kept[:3, :3] @ pin.exp3(rvec)
            yield T

    best = None
    for T in cands():
        o = path_option(robot, q, T, dt)
        if o is None or (best is not None and o[2] >= best[1]):
            continue
        if collision_free(check, o[1]):
            best = (o[1], o[2])
            if o[2] <= 1000 * PATH_TOLERANCE:
                break
    return best


def path_deviation_mm(robot, t, q, t0: float, t1: float, a, b) -> float:
    """The largest distance (mm) of the tool tip (FK of the joints ``q`` (N, 6) the drives
    reported at bus times ``t`` (N,), s, those in ``(t0, t1]``) from the segment ``a``–``b``
    (base frame, m)."""
    t = np.asarray(t, float)
    on = (t > t0 + 1e-9) & (t <= t1 + 1e-9)
    if not on.any():
        return 0.0
    q = np.asarray(q, float).reshape(-1, 6)[on]
    return segment_deviation_mm(robot.fk_batch(q)[:, :3, 3], a, b)
