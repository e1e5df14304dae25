"""Joint trajectories within velocity and acceleration limits.

Two kinds, one type (:class:`JointTrajectory`):

- ``plan_quintic``: a synchronized joint-space quintic, for long moves between far poses;
- ``plan_cartesian_line``: the tool frame on a straight line (position linear, orientation
  along the geodesic), IK per waypoint on the starting branch, time-parametrized by a
  quintic time scaling within the joint limits, for moves near targets.

``plan_move`` chooses: a line when the tool point travels at most ``line_max_distance``
(default :data:`LINE_MAX_DISTANCE`, 0.5 m: any two targets of a work cell's region),
a quintic otherwise or when the line cannot be followed on one branch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.interpolate import CubicSpline

from guidance.closed_form_ik import branch_signs
from guidance.errors import BranchChange, ForbiddenGoal, Unreachable, UnsafePath

__all__ = ["JointTrajectory", "LINE_MAX_DISTANCE", "plan_cartesian_line", "plan_move",
           "plan_quintic"]

#: Tool travel (m) up to which :func:`plan_move` plans a straight line.
LINE_MAX_DISTANCE = 0.5

# Peak |s'| and |s''| of s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ ∈ [0, 1].
_PEAK_V = 15.0 / 8.0
_PEAK_A = 10.0 / np.sqrt(3.0)


@dataclass
class JointTrajectory:
    """A sampled joint trajectory.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Sample times (s), ``t[0] = 0``, step ``dt``.
    q, qd, qdd : ndarray, shape (K, 6)
        Position (rad), velocity (rad/s) and acceleration (rad/s²).
    duration : float
    kind : str
        ``"quintic"`` (joint space) or ``"line"`` (straight tool line).
    note : str
        Why a line was not planned, when :func:`plan_move` fell back to a quintic.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    duration: float
    kind: str = "quintic"
    note: str = ""


def plan_quintic(q0, q1, v_max, a_max, dt: float, margin: float = 0.9) -> JointTrajectory:
    """Rest-to-rest quintic from ``q0`` to ``q1``, all joints synchronized.

    The duration is the smallest multiple of ``dt`` for which every joint stays within
    ``margin`` times its velocity and acceleration limit.

    Parameters
    ----------
    q0, q1 : array_like, shape (6,)
        Start and goal joints (rad).
    v_max, a_max : array_like, shape (6,)
        Joint velocity (rad/s) and acceleration (rad/s²) limits.
    dt : float
        Sample period (s).
    margin : float
        Fraction of the limits to plan for, in (0, 1].

    Returns
    -------
    JointTrajectory
    """
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    v_max, a_max = np.asarray(v_max, float), np.asarray(a_max, float)
    if not (q0.shape == q1.shape == v_max.shape == a_max.shape == (6,)):
        raise ValueError("q0, q1, v_max and a_max must all have shape (6,)")
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(q1))):
        raise ValueError("q0 and q1 must be finite")
    if np.any(v_max <= 0) or np.any(a_max <= 0):
        raise ValueError("v_max and a_max must be positive")
    if not 0 < margin <= 1 or dt <= 0:
        raise ValueError("margin must be in (0, 1] and dt positive")
    dq = q1 - q0
    T = max(np.max(_PEAK_V * np.abs(dq) / (margin * v_max)),
            np.max(np.sqrt(_PEAK_A * np.abs(dq) / (margin * a_max))), dt)
    K = int(np.ceil(T / dt - 1e-9))
    T = K * dt
    t = np.arange(K + 1) * dt
    tau = t / T
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    sd = 30 * tau**2 * (1 - tau) ** 2 / T
    sdd = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
    q = q0 + s[:, None] * dq
    q[-1] = q1
    return JointTrajectory(t, q, sd[:, None] * dq, sdd[:, None] * dq, T)


def _line_poses(robot, q0, q1, step: float, step_rot: float) -> np.ndarray:
    """Tool poses (N + 1, 4, 4) from fk(q0) to fk(q1): position linear, rotation geodesic."""
    T0, T1 = robot.fk(q0), robot.fk(q1)
    p0, p1 = T0[:3, 3], T1[:3, 3]
    w = pin.log3(T0[:3, :3].T @ T1[:3, :3])  # rotation T0 -> T1 in the tool frame
    n = int(max(np.ceil(np.linalg.norm(p1 - p0) / step),
                np.ceil(np.linalg.norm(w) / step_rot), 1))
    s = np.arange(n + 1) / n
    G = np.repeat(np.eye(4)[None], n + 1, 0)
    G[:, :3, :3] = [T0[:3, :3] @ pin.exp3(si * w) for si in s]
    G[:, :3, 3] = p0 + s[:, None] * (p1 - p0)
    G[0], G[-1] = T0, T1
    return G


def _continuous(Q: np.ndarray, signs0: np.ndarray, max_jump: float = 0.1) -> int:
    """Index of the first waypoint off the branch ``signs0`` or after a jump, else -1."""
    bad = np.any(branch_signs(Q) != signs0, axis=1)
    bad[1:] |= np.abs(np.diff(Q, axis=0)).max(1) > max_jump
    return int(np.argmax(bad)) if bad.any() else -1


def _line_waypoints(robot, q0, q1, step: float, step_rot: float):
    """Joints (N, 6) of the tool frame on the line fk(q0) → fk(q1), on q0's branch.

    All waypoints are first solved at once (:meth:`Puma560.ik_batch`, nearest to ``q0``);
    when that is not one continuous branch, they are solved one by one from the previous
    waypoint, which is the definitive answer. Raises :class:`BranchChange` where IK leaves
    the branch, jumps (> 0.1 rad), or ends elsewhere than ``q1``, and :class:`UnsafePath`
    where a waypoint leaves the safe workspace.
    """
    G = _line_poses(robot, q0, q1, step, step_rot)
    n = len(G) - 1
    signs0 = branch_signs(q0)
    batch = robot.ik_batch(G, q_current=q0)
    Q = batch.q
    Q[0] = q0
    if not (batch.success[1:].all() and _continuous(Q, signs0) < 0):
        for k in range(1, n + 1):
            try:
                Q[k] = robot.ik(G[k], q_current=Q[k - 1]).q
            except ForbiddenGoal as e:
                raise UnsafePath(f"straight line refused: its waypoint at {100 * k / n:.1f} % "
                                 f"{np.round(G[k, :3, 3], 4).tolist()} is {e.reason}",
                                 q=Q[k - 1].copy(), bodies=("tool point", "safe workspace"),
                                 reason=e.reason) from e
            except Unreachable as e:
                raise BranchChange(f"straight line refused: no IK solution at "
                                   f"{100 * k / n:.1f} % of the line ({e})", fraction=k / n,
                                   q=Q[k - 1].copy()) from e
            if _continuous(Q[k - 1:k + 1], signs0) >= 0:
                raise BranchChange(
                    f"straight line refused: at {100 * k / n:.1f} % of the line the IK leaves "
                    f"the starting branch (signs {branch_signs(Q[k]).tolist()} vs "
                    f"{signs0.tolist()}, joint step {np.abs(Q[k] - Q[k - 1]).max():.3f} "
                    "rad); plan a joint-space move", fraction=k / n, q=Q[k - 1].copy())
    if np.abs(Q[-1] - q1).max() > 1e-6:
        raise BranchChange("straight line refused: it ends on another IK solution of the goal "
                           f"pose than q1 (max difference {np.abs(Q[-1] - q1).max():.3f} rad)",
                           fraction=1.0, q=Q[-1].copy())
    Q[-1] = q1
    return Q


def plan_cartesian_line(robot, q0, q1, dt: float, margin: float = 0.9, step: float = 0.002,
                        step_rot: float = 0.01) -> JointTrajectory:
    """Rest-to-rest straight line of the tool frame from ``fk(q0)`` to ``fk(q1)``.

    The tool point moves on the segment, the orientation on the geodesic between the two
    rotations (``R0 exp(s log(R0ᵀ R1))``); IK of every waypoint (``step`` m, ``step_rot``
    rad apart) starts from the previous one (:meth:`Puma560.ik` returns the nearest
    solution), and must stay on the branch of ``q0`` (:func:`guidance.closed_form_ik.branch_signs`)
    with no joint jump (> 0.1 rad between waypoints) and end at ``q1``. The joints are a
    cubic spline over the path parameter s ∈ [0, 1] through the waypoints, driven by the
    quintic time scaling s(t) = 10τ³ − 15τ⁴ + 6τ⁵; the duration is the smallest multiple of
    ``dt`` for which ``max|q'(s)| ṡ_max <= margin v_max`` and
    ``max|q''(s)| ṡ_max² + max|q'(s)| s̈_max <= margin a_max`` for every joint.

    Parameters
    ----------
    robot : Puma560
        Model, tool, safe workspace (every waypoint is checked against it) and limits.
    q0, q1 : array_like, shape (6,)
        Start and goal joints (rad), on the same branch.
    dt : float
        Sample period (s).
    margin : float
        Fraction of the velocity / acceleration limits to plan for, in (0, 1].
    step, step_rot : float
        Waypoint spacing (m, rad).

    Returns
    -------
    JointTrajectory
        ``kind = "line"``.

    Raises
    ------
    BranchChange
        The line would leave the branch of ``q0`` (a singularity on the way, a waypoint
        out of reach) or ends on another solution than ``q1``.
    UnsafePath
        A waypoint of the tool point leaves the safe workspace.
    """
    q0, q1 = np.array(q0, float), np.array(q1, float)
    if q0.shape != (6,) or q1.shape != (6,) or not np.all(np.isfinite(np.r_[q0, q1])):
        raise ValueError("q0 and q1 must be 6 finite joint angles (rad)")
    if not 0 < margin <= 1 or dt <= 0:
        raise ValueError("margin must be in (0, 1] and dt positive")
    Q = _line_waypoints(robot, q0, q1, step, step_rot)
    s_k = np.linspace(0.0, 1.0, len(Q))
    spline = CubicSpline(s_k, Q, axis=0)
    s_dense = np.linspace(0.0, 1.0, 4 * len(Q))
    V = np.abs(spline(s_dense, 1)).max(0)  # max |q'(s)| per joint
    Acc = np.abs(spline(s_dense, 2)).max(0)  # max |q''(s)|
    v_lim, a_lim = margin * robot.velocity_limits, margin * robot.acceleration_limits
    T = max(np.max(_PEAK_V * V / v_lim),
            np.sqrt(np.max((Acc * _PEAK_V**2 + V * _PEAK_A) / a_lim)), dt)
    K = int(np.ceil(T / dt - 1e-9))
    T = K * dt
    tau = np.arange(K + 1) * dt / T
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    sd = 30 * tau**2 * (1 - tau) ** 2 / T
    sdd = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
    q, dq, ddq = spline(s), spline(s, 1), spline(s, 2)
    q[0], q[-1] = q0, q1
    return JointTrajectory(np.arange(K + 1) * dt, q, dq * sd[:, None],
                           ddq * sd[:, None] ** 2 + dq * sdd[:, None], T, kind="line")


def plan_move(robot, q0, q1, dt: float, margin: float = 0.9, mode: str = "auto",
              line_max_distance: float = LINE_MAX_DISTANCE) -> JointTrajectory:
    """The trajectory of a move from ``q0`` to ``q1``: a straight tool line or a quintic.

    Parameters
    ----------
    robot : Puma560
    q0, q1 : array_like, shape (6,)
        Start and goal joints (rad).
    dt : float
        Sample period (s).
    margin : float
        Fraction of the joint limits to plan for.
    mode : {"auto", "line", "joint"}
        ``"auto"``: a line (:func:`plan_cartesian_line`) when the tool point travels at
        most ``line_max_distance`` (m), else, or when the line is refused
        (:class:`BranchChange`, :class:`UnsafePath`; the reason goes to ``note``), a
        joint-space quintic (:func:`plan_quintic`). ``"line"``: the line or its error.
        ``"joint"``: the quintic.
    line_max_distance : float
        Threshold of ``"auto"`` (m).

    Returns
    -------
    JointTrajectory
        Not yet checked for collisions (:func:`guidance.collision.check_path` does that).
    """
    if mode not in ("auto", "line", "joint"):
        raise ValueError(f"mode must be 'auto', 'line' or 'joint', got {mode!r}")
    note = ""
    if mode == "line":
        return plan_cartesian_line(robot, q0, q1, dt, margin)
    if mode == "auto":
        travel = float(np.linalg.norm(robot.fk(q1)[:3, 3] - robot.fk(q0)[:3, 3]))
        if travel <= line_max_distance:
            try:
                return plan_cartesian_line(robot, q0, q1, dt, margin)
            except (BranchChange, UnsafePath) as e:
                note = str(e)
        else:
            note = f"tool travel {travel:.3f} m > line_max_distance {line_max_distance} m"
    traj = plan_quintic(q0, q1, robot.velocity_limits, robot.acceleration_limits, dt, margin)
    traj.note = note
    return traj
