"""Guidance of the Puma560: kinematics, IK, rig-to-robot registration, CANopen drives.

The package knows nothing about cameras: it takes points already expressed in the camera
frame of the rig and returns ``T_base_cam``.
"""

from guidance.errors import (
    ArrivalError,
    DegenerateVisits,
    DriveFault,
    EmergencyStop,
    FeedbackTimeout,
    ForbiddenGoal,
    GuidanceError,
    HeartbeatLost,
    InvalidGoal,
    Unreachable,
)
from guidance.robot import IKBatchSolution, IKSolution, Puma560, SafeWorkspace

__all__ = [
    "ArrivalError",
    "DegenerateVisits",
    "DriveFault",
    "EmergencyStop",
    "FeedbackTimeout",
    "ForbiddenGoal",
    "GuidanceError",
    "HeartbeatLost",
    "IKBatchSolution",
    "IKSolution",
    "InvalidGoal",
    "Puma560",
    "SafeWorkspace",
    "Unreachable",
]
