"""Exceptions of the guidance package."""

from __future__ import annotations

__all__ = [
    "ArrivalError",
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
