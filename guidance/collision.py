"""Collision model of the Puma560 (capsules on coal) and the check of a whole joint path.

Bodies
------
One capsule (a segment and a radius) or two per body, fixed in the URDF link frames of the
Pinocchio model (URDF link ``i`` is DH frame ``i-1`` turned by ``θ_i``, see
:mod:`guidance.urdf`), sized from the DH table of :mod:`guidance.dh` to enclose the
visuals of the generated URDF:

============  =====  ==========================================================  ========
body          joint  segment (link frame, m)                                      radius
============  =====  ==========================================================  ========
pedestal      0      floor → 0.1 m below the turret                               0.10
link1         1      turret (pedestal top → shoulder), shoulder hub along DH z1   0.09
link2         2      upper arm, shoulder → elbow, 5 cm along the joint axis       0.05
link3         3      elbow hub, along the joint axis to the forearm's root        0.06
link4         4      forearm, elbow → wrist centre                                0.04
link5         5      wrist, ±3 cm along the θ5 axis about the wrist centre        0.045
tool          6      flange → tool point, from 7 cm out (clear of the wrist),     0.015
                     ending one radius short of the tool point (the point itself
                     is checked against the safe workspace)
============  =====  ==========================================================  ========

Pairs
-----
Self-collision: every pair of bodies except the six *adjacent* ones (pedestal–link1,
link1–link2, …, link5–tool): two bodies joined by a joint overlap at that joint for every
``q`` by construction, so such a pair carries no information. Environment (from the
robot's :class:`~guidance.robot.SafeWorkspace`): the table ``z <= z_min`` (a coal
half-space) and the pedestal keep-out cylinder against every body except the pedestal
itself (it stands through the table, and it *is* what the keep-out keeps) and link1 (its
turret sits on the pedestal, inside the keep-out). The optional work box applies to the
tool point only (the arm's own base lies outside any box around the work).

Sampling rule
-------------
:func:`check_path` checks every sample of the trajectory and, between two samples, enough
configurations interpolated linearly in joint space that no point of any body moves more
than ``max_step`` (default 5 mm) between two checked configurations. The bound used is
``|Δp| <= Σ_i |Δq_i| ρ_i``, ``ρ_i`` being the largest distance of a point of the bodies
beyond joint ``i`` to that joint's origin (triangle inequality along the chain), so a
collision that the samples miss penetrates less than ``max_step / 2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from guidance.dh import A, D
from guidance.errors import UnsafePath

__all__ = [
    "ArmCollisionModel",
    "Capsule",
    "arm_capsules",
    "check_path",
    "path_samples",
]

#: Adjacent bodies (joined by a joint): excluded from self-collision, see the module doc.
ADJACENT = (("pedestal", "link1"), ("link1", "link2"), ("link2", "link3"),
            ("link3", "link4"), ("link4", "link5"), ("link5", "tool"))
#: Bodies not checked against the table and the pedestal keep-out, see the module doc.
NOT_AGAINST_TABLE = ("pedestal",)
NOT_AGAINST_KEEPOUT = ("pedestal", "link1")
#: Tool capsule: radius (m) and where it starts on the flange-to-tool segment (m).
TOOL_RADIUS = 0.015
TOOL_START = 0.07
BODIES = ("pedestal", "link1", "link2", "link3", "link4", "link5", "tool")


@dataclass(frozen=True)
class Capsule:
    """A capsule fixed in a link frame.

    Attributes
    ----------
    body : str
        Body it belongs to (one of :data:`BODIES`).
    joint : int
        Pinocchio joint whose frame it is fixed in (0: the base frame).
    a, b : tuple of float, shape (3,)
        End points of its segment in that frame (m).
    radius : float
        Radius (m).
    """

    body: str
    joint: int
    a: tuple
    b: tuple
    radius: float


def arm_capsules(T_flange_tool=None) -> list[Capsule]:
    """The capsules of the Puma560 (and of the tool, when it reaches past the wrist).

    Parameters
    ----------
    T_flange_tool : array_like, shape (4, 4), optional
        Tool frame on the flange; only its origin (the tool point) shapes the tool capsule.
        No tool capsule when the tool point is within ``TOOL_START + TOOL_RADIUS`` (+1 mm) of
        the flange.

    Returns
    -------
    list of Capsule
        In link frames (the flange frame is the frame of joint 6: ``a6 = d6 = 0``).
    """
    d1, d3, d4, a2, a3 = (float(v) for v in (D[0], D[2], D[3], A[1], A[2]))
    ped_h = d1 - 0.1  # top of the pedestal visual (guidance.urdf)
    caps = [
        Capsule("pedestal", 0, (0.0, 0.0, 0.0), (0.0, 0.0, ped_h - 0.1), 0.10),
        Capsule("link1", 1, (0.0, 0.0, ped_h), (0.0, 0.0, d1), 0.09),
        Capsule("link1", 1, (0.0, 0.05, d1), (0.0, -0.05, d1), 0.09),
        Capsule("link2", 2, (0.0, 0.0, 0.05), (a2, 0.0, 0.05), 0.05),
        Capsule("link3", 3, (0.0, 0.0, 0.05), (a3, 0.0, d3), 0.06),
        Capsule("link4", 4, (0.0, 0.0, 0.0), (0.0, 0.0, d4), 0.04),
        Capsule("link5", 5, (0.0, 0.0, -0.03), (0.0, 0.0, 0.03), 0.045),
    ]
    t = np.zeros(3) if T_flange_tool is None else np.asarray(T_flange_tool, float)[:3, 3]
    n = float(np.linalg.norm(t))
    if n - TOOL_RADIUS > TOOL_START + 1e-3:
        u = t / n
        caps.append(Capsule("tool", 6, tuple((TOOL_START * u).tolist()),
                            tuple((t - TOOL_RADIUS * u).tolist()), TOOL_RADIUS))
    return caps


def _placement_of_segment(a: np.ndarray, b: np.ndarray) -> pin.SE3:
    """SE3 whose z-axis runs along ``b - a`` with origin at the midpoint (coal capsules)."""
    d = b - a
    z = d / np.linalg.norm(d)
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return pin.SE3(np.column_stack([x, np.cross(z, x), z]), (a + b) / 2)


class ArmCollisionModel:
    """Capsules of the arm, the table and the pedestal keep-out as a Pinocchio GeometryModel.

    Parameters
    ----------
    robot : Puma560
        Its Pinocchio model carries the capsules; its tool shapes the tool capsule; its
        ``safe_workspace`` (or None: self-collision only) gives the table and keep-out.

    Attributes
    ----------
    geom_model, geom_data : pinocchio.GeometryModel, pinocchio.GeometryData
    pairs : list of tuple of str
        Body names of each collision pair, in the order of ``geom_model.collisionPairs``.
    capsules : list of Capsule
    reach : ndarray, shape (6,)
        ``ρ_i`` (m) of the sampling rule (module doc).
    """

    def __init__(self, robot):
        self.robot = robot
        self.tool = robot.tool.copy()
        self.safe_workspace = robot.safe_workspace
        self.model = robot.model
        self.data = self.model.createData()
        self.capsules = arm_capsules(robot.tool)
        gm = pin.GeometryModel()
        body_of = []
        for k, c in enumerate(self.capsules):
            a, b = np.asarray(c.a, float), np.asarray(c.b, float)
            geom = coal.Capsule(c.radius, float(np.linalg.norm(b - a)))  # (radius, length)
            frame = self.model.getFrameId(f"link{c.joint}") if c.joint else 0
            gm.addGeometryObject(pin.GeometryObject(f"{c.body}_{k}", c.joint, frame,
                                                    _placement_of_segment(a, b), geom))
            body_of.append(c.body)
        ws = self.safe_workspace
        if ws is not None:
            # Solid below the table top: points with n·x <= d, n = +z, d = z_min.
            gm.addGeometryObject(pin.GeometryObject(
                "table", 0, 0, pin.SE3.Identity(), coal.Halfspace(np.array([0, 0, 1.0]),
                                                                  ws.z_min)))
            body_of.append("table")
            keep = pin.SE3(np.eye(3), np.array([0.0, 0.0, ws.pedestal_height / 2]))
            gm.addGeometryObject(pin.GeometryObject(
                "pedestal keep-out", 0, 0, keep,
                coal.Cylinder(ws.pedestal_radius, ws.pedestal_height)))  # (radius, length)
            body_of.append("pedestal keep-out")
        adjacent = {frozenset(p) for p in ADJACENT}
        self.pairs = []
        for i in range(len(body_of)):
            for j in range(i + 1, len(body_of)):
                bi, bj = body_of[i], body_of[j]
                if bi == bj or frozenset((bi, bj)) in adjacent:
                    continue
                env = {"table", "pedestal keep-out"} & {bi, bj}
                if len(env) == 2:
                    continue
                if env:
                    other = bj if bi in env else bi
                    excluded = NOT_AGAINST_TABLE if "table" in env else NOT_AGAINST_KEEPOUT
                    if other in excluded:
                        continue
                gm.addCollisionPair(pin.CollisionPair(i, j))
                self.pairs.append((bi, bj))
        self.geom_model = gm
        self.geom_data = pin.GeometryData(gm)
        self.reach = self._reach()

    def _reach(self) -> np.ndarray:
        """``ρ_i`` (6,): bound on the distance of any body point beyond joint i to axis i.

        ``ρ_i = max_k (r_i + Σ_{j=i+1}^{k-1} ℓ_j + g_k)`` over the links ``k > i``, and the
        radial extent of link i's own capsules: ``r_i`` is the distance of joint i+1's
        origin to axis i, ``ℓ_j`` the (rigid) distance from joint j to joint j+1 and
        ``g_k`` the farthest point of link k's capsules (the tool point included, on link
        6) from joint k (triangle inequality along the chain).
        """
        T = [self.model.jointPlacements[j].translation for j in range(2, 7)]  # in frame j-1
        ell = np.array([np.linalg.norm(t) for t in T])  # joint k -> joint k+1, k = 1..5
        radial = np.array([np.hypot(t[0], t[1]) for t in T])
        g, g_axis = np.zeros(7), np.zeros(7)
        t_tool = self.tool[:3, 3]
        g[6], g_axis[6] = np.linalg.norm(t_tool), np.hypot(t_tool[0], t_tool[1])
        for c in self.capsules:
            for p in (np.asarray(c.a), np.asarray(c.b)):
                g[c.joint] = max(g[c.joint], np.linalg.norm(p) + c.radius)
                g_axis[c.joint] = max(g_axis[c.joint], np.hypot(p[0], p[1]) + c.radius)
        rho = np.zeros(6)
        for i in range(1, 7):
            beyond = [radial[i - 1] + ell[i:k - 1].sum() + g[k] for k in range(i + 1, 7)]
            rho[i - 1] = max([g_axis[i], *beyond])
        return rho

    def matches(self, robot) -> bool:
        """Whether this model still describes ``robot`` (same model, tool and workspace)."""
        # identity: SafeWorkspace is frozen, and == would fail on array-valued boxes
        return (robot.model is self.model and np.array_equal(robot.tool, self.tool)
                and robot.safe_workspace is self.safe_workspace)

    def colliding_pair(self, q) -> tuple[str, str] | None:
        """Body names of the first colliding pair at joints ``q`` (6,), or None."""
        if not pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data,
                                     np.asarray(q, float), True):
            return None
        for k, res in enumerate(self.geom_data.collisionResults):
            if res.isCollision():
                return self.pairs[k]
        return None  # pragma: no cover (computeCollisions said there is one)

    def distances(self, q) -> dict[tuple[str, str], float]:
        """Signed distance (m) of every pair at joints ``q`` (6,) (negative: penetration).

        Several capsules of one body pair are reduced to the smallest distance.
        """
        pin.computeDistances(self.model, self.data, self.geom_model, self.geom_data,
                             np.asarray(q, float))
        out: dict[tuple[str, str], float] = {}
        for pair, res in zip(self.pairs, self.geom_data.distanceResults, strict=True):
            out[pair] = min(out.get(pair, np.inf), float(res.min_distance))
        return out


def path_samples(traj, reach: np.ndarray, max_step: float = 0.005):
    """Configurations to check along a trajectory (the sampling rule of the module doc).

    Parameters
    ----------
    traj : JointTrajectory
    reach : ndarray, shape (6,)
        ``ρ_i`` (m).
    max_step : float
        Largest displacement (m) of any body point between two returned configurations.

    Returns
    -------
    t : ndarray, shape (M,)
        Times (s).
    Q : ndarray, shape (M, 6)
        Joints (rad): every sample of ``traj`` and linear interpolations between them.
    """
    if max_step <= 0:
        raise ValueError("max_step must be positive (m)")
    Q, t = np.asarray(traj.q, float), np.asarray(traj.t, float)
    if len(Q) < 2:
        return t.copy(), Q.copy()
    bound = np.abs(np.diff(Q, axis=0)) @ reach  # (K-1,) displacement bound per interval
    n = np.maximum(np.ceil(bound / max_step).astype(int), 1)
    k = np.repeat(np.arange(len(n)), n)  # interval of each new configuration
    f = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    Qs = np.vstack([Q[k] + f[:, None] * (Q[k + 1] - Q[k]), Q[-1:]])
    ts = np.concatenate([t[k] + f * (t[k + 1] - t[k]), t[-1:]])
    return ts, Qs


def _describe(body: str, ws) -> str:
    """A body's name for messages, with the numbers of the table and the keep-out."""
    if body == "table":
        return f"the table (z_min = {ws.z_min} m)"
    if body == "pedestal keep-out":
        return (f"the pedestal keep-out (r < {ws.pedestal_radius} m, "
                f"z < {ws.pedestal_height} m)")
    return body


def check_path(robot, traj, model: ArmCollisionModel | None = None,
               max_step: float = 0.005) -> int:
    """Raise :class:`UnsafePath` at the first unsafe configuration of a trajectory.

    Checked, in time order: the tool point against the robot's safe workspace, every
    collision pair of :class:`ArmCollisionModel` (bodies against the table and the
    pedestal keep-out, self-collision), at the configurations of :func:`path_samples`.

    Parameters
    ----------
    robot : Puma560
    traj : JointTrajectory
    model : ArmCollisionModel, optional
        Built from ``robot`` when omitted (pass one to reuse it across moves).
    max_step : float
        Sampling rule (m).

    Returns
    -------
    int
        Number of configurations checked.

    Raises
    ------
    UnsafePath
        With the time, joints and bodies of the first unsafe configuration.
    """
    model = ArmCollisionModel(robot) if model is None else model
    ts, Qs = path_samples(traj, model.reach, max_step)
    first_tool = len(Qs)
    why_tool = ""
    ws = robot.safe_workspace
    if ws is not None:
        P = robot.fk_batch(Qs)[:, :3, 3]
        for i, p in enumerate(P):
            why_tool = ws.violation(p)
            if why_tool:
                first_tool = i
                break
    for i in range(first_tool):
        pair = model.colliding_pair(Qs[i])
        if pair is not None:
            a, b = pair
            where = " (the start itself)" if i == 0 else ""
            raise UnsafePath(
                f"path refused before moving: at t = {ts[i]:.3f} s of {traj.duration:.3f} s"
                f"{where}, q = {np.round(Qs[i], 4).tolist()} rad, {a} collides with "
                f"{_describe(b, ws)}; nothing was sent — choose another goal or go through a "
                "retract pose", time=float(ts[i]), q=Qs[i].copy(), bodies=(a, b))
    if first_tool < len(Qs):
        i = first_tool
        raise UnsafePath(
            f"path refused before moving: at t = {ts[i]:.3f} s of {traj.duration:.3f} s, "
            f"q = {np.round(Qs[i], 4).tolist()} rad, the tool point "
            f"{np.round(P[i], 4).tolist()} is {why_tool}; nothing was sent — choose another "
            "goal or go through a retract pose",
            time=float(ts[i]), q=Qs[i].copy(), bodies=("tool point", "safe workspace"),
            reason=why_tool)
    return len(Qs)
