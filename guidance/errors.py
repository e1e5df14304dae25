"""Exceptions of the guidance package."""

from __future__ import annotations

__all__ = [
    "ArrivalError",
    "BranchChange",
    "BusError",
    "DegenerateVisits",
    "DriveFault",
    "EmergencyStop",
    "FeedbackTimeout",
    "ForbiddenGoal",
    "GuidanceError",
    "HeartbeatLost",
    "InvalidGoal",
    "Unreachable",
    "UnsafePath",
]


class GuidanceError(Exception):
    """Base class of the errors raised by :mod:`guidance`."""


class InvalidGoal(GuidanceError, ValueError):
    """A goal that is not a finite point (3,) or rigid transform (4, 4)."""


class ForbiddenGoal(GuidanceError):
    """A goal outside the configured safe workspace (below the table, inside the pedestal).

    Attributes
    ----------
    point : ndarray, shape (3,)
        The offending point in the base frame (m).
    reason : str
        Which rule of the safe workspace it breaks.
    """

    def __init__(self, message: str, point=None, reason: str = ""):
        super().__init__(message)
        self.point = point
        self.reason = reason


class Unreachable(GuidanceError):
    """A goal the arm cannot reach.

    Attributes
    ----------
    distance : float
        Distance (m) of the goal's wrist centre (or tool point) to the workspace of the arm,
        ignoring joint limits; 0.0 when the goal lies in that workspace but every solution
        breaks a joint limit.
    """

    def __init__(self, message: str, distance: float = 0.0):
        super().__init__(message)
        self.distance = float(distance)


class DegenerateVisits(GuidanceError, ValueError):
    """Registration visits that cannot determine the transform (too few, collinear, ...)."""


class DriveFault(GuidanceError):
    """A drive reported a fault (EMCY) or left operation enabled.

    Attributes
    ----------
    node_id : int
        CANopen node id of the drive (joint ``node_id``).
    code : int
        EMCY error code (CiA 301 / CiA 402), 0 if unknown.
    """

    def __init__(self, message: str, node_id: int = 0, code: int = 0):
        super().__init__(message)
        self.node_id = int(node_id)
        self.code = int(code)


class EmergencyStop(DriveFault):
    """The emergency stop was triggered (EMCY 0xFF10 from a drive)."""


class FeedbackTimeout(GuidanceError):
    """No feedback (TPDO) from a drive within the feedback timeout."""


class BusError(GuidanceError):
    """The CAN connection itself failed (e.g. the receive thread stopped on an error)."""


class HeartbeatLost(GuidanceError):
    """A drive's heartbeat stopped."""


class ArrivalError(GuidanceError):
    """The arm did not settle within tolerance of the goal."""


class UnsafePath(GuidanceError):
    """A planned path that collides or leaves the safe workspace; refused before any motion.

    Attributes
    ----------
    time : float
        Time (s) into the trajectory of the first unsafe configuration.
    q : ndarray, shape (6,)
        Its joints (rad).
    bodies : tuple of str
        The colliding pair (e.g. ``("link4", "table")``), or ``("tool point", "safe
        workspace")``.
    reason : str
        Which rule of the safe workspace the tool point breaks (empty for collisions).
    """

    def __init__(self, message: str, time: float = float("nan"), q=None, bodies=(),
                 reason: str = ""):
        super().__init__(message)
        self.time = float(time)
        self.q = q
        self.bodies = tuple(bodies)
        self.reason = reason


class BranchChange(GuidanceError):
    """A straight tool line that would need another IK branch (or a joint jump) on the way.

    Attributes
    ----------
    fraction : float
        Fraction (0–1) of the line where the branch changes.
    q : ndarray, shape (6,)
        Joints (rad) of the last waypoint on the starting branch.
    """

    def __init__(self, message: str, fraction: float = float("nan"), q=None):
        super().__init__(message)
        self.fraction = float(fraction)
        self.q = q
