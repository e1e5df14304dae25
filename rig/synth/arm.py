"""The Puma560 as the synthetic scenes draw it: shaded capsules along its links.

Each capsule joins two joint origins of the Pinocchio model (``guidance.Puma560``) at the
arm's joints, with a radius close to the URDF's link cylinders; the tool (a probe from the
flange to the tool tip) and the stalk of the tool marker (:mod:`rig.mission.closed_loop`)
are thin capsules too.  Base frame, metres.
"""

from __future__ import annotations

import numpy as np

#: Radii (m) of the pedestal, upper arm, elbow offset, forearm, wrist and tool probe.
LINK_RADII = np.array([0.10, 0.065, 0.05, 0.04, 0.035, 0.006])

#: How far short of the tool tip (m) the probe's capsule ends: its round end (radius
#: ``LINK_RADII[-1]``) stays behind a sheet the tip touches while the probe meets it within
#: acos(0.006 / 0.04) = 81° of its normal (at 0.02, 72°: the closed loop's oblique poses then
#: showed the probe through the target's centre saddle, and the rig rightly refused the sheet).
PROBE_SHORT = 0.04


def arm_capsules(robot, q, T_tool_extra=None, stalk_radius: float = 0.006):
    """Capsules of the arm at joints ``q`` (base frame).

    Parameters
    ----------
    robot : guidance.Puma560
        With its tool set (``robot.tool`` = ``T_flange_tool``).
    q : array, shape (6,)
        Joint angles (rad) — the arm's true ones when it is rendered.
    T_tool_extra : array, shape (K, 3), optional
        A polyline in the tool frame (m) drawn as ``K − 1`` thin capsules of radius
        ``stalk_radius``: the stalk that carries the tool marker.

    Returns
    -------
    A, B : arrays, shape (N, 3)
        End points of the capsules (base frame, m).
    radius : array, shape (N,)
    """
    import pinocchio as pin

    q = np.asarray(q, float)
    pin.forwardKinematics(robot.model, robot.data, q)
    o = np.array([robot.data.oMi[j].translation for j in range(1, 7)])  # joint origins
    T_base_flange = robot.fk_flange(q)
    T_base_tool = T_base_flange @ robot.tool
    pedestal_top = np.array([0.0, 0.0, o[1, 2] - LINK_RADII[0]])
    # the probe stops PROBE_SHORT before the tip: the tip touches a sheet, and the capsule's
    # round end would otherwise show through it (also when the probe meets it obliquely)
    probe_end = T_base_tool[:3, 3] - PROBE_SHORT * T_base_tool[:3, 2]
    A = np.array([[0.0, 0.0, 0.0], o[1], o[2], o[3], o[4], T_base_flange[:3, 3]])
    B = np.array([pedestal_top, o[2], o[3], o[4], T_base_flange[:3, 3], probe_end])
    r = LINK_RADII.copy()
    if T_tool_extra is not None and len(T_tool_extra) > 1:
        P = np.asarray(T_tool_extra, float) @ T_base_tool[:3, :3].T + T_base_tool[:3, 3]
        A = np.vstack([A, P[:-1]])
        B = np.vstack([B, P[1:]])
        r = np.concatenate([r, np.full(len(P) - 1, stalk_radius)])
    return A, B, r
