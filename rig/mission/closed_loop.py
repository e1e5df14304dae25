"""Closed-loop (position-based, eye-to-hand) correction of a guided move.

After the open-loop move the rig sees, in one stereo pair, the target sheet and the *tool
marker* — a target sheet carried by the tool beside its tip, at a pose ``T_tool_marker``
known by construction (like the tool itself, ``T_flange_tool``).  Both are triangulated in
the left camera frame; the remaining gap between the tool tip and the target is

    g_cam = X_target − (X_marker − R_cam_base R_base_tool(q) p_tool_marker)

(``R_base_tool`` from FK of the reported joints, ``R_cam_base`` the registration's).  Errors
common to both sheets — the rig's calibration, the registration's translation, most of its
rotation — cancel; only the rotation enters, through the short lever ``p_tool_marker`` and
through mapping the (small) gap into the base frame, ``g_base = R_base_cam g_cam``, by which
the tool tip is moved again.

Frames: during the correction the tool z axis points from the target towards the rig, or
obliquely within 60° of it (the arm reaches from behind the target, its tip on the sheet's
centre); the marker's printed face is the tool's z turned by a fixed tilt about the tool's x
axis, so that the oblique poses the wrist can reach show it to the rig.  Metres, radians.
"""

from __future__ import annotations

import numpy as np


def tool_marker_pose(p_tool_marker, tilt: float = 0.0) -> np.ndarray:
    """``T_tool_marker`` (4, 4): the sheet centred at ``p_tool_marker`` (3,) (tool frame, m),
    its printed face towards ``(0, −sin tilt, cos tilt)`` — the tool's +z turned by
    ``tilt`` (rad) about the tool's x axis, which is also the sheet's x axis.  The tilt
    lets the wrist hold the tool obliquely while the marker faces the rig."""
    c, s = np.cos(tilt), np.sin(tilt)
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, -c, s], [0.0, -s, -c]])
    T[:3, 3] = np.asarray(p_tool_marker, float)
    return T


def facing_tool_goal(p_base: np.ndarray, T_base_cam: np.ndarray, roll: float,
                     tilt: float = 0.0, azimuth: float = 0.0) -> np.ndarray:
    """``T_base_tool`` (4, 4) with the tip at ``p_base`` (3,) and the tool's z axis towards
    the left camera centre of ``T_base_cam``, tilted away from it by ``tilt`` (rad) towards
    the direction ``azimuth`` (rad, from the camera's x about the viewing ray; the wrist's
    joint limits may need it).  Its x axis is the camera's x (image right) made
    perpendicular to z and turned by ``roll`` (rad) about z, so that a tool marker on the
    tool's x axis appears beside the target in the images, on the side ``roll`` picks."""
    z0 = T_base_cam[:3, 3] - p_base
    z0 /= np.linalg.norm(z0)
    x0 = T_base_cam[:3, 0] - (T_base_cam[:3, 0] @ z0) * z0
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(z0, x0)
    z = np.cos(tilt) * z0 + np.sin(tilt) * (np.cos(azimuth) * x0 + np.sin(azimuth) * y0)
    x1 = x0 - (x0 @ z) * z
    x1 /= np.linalg.norm(x1)
    y1 = np.cross(z, x1)
    x = np.cos(roll) * x1 + np.sin(roll) * y1
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = p_base
    return T


def tool_tip_gap(X_target_cam, X_marker_cam, R_base_cam, R_base_tool, p_tool_marker):
    """The gap from the tool tip to the target, measured by the rig.

    Parameters
    ----------
    X_target_cam, X_marker_cam : arrays, shape (3,)
        The target's and the tool marker's centres, triangulated (left camera frame, m).
    R_base_cam : array, shape (3, 3)
        The registration's rotation.
    R_base_tool : array, shape (3, 3)
        The tool's orientation from FK of the reported joints.
    p_tool_marker : array, shape (3,)
        The marker's centre in the tool frame (m).

    Returns
    -------
    g_base : array, shape (3,)
        Target − tool tip in the base frame (m): the move that closes the gap.
    """
    lever_cam = R_base_cam.T @ (R_base_tool @ np.asarray(p_tool_marker, float))
    X_tip_cam = np.asarray(X_marker_cam, float) - lever_cam
    return R_base_cam @ (np.asarray(X_target_cam, float) - X_tip_cam)
