"""CiA 402 (drive profile) words and codes shared by the simulated drives and the commander.

Each joint is one CANopen node (ids 1–6) with the object dictionary of
``configs/puma560_drive.eds``: RPDO1 (SYNC) = controlword 0x6040 (U16) + target position
0x607A (I32); TPDO1 (SYNC) = statusword 0x6041 (U16) + position actual 0x6064 (I32);
TPDO2 (SYNC) = velocity actual 0x606C (I32) + error code 0x603F (U16). Positions are in
encoder counts (0x2000 counts per radian), velocities in counts/s.
"""

from __future__ import annotations

import struct
from enum import IntEnum

from guidance.paths import config_path

__all__ = [
    "DEFAULT_EDS",
    "DriveState",
    "EMCY",
    "CW_DISABLE_VOLTAGE",
    "CW_ENABLE_OPERATION",
    "CW_FAULT_RESET",
    "CW_QUICK_STOP",
    "CW_SHUTDOWN",
    "CW_SWITCH_ON",
    "state_from_statusword",
]

DEFAULT_EDS = config_path("puma560_drive.eds")

CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_FAULT_RESET = 0x0080

RPDO1_FORMAT = struct.Struct("<Hi")  # controlword, target position (counts)
TPDO1_FORMAT = struct.Struct("<Hi")  # statusword, position actual (counts)
TPDO2_FORMAT = struct.Struct("<iH")  # velocity actual (counts/s), error code


class DriveState(IntEnum):
    """CiA 402 power state machine; the value is the statusword pattern."""

    NOT_READY_TO_SWITCH_ON = 0x0000
    SWITCH_ON_DISABLED = 0x0040
    READY_TO_SWITCH_ON = 0x0021
    SWITCHED_ON = 0x0023
    OPERATION_ENABLED = 0x0027
    QUICK_STOP_ACTIVE = 0x0007
    FAULT_REACTION_ACTIVE = 0x000F
    FAULT = 0x0008


def state_from_statusword(sw: int) -> DriveState:
    """Decode the power state of a statusword (CiA 402 table of masks)."""
    if sw & 0x004F == 0x0040:
        return DriveState.SWITCH_ON_DISABLED
    if sw & 0x004F == 0x000F:
        return DriveState.FAULT_REACTION_ACTIVE
    if sw & 0x004F == 0x0008:
        return DriveState.FAULT
    m = sw & 0x006F
    for s in (DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON,
              DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE):
        if m == s.value:
            return s
    return DriveState.NOT_READY_TO_SWITCH_ON


class EMCY(IntEnum):
    """EMCY error codes used by the simulated drives (CiA 301 / CiA 402)."""

    NO_ERROR = 0x0000
    RPDO_TIMEOUT = 0x8250  # setpoint watchdog: SYNC without new setpoint
    HEARTBEAT = 0x8130
    VELOCITY_LIMIT = 0x8400  # velocity speed controller
    POSITION_LIMIT = 0x8612  # reference limit: setpoint beyond the software limit
    SYNC_LOST = 0x8700  # sync controller: SYNC stopped
    ACCELERATION_LIMIT = 0xFF01  # manufacturer specific
    EMERGENCY_STOP = 0xFF10  # manufacturer specific: e-stop input opened
    INJECTED = 0xFF20  # manufacturer specific: fault injected by a test
