"""Guidance of the Puma560: kinematics, IK, rig-to-robot registration, CANopen drives.

The package knows nothing about cameras: it takes points already expressed in the camera
frame of the rig and returns ``T_base_cam``.
"""

from guidance.canlog import read_log, replay_log
from guidance.cia402 import EMCY, DriveState
from guidance.collision import ArmCollisionModel, check_path
from guidance.commander import DriveCommander
from guidance.errors import (
    ArrivalError,
    BranchChange,
    BusError,
    DegenerateVisits,
    DriveFault,
    EmergencyStop,
    FeedbackTimeout,
    ForbiddenGoal,
    GuidanceError,
    HeartbeatLost,
    InvalidGoal,
    Unreachable,
    UnsafePath,
)
from guidance.guide import guide_to_target
from guidance.registration import RegistrationResult, register_rig_to_base
from guidance.reports import GuidanceReport, MovePlan, MoveRecord, MoveReport
from guidance.robot import IKBatchSolution, IKSolution, Puma560, SafeWorkspace
from guidance.sim import SimulatedDrive, SimulatedPuma560
from guidance.trajectory import JointTrajectory, plan_cartesian_line, plan_move, plan_quintic

__all__ = [
    "ArmCollisionModel",
    "ArrivalError",
    "BranchChange",
    "BusError",
    "DegenerateVisits",
    "DriveCommander",
    "DriveFault",
    "DriveState",
    "EMCY",
    "EmergencyStop",
    "FeedbackTimeout",
    "ForbiddenGoal",
    "GuidanceError",
    "GuidanceReport",
    "HeartbeatLost",
    "IKBatchSolution",
    "IKSolution",
    "InvalidGoal",
    "JointTrajectory",
    "MovePlan",
    "MoveRecord",
    "MoveReport",
    "Puma560",
    "RegistrationResult",
    "SafeWorkspace",
    "SimulatedDrive",
    "SimulatedPuma560",
    "Unreachable",
    "UnsafePath",
    "check_path",
    "guide_to_target",
    "plan_cartesian_line",
    "plan_move",
    "plan_quintic",
    "read_log",
    "register_rig_to_base",
    "replay_log",
]
