"""The Puma560 model (Pinocchio, from ``configs/puma560.urdf``): FK, Jacobian and IK.

Inverse kinematics
------------------
Full-pose goals are solved by the closed form of Paul & Zhang (1986,
:mod:`guidance.closed_form_ik`) on the wrist centre (shoulder × elbow × wrist flip, 8
branches), every branch checked by forward kinematics,
wrapped by 2π into the joint limits and, where the closed form is not exact to the tolerance,
polished by damped least squares (Levenberg–Marquardt) in Pinocchio with
``computeFrameJacobian``, ``log6`` and ``Jlog6``. Among the valid solutions, the one nearest
to the current joint state is returned.

Position goals (a point for the tool tip, orientation free or the tool z-axis constrained to
an approach direction) are seeded by the closed form with the current tool orientation (or
the nearest orientation with the requested approach) and by the current joint state, then
polished on the 3 (or 6, with the approach) residuals.

Singularities are handled explicitly: a wrist centre on the shoulder cylinder ``r_xy = d3``
collapses the two shoulder branches into one (``x = 0``), and ``θ5 ≈ 0`` leaves only
``θ4 + θ6`` determined; ``θ4`` is then kept at its current value.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from guidance.closed_form_ik import (
    branch_name,
    branch_signs,
    closed_form_ik,
    closed_form_one,
    rotation_angle,
    wrap_nearest,
    wrist_workspace_distance,
)
from guidance.dh import NAMED_POSES, Q_MAX, Q_MIN, D, dh_fk
from guidance.errors import ForbiddenGoal, InvalidGoal, Unreachable
from guidance.paths import config_path
from guidance.urdf_robot import UrdfRobot

__all__ = ["Puma560", "IKSolution", "IKBatchSolution", "SafeWorkspace", "DEFAULT_URDF",
           "RIGID_TOLERANCE"]

DEFAULT_URDF = config_path("puma560.urdf")

#: Largest ``max |RᵀR − I|`` of an accepted goal or tool rotation (as calibration.poses).
RIGID_TOLERANCE = 1e-6
_I3 = np.eye(3)


@dataclass(frozen=True)
class SafeWorkspace:
    """Where goals may lie, in the base frame (m).

    Parameters
    ----------
    z_min : float
        Height of the table top: goals below are forbidden.
    pedestal_radius, pedestal_height : float
        Keep-out cylinder about the base z-axis, from the floor to ``pedestal_height``.
    box_min, box_max : array_like, shape (3,), optional
        An optional axis-aligned box that goals must lie in.
    """

    z_min: float = 0.0
    pedestal_radius: float = 0.2
    pedestal_height: float = 0.6
    box_min: tuple | None = None
    box_max: tuple | None = None

    def violation(self, p: np.ndarray) -> str:
        """Why point ``p`` (3,) is forbidden, or ``""`` when it is allowed."""
        if p[2] < self.z_min:
            return f"below the table (z = {p[2]:.4f} m < z_min = {self.z_min:.4f} m)"
        r = float(np.hypot(p[0], p[1]))
        if r < self.pedestal_radius and p[2] < self.pedestal_height:
            return (
                f"inside the pedestal keep-out (r = {r:.4f} m < {self.pedestal_radius} m, "
                f"z = {p[2]:.4f} m < {self.pedestal_height} m)"
            )
        if self.box_min is not None and np.any(p < np.asarray(self.box_min)):
            return f"outside the work box (below box_min = {tuple(self.box_min)})"
        if self.box_max is not None and np.any(p > np.asarray(self.box_max)):
            return f"outside the work box (above box_max = {tuple(self.box_max)})"
        return ""


@dataclass
class IKSolution:
    """Result of :meth:`Puma560.ik`.

    Attributes
    ----------
    q : ndarray, shape (6,)
        Joint angles (rad), within the joint limits.
    position_error : float
        Distance (m) of the tool point to the goal point.
    rotation_error : float
        Angle (rad) between the reached and the goal orientation; for approach goals the
        angle between the tool z-axis and the approach; ``nan`` for free orientation.
    iterations : int
        Polishing iterations spent (0 when the closed form was exact).
    branch : str
        Configuration of ``q``, computed from ``q`` itself: ``front|back`` (wrist centre in
        front of / behind the shoulder axis), ``up|down`` (elbow), ``flip|noflip`` (sign of
        θ5).
    kind : str
        ``"pose"``, ``"position"`` or ``"approach"``.
    n_solutions : int
        Number of distinct valid solutions found (the returned one is nearest ``q_current``).
    """

    q: np.ndarray
    position_error: float
    rotation_error: float
    iterations: int
    branch: str
    kind: str = "pose"
    n_solutions: int = 1
    success: bool = True


@dataclass
class IKBatchSolution:
    """Result of :meth:`Puma560.ik_batch` (N goals; failed goals have ``success`` False).

    Attributes
    ----------
    q : ndarray, shape (N, 6)
        Joint angles (rad), ``nan`` rows where ``success`` is False.
    position_error, rotation_error : ndarray, shape (N,)
        As in :class:`IKSolution` (``inf`` where unsolved).
    success : ndarray of bool, shape (N,)
    iterations : ndarray of int, shape (N,)
    branch_signs : ndarray of int, shape (N, 3)
        Signs (shoulder, elbow, wrist) of the solutions (:func:`branch_signs`; the name of a
        row, as :attr:`IKSolution.branch`, is :func:`branch_name`).
    distance : ndarray, shape (N,)
        Distance (m) to the workspace of the unreachable goals (0 where reachable).
    """

    q: np.ndarray
    position_error: np.ndarray
    rotation_error: np.ndarray
    success: np.ndarray
    iterations: np.ndarray
    branch_signs: np.ndarray
    distance: np.ndarray = field(default_factory=lambda: np.zeros(0))


# --------------------------------------------------------------------------- helpers
def _as_transform(T, name: str) -> np.ndarray:
    """``T`` (4, 4) if it is a rigid transform, else :class:`InvalidGoal`.

    The rule and tolerance of ``calibration.poses.check_transform`` (which guidance may not
    import): finite, last row exactly (0, 0, 0, 1), ``max |RᵀR − I| ≤`` :data:`RIGID_TOLERANCE`
    and det R > 0. ``tests/test_transform_rule.py`` asserts that the two give the same
    verdicts.
    """
    try:
        T = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        raise InvalidGoal(f"{name} is not a 4x4 array of numbers") from None
    if T.shape != (4, 4):
        raise InvalidGoal(f"{name} must be a 4x4 homogeneous transform, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise InvalidGoal(f"{name} contains NaN or inf; pass a finite transform")
    if T[3, 0] != 0.0 or T[3, 1] != 0.0 or T[3, 2] != 0.0 or T[3, 3] != 1.0:
        raise InvalidGoal(f"{name} last row is {T[3].tolist()}, not (0, 0, 0, 1)")
    R = T[:3, :3]
    r0, r1, r2 = R.tolist()  # det by hand: np.linalg.det costs more than the rest here
    det = (r0[0] * (r1[1] * r2[2] - r1[2] * r2[1]) - r0[1] * (r1[0] * r2[2] - r1[2] * r2[0])
           + r0[2] * (r1[0] * r2[1] - r1[1] * r2[0]))
    err = float(np.abs(R.T @ R - _I3).max())
    if err > RIGID_TOLERANCE or det <= 0:
        what = ("a reflection (det −1)" if err <= RIGID_TOLERANCE else
                f"not orthonormal (|RᵀR − I| = {err:.1e}, det = {det:.3g}: scaled, sheared "
                "or zero)")
        raise InvalidGoal(f"{name} rotation is {what}; pass a rotation with det +1")
    return T


# --------------------------------------------------------------------------- model
class Puma560(UrdfRobot):
    """The Puma560 arm: Pinocchio model, forward and inverse kinematics.

    Its URDF's path, joint tree and link placements (:class:`guidance.urdf_robot.UrdfRobot`)
    are what a drawing of the arm takes.

    Parameters
    ----------
    urdf_path : str or Path, optional
        URDF to load (default ``configs/puma560.urdf``).
    tool : array_like, shape (4, 4), optional
        ``T_flange_tool``; identity (the flange) when omitted.
    safe_workspace : SafeWorkspace or None, optional
        Goals outside it raise :class:`ForbiddenGoal`; ``None`` disables the check.
        Default: ``SafeWorkspace()`` (table at z = 0, pedestal keep-out r < 0.2 m below
        z = 0.6 m).
    velocity_limits, acceleration_limits : array_like, shape (6,), optional
        Joint limits (rad/s, rad/s²) used by trajectory planning.

    Attributes
    ----------
    model, data : pinocchio.Model, pinocchio.Data
    urdf_path : Path
    q_min, q_max : ndarray, shape (6,)
    qz, qr, qs, qn : ndarray, shape (6,)
        Named poses (zero, ready, straight, nominal).
    """

    def __init__(
        self,
        urdf_path=None,
        tool=None,
        safe_workspace: SafeWorkspace | None = SafeWorkspace(),  # noqa: B008
        velocity_limits=(2.0, 2.0, 2.0, 4.0, 4.0, 4.0),
        acceleration_limits=(4.0, 4.0, 4.0, 8.0, 8.0, 8.0),
    ):
        path = Path(urdf_path) if urdf_path is not None else DEFAULT_URDF
        if not path.is_file():
            raise FileNotFoundError(
                f"urdf_path {path} does not exist; regenerate it with "
                "`python configs/make_puma560_urdf.py`"
            )
        super().__init__(path)
        if self.model.nq != 6:
            raise ValueError(f"urdf_path {path} must describe a 6-joint arm")
        # Pinocchio reads the URDF limits; set them explicitly so they never stay infinite.
        self.model.lowerPositionLimit = Q_MIN.copy()
        self.model.upperPositionLimit = Q_MAX.copy()
        self.data = self.model.createData()
        self.flange_id = self.model.getFrameId("flange")
        urdf_tool_id = self.model.getFrameId("tool")
        fl = self.model.frames[self.flange_id]
        # Frame placements are relative to the parent joint: the URDF tool on the flange.
        self._urdf_tool = (fl.placement.inverse() * self.model.frames[urdf_tool_id].placement
                           ).homogeneous.copy()
        self.tool_id = self.model.addFrame(
            pin.Frame("tool_frame", fl.parentJoint, self.flange_id, fl.placement,
                      pin.FrameType.OP_FRAME)
        )
        self.data = self.model.createData()
        self.q_min, self.q_max = Q_MIN.copy(), Q_MAX.copy()
        for k, v in NAMED_POSES.items():
            setattr(self, k, v.copy())
        self.safe_workspace = safe_workspace
        self.velocity_limits = self._vec6(velocity_limits, "velocity_limits", positive=True)
        self.acceleration_limits = self._vec6(
            acceleration_limits, "acceleration_limits", positive=True
        )
        self.set_tool(self._urdf_tool if tool is None else tool)

    # ---------------------------------------------------------------- basics
    @staticmethod
    def _vec6(v, name, positive=False) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)) or (positive and np.any(v <= 0)):
            raise ValueError(f"{name} must be 6 finite{' positive' if positive else ''} numbers")
        return v

    def set_tool(self, T_flange_tool) -> None:
        """Set the tool frame ``T_flange_tool`` (4, 4) on the flange."""
        T = _as_transform(T_flange_tool, "tool")
        self.tool = T.copy()
        self._tool_is_identity = bool(np.all(T == np.eye(4)))
        self._tool_inv = np.linalg.inv(T)
        self._tool_se3 = pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())
        fl = self.model.frames[self.flange_id]
        self.model.frames[self.tool_id].placement = fl.placement * self._tool_se3
        self.data = self.model.createData()

    def _q(self, q, name="q") -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (6,):
            raise ValueError(f"{name} must have shape (6,), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"{name} contains NaN or inf")
        return q

    def within_limits(self, q, tol: float = 1e-9) -> np.ndarray:
        """Whether joint vectors (..., 6) lie within the joint limits."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.q_min - tol) & (q <= self.q_max + tol), axis=-1)

    def fk(self, q) -> np.ndarray:
        """``T_base_tool`` (4, 4) at joints ``q`` (6,) (the flange when no tool is set)."""
        q = self._q(q)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.tool_id).homogeneous

    def fk_flange(self, q) -> np.ndarray:
        """``T_base_flange`` (4, 4) at joints ``q`` (6,)."""
        q = self._q(q)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.flange_id).homogeneous

    def fk_batch(self, Q, frame: str = "tool") -> np.ndarray:
        """``T_base_tool`` (N, 4, 4) for joints ``Q`` (N, 6), vectorized (DH product)."""
        Q = np.asarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != 6:
            raise ValueError(f"Q must have shape (N, 6), got {Q.shape}")
        T = dh_fk(Q)
        return T @ self.tool if frame == "tool" else T

    def jacobian(self, q, frame: str = "tool") -> np.ndarray:
        """Base-frame Jacobian (6, 6) ``[v; ω]`` of the tool (or ``"flange"``) origin."""
        q = self._q(q)
        fid = self.tool_id if frame == "tool" else self.flange_id
        return pin.computeFrameJacobian(self.model, self.data, q, fid, pin.LOCAL_WORLD_ALIGNED)

    # ---------------------------------------------------------------- goal checks
    def check_point(self, p, name: str = "goal") -> None:
        """Raise :class:`ForbiddenGoal` if point ``p`` (3,) is outside the safe workspace."""
        if self.safe_workspace is None:
            return
        why = self.safe_workspace.violation(np.asarray(p, dtype=float))
        if why:
            raise ForbiddenGoal(
                f"{name} {np.round(p, 4).tolist()} is {why}; choose a goal inside the safe "
                "workspace", point=np.asarray(p, float), reason=why)

    # ---------------------------------------------------------------- IK
    def _polish(self, q, goal_se3, kind, approach=None, p_goal=None, tol=1e-12, max_iter=50):
        """Levenberg–Marquardt polish in Pinocchio; returns (q, iterations)."""
        model, data, fid = self.model, self.data, self.tool_id
        q = q.copy()
        lam = 1e-8
        it = 0
        prev = np.inf
        for it in range(1, max_iter + 1):  # noqa: B007
            pin.forwardKinematics(model, data, q)
            M = pin.updateFramePlacement(model, data, fid)
            if kind == "pose":
                Merr = goal_se3.actInv(M)
                e = pin.log6(Merr).vector
                J = pin.Jlog6(Merr) @ pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
            else:
                J6 = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
                e = M.translation - p_goal
                J = J6[:3]
                if kind == "approach":
                    z = M.rotation[:, 2]
                    e = np.concatenate([e, z - approach])
                    zx = np.array([[0, -z[2], z[1]], [z[2], 0, -z[0]], [-z[1], z[0], 0]])
                    J = np.vstack([J, -zx @ J6[3:]])
            n = float(e @ e)
            if np.sqrt(n) < tol:
                return q, it - 1
            lam = lam * 0.3 if n < prev else lam * 10.0
            prev = min(prev, n)
            H = J.T @ J + lam * np.eye(6)
            q = q - np.linalg.solve(H, J.T @ e)
        return q, it

    def _errors(self, q, kind, T_goal=None, p_goal=None, approach=None):
        T = self.fk(q)
        pe = float(np.linalg.norm(T[:3, 3] - (T_goal[:3, 3] if kind == "pose" else p_goal)))
        if kind == "pose":
            re = float(rotation_angle(T_goal[:3, :3], T[:3, :3]))
        elif kind == "approach":
            re = float(np.arctan2(np.linalg.norm(np.cross(T[:3, 2], approach)),
                                  T[:3, 2] @ approach))
        else:
            re = float("nan")
        return pe, re

    def ik(self, goal, q_current=None, *, approach=None, tol: float = 1e-10,
           max_iter: int = 50) -> IKSolution:
        """Inverse kinematics of one goal.

        Parameters
        ----------
        goal : array_like, shape (4, 4) or (3,)
            ``T_base_tool`` goal (full pose), or the tool point in the base frame (m).
        q_current : array_like, shape (6,), optional
            Current joints; the solution nearest to it is returned (default ``qn``).
        approach : array_like, shape (3,), optional
            For point goals: the direction (base frame) the tool z-axis must point along.
        tol : float
            Position (m) and rotation (rad) tolerance of a solution.
        max_iter : int
            Polishing iterations per seed.

        Returns
        -------
        IKSolution

        Raises
        ------
        InvalidGoal
            Goal of the wrong shape or not finite.
        ForbiddenGoal
            Goal outside the safe workspace (raised before anything is solved).
        Unreachable
            Goal out of reach (``distance`` to the workspace) or only reachable beyond the
            joint limits.
        """
        q_ref = self.qn.copy() if q_current is None else self._q(q_current, "q_current")
        g = np.asarray(goal, dtype=float)
        if g.shape == (4, 4):
            if approach is not None:
                raise InvalidGoal("approach is only for point goals; a (4, 4) goal fixes it")
            T_goal = _as_transform(g, "goal")
            self.check_point(T_goal[:3, 3])
            return self._ik_pose(T_goal, q_ref, tol, max_iter)
        if g.shape != (3,):
            raise InvalidGoal(
                f"goal must be a point (3,) or a transform (4, 4), got shape {g.shape}")
        if not np.all(np.isfinite(g)):
            raise InvalidGoal("goal contains NaN or inf; pass a finite point (m)")
        if approach is not None:
            a = np.asarray(approach, dtype=float)
            if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
                raise InvalidGoal("approach must be a finite non-zero 3-vector")
            approach = a / np.linalg.norm(a)
        self.check_point(g)
        return self._ik_point(g, q_ref, approach, tol, max_iter)

    @staticmethod
    def _select(cands, q_ref):
        """Pick the candidate nearest q_ref; cands: list of (q, pe, re, iters)."""
        if not cands:
            return None, 0
        Qc = np.array([c[0] for c in cands])
        return cands[int(np.argmin(np.sum((Qc - q_ref) ** 2, 1)))], _n_distinct(Qc)

    def _ik_pose(self, T_goal, q_ref, tol, max_iter) -> IKSolution:
        Tf = T_goal if self._tool_is_identity else T_goal @ self._tool_inv
        Q = closed_form_one(Tf, float(q_ref[3]))
        if Q is None:
            dist = float(wrist_workspace_distance(Tf[:3, 3] - D[5] * Tf[:3, 2]))
            raise Unreachable(
                f"pose goal out of reach: its wrist centre is {dist:.4f} m outside the "
                "workspace of the arm", distance=dist)
        Qw, okw = wrap_nearest(Q, q_ref[None])
        # Check every branch by FK in Pinocchio (branch labels are not trusted).
        model, data, fid = self.model, self.data, self.tool_id
        P, Rs = [], []
        for qb in Qw:
            pin.forwardKinematics(model, data, qb)
            M = pin.updateFramePlacement(model, data, fid)
            P.append(M.translation)
            Rs.append(M.rotation)
        pe = np.linalg.norm(np.array(P) - T_goal[:3, 3], axis=1)
        re = rotation_angle(T_goal[:3, :3][None], np.array(Rs))
        close = (pe < tol) & (re < tol)
        exact = okw & close
        iters = np.zeros(8, dtype=int)
        # Polish the branches the closed form left inexact (near singularities); a branch
        # whose FK lands far from the goal is not a solution and is dropped.
        polish = [] if close.all() else np.flatnonzero(okw & ~close & (pe < 1e-3) & (re < 1e-2))
        for b in polish:
            goal_se3 = pin.SE3(T_goal[:3, :3].copy(), T_goal[:3, 3].copy())
            q, it = self._polish(Qw[b], goal_se3, "pose", tol=tol * 1e-2, max_iter=max_iter)
            q, ok = wrap_nearest(q, q_ref)
            if ok:
                p_e, r_e = self._errors(q, "pose", T_goal=T_goal)
                if p_e < tol and r_e < tol:
                    Qw[b], pe[b], re[b], iters[b], exact[b] = q, p_e, r_e, it, True
        if not exact.any():
            raise Unreachable("pose goal is in the workspace but every solution breaks a "
                              "joint limit", distance=0.0)
        idx = np.flatnonzero(exact)
        b = idx[np.argmin(np.sum((Qw[idx] - q_ref) ** 2, 1))]
        q = Qw[b]
        return IKSolution(q, float(pe[b]), float(re[b]), int(iters[b]),
                          branch_name(branch_signs(q)), "pose", _n_distinct(Qw[idx]))

    def _ik_point(self, p_goal, q_ref, approach, tol, max_iter) -> IKSolution:
        kind = "position" if approach is None else "approach"
        t_tool = self.tool[:3, 3]
        lever = float(np.linalg.norm(t_tool))
        T_cur = self.fk(q_ref)
        # Reach: the tool point is within |t_tool| of a reachable wrist centre.
        dist = float(wrist_workspace_distance(p_goal)) - lever
        if dist > 1e-9:
            raise Unreachable(f"point goal out of reach by {dist:.4f} m", distance=dist)
        seeds = []
        rotations = [T_cur[:3, :3]] if approach is None else []
        if approach is not None:
            R0 = _frame_with_z(approach, T_cur[:3, :3])
            for ang in np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False):
                c, s = np.cos(ang), np.sin(ang)
                rotations.append(R0 @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]))
        else:
            for ax in np.eye(3):
                for ang in (np.pi / 2, np.pi, -np.pi / 2):
                    rotations.append(T_cur[:3, :3] @ _rot(ax, ang))
        Tg = np.repeat(np.eye(4)[None], len(rotations), 0)
        Tg[:, :3, :3] = rotations
        Tg[:, :3, 3] = p_goal
        Q, reach = closed_form_ik(Tg @ self._tool_inv, np.repeat(q_ref[None], len(Tg), 0))
        if lever == 0.0 and approach is None:
            # The tool point is the wrist centre: q1..q3 in closed form, keep q4..q6.
            Q[..., 3:] = q_ref[3:]
        for i in np.flatnonzero(reach):
            seeds.extend(Q[i])
        seeds.append(q_ref)
        cands = []
        for q0 in seeds:
            q0, ok = wrap_nearest(np.asarray(q0), q_ref)
            if not ok:
                continue
            pe, re = self._errors(q0, kind, p_goal=p_goal, approach=approach)
            q, it = q0, 0
            if not (pe < tol and (kind == "position" or re < tol)):
                q, it = self._polish(q0, None, kind, approach=approach, p_goal=p_goal,
                                     tol=tol * 1e-2, max_iter=max_iter)
                q, ok = wrap_nearest(q, q_ref)
                if not ok:
                    continue
                pe, re = self._errors(q, kind, p_goal=p_goal, approach=approach)
            if pe < tol and (kind == "position" or re < tol):
                cands.append((q, pe, re, it))
            if cands and lever == 0.0 and approach is None and len(cands) >= 4:
                break
        best, n = self._select(cands, q_ref)
        if best is None:
            raise Unreachable(f"{kind} goal has no solution within the joint limits",
                              distance=max(dist, 0.0))
        q, pe, re, it = best
        return IKSolution(q, pe, re, it, branch_name(branch_signs(q)), kind, n)

    def ik_batch(self, goals, q_current=None, *, tol: float = 1e-10) -> IKBatchSolution:
        """Full-pose IK of many goals, vectorized (closed form + polish only where needed).

        Parameters
        ----------
        goals : array_like, shape (N, 4, 4) or (N, 3)
            ``T_base_tool`` goals, or tool points (orientation free; solved one by one).
        q_current : array_like, shape (6,) or (N, 6), optional
            Reference joints (default ``qn``).
        tol : float
            Position (m) and rotation (rad) tolerance.

        Returns
        -------
        IKBatchSolution
            Unreachable / forbidden goals are marked ``success = False`` (no exception).
        """
        G = np.asarray(goals, dtype=float)
        if G.ndim == 2 and G.shape[1] == 3:
            return self._ik_batch_points(G, q_current, tol)
        if G.ndim != 3 or G.shape[1:] != (4, 4):
            raise InvalidGoal(f"goals must have shape (N, 4, 4) or (N, 3), got {G.shape}")
        N = G.shape[0]
        q_ref = self.qn if q_current is None else np.asarray(q_current, dtype=float)
        q_ref = np.broadcast_to(q_ref, (N, 6)).astype(float)
        finite = np.all(np.isfinite(G), axis=(1, 2))
        Gs = np.where(finite[:, None, None], G, np.eye(4))
        Tf = Gs @ self._tool_inv
        Q, reach = closed_form_ik(Tf, q_ref)
        Qw, okw = wrap_nearest(Q, q_ref[:, None, :])
        T = dh_fk(Qw) @ self.tool
        pe = np.linalg.norm(T[..., :3, 3] - Gs[:, None, :3, 3], axis=-1)
        re = rotation_angle(Gs[:, None, :3, :3], T[..., :3, :3])
        good = okw & (pe < tol) & (re < tol)
        cost = np.where(good, np.sum((Qw - q_ref[:, None]) ** 2, -1), np.inf)
        b = np.argmin(cost, 1)
        idx = np.arange(N)
        q = Qw[idx, b].copy()
        success = good[idx, b] & reach & finite
        pe_o, re_o = pe[idx, b].copy(), re[idx, b].copy()
        iters = np.zeros(N, dtype=int)
        if self.safe_workspace is not None:
            allowed = np.array([not self.safe_workspace.violation(p) for p in Gs[:, :3, 3]])
        else:
            allowed = np.ones(N, bool)
        # Polish (one goal at a time) only where the closed form was not enough.
        for i in np.flatnonzero(~success & reach & finite & allowed):
            try:
                s = self._ik_pose(Gs[i], q_ref[i], tol, 50)
            except Unreachable:
                continue
            q[i], pe_o[i], re_o[i], iters[i], success[i] = s.q, s.position_error, \
                s.rotation_error, s.iterations, True
        success &= allowed
        q[~success] = np.nan
        pe_o[~success], re_o[~success] = np.inf, np.inf
        dist = np.where(reach | ~finite, 0.0, wrist_workspace_distance(Tf[:, :3, 3]
                                                                      - D[5] * Tf[:, :3, 2]))
        return IKBatchSolution(q, pe_o, re_o, success, iters, branch_signs(q), dist)

    def _ik_batch_points(self, P, q_current, tol) -> IKBatchSolution:
        N = P.shape[0]
        q_ref = self.qn if q_current is None else np.asarray(q_current, dtype=float)
        q_ref = np.broadcast_to(q_ref, (N, 6)).astype(float)
        q = np.full((N, 6), np.nan)
        pe, re = np.full(N, np.inf), np.full(N, np.nan)
        ok, iters, dist = np.zeros(N, bool), np.zeros(N, int), np.zeros(N)
        for i in range(N):
            try:
                s = self.ik(P[i], q_ref[i], tol=tol)
            except Unreachable as e:
                dist[i] = e.distance
                continue
            except (ForbiddenGoal, InvalidGoal):
                continue
            q[i], pe[i], iters[i], ok[i] = s.q, s.position_error, s.iterations, True
        return IKBatchSolution(q, pe, re, ok, iters, branch_signs(q), dist)


def _n_distinct(Q: np.ndarray, tol: float = 1e-6) -> int:
    """Number of distinct rows of Q (K, 6) at tolerance ``tol`` (rad)."""
    if len(Q) < 2:
        return len(Q)
    return len({tuple(r) for r in np.round(Q / tol).tolist()})


def _rot(axis: np.ndarray, ang: float) -> np.ndarray:
    return pin.exp3(np.asarray(axis, float) * ang)


def _frame_with_z(z: np.ndarray, R_near: np.ndarray) -> np.ndarray:
    """Rotation with third column ``z`` nearest to ``R_near`` (minimal tilt of its z)."""
    z0 = R_near[:, 2]
    axis = np.cross(z0, z)
    s, c = np.linalg.norm(axis), float(z0 @ z)
    if s < 1e-12:
        if c > 0:
            return R_near.copy()
        # Opposite: turn by pi about the x-axis of R_near.
        return R_near @ np.diag([1.0, -1.0, -1.0])
    R = pin.exp3(axis / s * np.arctan2(s, c)) @ R_near
    return R
