"""The workspace accuracy map (``rig accuracy``): the predicted 1σ of the tool tip
(:mod:`rig.mission.accuracy`) over the part of the table the arm reaches and both cameras see.

The grid: horizontal planes at heights ``z`` of the robot base frame (one plane is the
table, several a 3-D grid in layers), points ``spacing`` apart over ``[x0, x1] × [y0, y1]``.
At each point lies a target sheet (:class:`rig.targets.sheets.TargetLayout`: 9 saddles whose
centroid is the point), printed face up (``facing="up"``: a part on the table) or turned to
the left camera (``facing="rig"``).  A point counts (``mask``) when

- ``reachable``: the tool tip gets there pointing down (tool z = −Z of the base), by
  :meth:`guidance.Puma560.ik_batch` (full pose, within the joint limits and the safe
  workspace above ``table_height``);
- ``seen_left`` and ``seen_right``: the point lies at least ``min_depth`` in front of the
  camera, projects inside its image (and back: a pixel beyond the lens's fold, where the
  distortion turns back, would project inside from outside) and the sheet's printed face
  turns towards the camera.

At those points, with the registered ``T_base_cam = [R | t]`` and its covariance:

- open loop: :func:`rig.mission.accuracy.open_loop_tip_covariance` of the sheet's triangulation
  (:func:`rig.stereo.targets.triangulate_targets` of its noise-free pixels, corner noise
  ``pixel_sigma``, and the rig's calibration error from its covariance,
  :mod:`rig.stereo.calibration_error`), the registration and the arm's repeatability at the
  IK solution;
- closed loop: :func:`rig.mission.accuracy.closed_loop_tip_covariance`, the tool marker
  being a sheet facing the left camera at ``tip + R_base_tool p_tool_marker`` (tool pointing
  down), the calibration's error only in the part the two sheets do not share; NaN where
  the marker is not seen by both cameras (``marker_seen``).

Sizes in metres in, 1σ in mm out (per base axis and ``√tr Σ``, the RMS of the error's norm).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.errors import RigFileError

#: Rotation of a sheet lying printed face up, and of the tool pointing down: x along the
#: base's X, z (into the sheet, along the tool) along −Z.
R_FACE_UP = np.diag([1.0, -1.0, -1.0])


@dataclass
class AccuracyMap:
    """The predicted 1σ at the tool tip over a grid (see the module's docstring).

    Attributes
    ----------
    x, y, z : ndarray, shape (nx,), (ny,), (nz,)
        The grid's axes (m, base frame); point ``[k, j, i]`` is ``(x[i], y[j], z[k])``.
    points : ndarray, shape (nz, ny, nx, 3)
    reachable, seen_left, seen_right, mask, marker_seen : ndarray of bool, shape (nz, ny, nx)
        ``mask = reachable & seen_left & seen_right``; ``marker_seen`` only within it.
    sigma_open_xyz_mm, sigma_closed_xyz_mm : ndarray, shape (nz, ny, nx, 3)
        1σ per base axis (mm); NaN outside ``mask`` (closed: outside ``marker_seen``).
    sigma_open_mm, sigma_closed_mm : ndarray, shape (nz, ny, nx)
        ``√tr Σ`` (mm).
    params : dict
        What the map was computed with (pixel σ, repeatability, tool, …).
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    points: np.ndarray
    reachable: np.ndarray
    seen_left: np.ndarray
    seen_right: np.ndarray
    mask: np.ndarray
    marker_seen: np.ndarray
    sigma_open_xyz_mm: np.ndarray
    sigma_open_mm: np.ndarray
    sigma_closed_xyz_mm: np.ndarray
    sigma_closed_mm: np.ndarray
    params: dict = field(default_factory=dict)

    def arrays(self) -> dict:
        """The map as named arrays (what :func:`save_map` writes)."""
        out = {k: getattr(self, k) for k in (
            "x", "y", "z", "points", "reachable", "seen_left", "seen_right", "mask",
            "marker_seen", "sigma_open_xyz_mm", "sigma_open_mm", "sigma_closed_xyz_mm",
            "sigma_closed_mm")}
        out.update({f"param_{k}": np.asarray(v) for k, v in self.params.items()})
        return out


# --------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------


def load_registration(path, robot) -> tuple[np.ndarray, np.ndarray]:
    """``T_base_cam`` (4, 4) and the registration's covariance (9, 9; rotation in rad,
    translation and marker in m) from a registration JSON file.

    The covariance is the file's ``covariance`` (9 × 9) when it has one, else it is derived
    from the visits ``rig demo`` writes (``q_visits``, ``residuals_m``, ``marker_flange``;
    :func:`guidance.registration.registration_covariance`).

    Raises
    ------
    RigFileError
        One line: unreadable, not JSON, no rigid ``T_base_cam``, nothing to take the
        covariance from, or a covariance that is not 9 × 9 symmetric positive semi-definite.
    """
    import json

    from guidance.registration import registration_covariance
    from rig.io.registration import load_T_base_cam

    path = Path(path)
    T = load_T_base_cam(path)
    doc = json.loads(path.read_text(encoding="utf-8"))  # read and parsed just above
    if "covariance" in doc:
        try:
            cov = np.asarray(doc["covariance"], dtype=float)
        except (TypeError, ValueError):
            cov = np.zeros(0)
        if (cov.shape != (9, 9) or not np.all(np.isfinite(cov))
                or not np.allclose(cov, cov.T, atol=1e-15)
                or np.linalg.eigvalsh(cov).min() < -1e-12 * max(np.abs(cov).max(), 1e-30)):
            raise RigFileError(f"{path}: 'covariance' must be the 9 × 9 symmetric positive "
                               "semi-definite covariance of (rotation rad, translation m, "
                               "marker m)", path, "covariance")
        return T, cov
    missing = [k for k in ("q_visits", "residuals_m", "marker_flange") if k not in doc]
    if missing:
        raise RigFileError(f"{path}: no 'covariance' and no {', '.join(map(repr, missing))} "
                           "to derive it from; pass the registration.json rig demo writes or "
                           "add the 9 × 9 'covariance' of (rotation, translation, marker)",
                           path, missing[0])
    try:
        cov = registration_covariance(T, np.asarray(doc["marker_flange"], dtype=float),
                                      np.asarray(doc["q_visits"], dtype=float),
                                      np.asarray(doc["residuals_m"], dtype=float), robot)
    except (TypeError, ValueError) as exc:
        raise RigFileError(f"{path}: q_visits, residuals_m or marker_flange are malformed "
                           f"({exc})", path, "q_visits") from None
    return T, cov


def visits_in_view(rig, T_base_cam, doc_path, robot, min_depth: float = 0.05) -> float:
    """Fraction of the registration's marker visits that ``rig`` sees in both images.

    The marker's camera-frame positions come back from the file as in
    :func:`guidance.registration.registration_covariance`: a registration made with
    another rig (or another camera placement) puts them outside this rig's views.
    """
    import json

    doc = json.loads(Path(doc_path).read_text(encoding="utf-8"))
    if not {"q_visits", "residuals_m", "marker_flange"} <= set(doc):
        return 1.0  # nothing to check against
    Tf = robot.fk_batch(np.asarray(doc["q_visits"], dtype=float), frame="flange")
    p_base = (np.asarray(doc["residuals_m"], dtype=float) + Tf[:, :3, 3]
              + np.einsum("nij,j->ni", Tf[:, :3, :3], np.asarray(doc["marker_flange"], float)))
    p_cam = (p_base - T_base_cam[:3, 3]) @ T_base_cam[:3, :3]
    return float(np.mean(in_both(rig, p_cam, min_depth)))


# --------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------


def in_image(camera, X_cam: np.ndarray, min_depth: float = 0.05) -> np.ndarray:
    """Whether points ``X_cam`` (N, 3; camera frame, m) lie ``min_depth`` in front of
    ``camera`` and project inside its image (and undistort back onto their own ray)."""
    X = np.asarray(X_cam, dtype=float)
    front = X[:, 2] > min_depth
    ok = np.zeros(len(X), bool)
    if not front.any():
        return ok
    Xf = X[front]
    uv = camera.project(Xf)
    w, h = camera.image_size
    inside = ((uv[:, 0] >= 0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0) & (uv[:, 1] <= h)
              & np.all(np.isfinite(uv), axis=1))
    # beyond the lens's fold a far-off ray lands inside the image: undistortion (which
    # inverts the monotonic part) then gives another ray
    xy = np.where(inside[:, None], uv, [[w / 2, h / 2]])
    back = camera.undistort_normalized(xy)
    inside &= np.linalg.norm(back - Xf[:, :2] / Xf[:, 2:3], axis=1) < 1e-6 * (
        1 + np.linalg.norm(back, axis=1))
    ok[front] = inside
    return ok


def in_both(rig, X_left: np.ndarray, min_depth: float = 0.05) -> np.ndarray:
    """Whether points ``X_left`` (N, 3; left camera frame, m) are seen by both cameras of
    ``rig`` (:func:`in_image` of each; ``X_right = R X_left + T``)."""
    return (in_image(rig.left, X_left, min_depth)
            & in_image(rig.right, X_left @ rig.R.T + rig.T, min_depth))


def facing_rotations(points_cam: np.ndarray, R_cam_base: np.ndarray, facing: str
                     ) -> np.ndarray:
    """Rotations ``R_cam_sheet`` (N, 3, 3) of sheets at ``points_cam`` (N, 3): face up on
    the base's horizontal plane, or (``"rig"``) the sheet's z axis along the left camera's
    line of sight (its face then turned to the camera)."""
    n = len(points_cam)
    if facing == "up":
        return np.broadcast_to(R_cam_base @ R_FACE_UP, (n, 3, 3)).copy()
    if facing != "rig":
        raise ValueError(f"facing must be 'up' or 'rig', got {facing!r}")
    z = points_cam / np.linalg.norm(points_cam, axis=1, keepdims=True)
    up = R_cam_base @ np.array([0.0, 0.0, 1.0])  # the sheet's −y towards the base's up
    x = np.cross(-up, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=2)


def sheet_covariances(rig, points_cam: np.ndarray, R_cam_sheet: np.ndarray, layout,
                      pixel_sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Covariances (N, 3, 3; m², left camera frame) of target sheets' triangulated centres
    from their pixels' noise, and the centres' calibration Jacobians (N, 3, p;
    :mod:`rig.stereo.calibration_error`, p = 0 for a rig without a calibration covariance),
    the sheets at ``points_cam`` (N, 3) turned by ``R_cam_sheet`` (N, 3, 3), from the
    noise-free pixels of their saddles (as the demo triangulates its targets)."""
    from rig.stereo.targets import triangulate_targets

    s = np.column_stack([layout.saddles(), np.zeros(len(layout.saddles()))])
    X = np.einsum("nij,kj->nki", R_cam_sheet, s) + points_cam[:, None, :]
    uv_l, uv_r = rig.project(X.reshape(-1, 3))
    k = len(s)
    found_l = {i: uv_l[k * i:k * i + k] for i in range(len(points_cam))}
    found_r = {i: uv_r[k * i:k * i + k] for i in range(len(points_cam))}
    tri = triangulate_targets(rig, found_l, found_r, pixel_sigma=pixel_sigma)
    n = len(points_cam)
    cov = np.array([tri[i].covariance for i in range(n)]).reshape(-1, 3, 3)
    G = np.array([tri[i].calibration_jacobian for i in range(n)])
    return cov, G.reshape(n, 3, -1)


def _faces(R_cam_sheet: np.ndarray, points_cam: np.ndarray, centre_cam) -> np.ndarray:
    """Whether each sheet's printed face (its −z side) turns towards a camera centre."""
    return np.einsum("ni,ni->n", R_cam_sheet[:, :, 2], points_cam - centre_cam) > 0


# --------------------------------------------------------------------------------------
# The map
# --------------------------------------------------------------------------------------


def accuracy_map(rig, T_base_cam, cov_reg, tool_robot, *, x=(-1.0, 1.0), y=(-1.0, 1.0),
                 z=(0.3,), spacing: float = 0.02, pixel_sigma: float = 0.08,
                 repeatability: float = 2e-5, tool_marker_offset=(0.16, 0.0, 0.02),
                 facing: str = "up", layout=None, min_depth: float = 0.05) -> AccuracyMap:
    """Evaluate the predicted 1σ of the tool tip over the grid (module docstring).

    Parameters
    ----------
    rig : StereoRig
    T_base_cam : array, shape (4, 4)
        The registration (maps the left camera's frame into the base frame).
    cov_reg : array, shape (9, 9)
        Its covariance (rotation rad, translation m, marker m), see :func:`load_registration`.
    tool_robot : guidance.Puma560
        With the tool (``T_flange_tool``) and the safe workspace the arm runs with.
    x, y : (float, float)
        The grid's extent (m, base frame).
    z : sequence of float
        Heights of the planes (m).
    spacing : float
        Between grid points (m).
    pixel_sigma : float
        1σ of the corner noise (px per coordinate).
    repeatability : float
        1σ of each joint's settling (rad).
    tool_marker_offset : (float, float, float)
        The closed loop's tool marker in the tool frame (m).
    facing : {"up", "rig"}
        How the target sheets lie.
    layout : rig.targets.sheets.TargetLayout, optional
        The target sheet (default: the demo's).
    min_depth : float
        Nearest distance in front of a camera (m).

    Returns
    -------
    AccuracyMap
    """
    from rig.mission.accuracy import (
        closed_loop_tip_covariance,
        open_loop_tip_covariance,
        repeatability_covariance,
        sigma_summary,
    )
    from rig.stereo.calibration_error import (
        gap_calibration_covariance,
        rig_parameter_covariance,
    )
    from rig.targets.sheets import TargetLayout

    layout = layout or TargetLayout()
    xs = _axis(x, spacing, "x")
    ys = _axis(y, spacing, "y")
    zs = np.atleast_1d(np.asarray(z, dtype=float))
    Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
    P = np.stack([X, Y, Z], axis=-1)
    shape = Z.shape
    p = P.reshape(-1, 3)
    n = len(p)
    R, t = np.asarray(T_base_cam, float)[:3, :3], np.asarray(T_base_cam, float)[:3, 3]
    p_cam = (p - t) @ R
    R_sheet = facing_rotations(p_cam, R.T, facing)
    c_right = -rig.R.T @ np.asarray(rig.T, float).reshape(3)  # right centre, left frame
    seen_l = in_image(rig.left, p_cam, min_depth) & _faces(R_sheet, p_cam, np.zeros(3))
    seen_r = (in_image(rig.right, p_cam @ rig.R.T + np.asarray(rig.T, float).reshape(3),
                       min_depth) & _faces(R_sheet, p_cam, c_right))
    goals = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    goals[:, :3, :3], goals[:, :3, 3] = R_FACE_UP, p
    ik = tool_robot.ik_batch(goals)
    reachable = np.asarray(ik.success, bool)
    mask = reachable & seen_l & seen_r
    idx = np.flatnonzero(mask)
    s_open = np.full((n, 3), np.nan)
    s_closed = np.full((n, 3), np.nan)
    n_open, n_closed = np.full(n, np.nan), np.full(n, np.nan)
    marker_seen = np.zeros(n, bool)
    if len(idx):
        cov_t, G_t = sheet_covariances(rig, p_cam[idx], R_sheet[idx], layout, pixel_sigma)
        lever = R_FACE_UP @ np.asarray(tool_marker_offset, float)
        m_cam = p_cam[idx] + R.T @ lever
        R_m = facing_rotations(m_cam, R.T, "rig")
        m_seen = in_both(rig, m_cam, min_depth)
        cov_m, G_m = sheet_covariances(rig, m_cam, R_m, layout, pixel_sigma)
        # the calibration's error: all of it open loop, the unshared part closed loop
        cal = rig_parameter_covariance(rig)
        for j, i in enumerate(idx):
            cov_arm = repeatability_covariance(tool_robot, ik.q[i], repeatability)
            cal_t = G_t[j] @ cal[1] @ G_t[j].T if cal else 0.0
            so = sigma_summary(open_loop_tip_covariance(R, cov_t[j] + cal_t, cov_reg,
                                                        p_cam[i], cov_arm))
            s_open[i], n_open[i] = so["xyz"], so["norm"]
            if m_seen[j]:
                cal_g = gap_calibration_covariance(rig, G_t[j], G_m[j])
                sc = sigma_summary(closed_loop_tip_covariance(R, cov_t[j] + cal_g, cov_m[j],
                                                              cov_reg, lever, cov_arm))
                s_closed[i], n_closed[i] = sc["xyz"], sc["norm"]
        marker_seen[idx] = m_seen
    params = {"spacing_m": spacing, "pixel_sigma_px": pixel_sigma,
              "repeatability_rad": repeatability, "tool": tool_robot.tool[:3, 3].copy(),
              "tool_marker_offset_m": np.asarray(tool_marker_offset, float),
              "facing": facing, "min_depth_m": min_depth,
              "sheet_square_m": layout.square,
              "calibration_covariance": rig_parameter_covariance(rig) is not None}
    return AccuracyMap(xs, ys, zs, P, reachable.reshape(shape), seen_l.reshape(shape),
                       seen_r.reshape(shape), mask.reshape(shape), marker_seen.reshape(shape),
                       s_open.reshape(shape + (3,)), n_open.reshape(shape),
                       s_closed.reshape(shape + (3,)), n_closed.reshape(shape), params)


def _axis(extent, spacing: float, name: str) -> np.ndarray:
    lo, hi = (float(v) for v in extent)
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise ValueError(f"the grid's {name} range must be two finite numbers lo < hi, got "
                         f"{lo}, {hi}")
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"the spacing must be > 0 m, got {spacing}")
    k = int(np.floor((hi - lo) / spacing + 1e-9))
    if k > 2000:
        raise ValueError(f"the grid's {name} range {lo}..{hi} m at {spacing} m spacing has "
                         f"{k + 1} points; take a larger spacing")
    return lo + spacing * np.arange(k + 1)


# --------------------------------------------------------------------------------------
# From and to files
# --------------------------------------------------------------------------------------


def save_map(amap: AccuracyMap, path) -> None:
    """Write ``amap.arrays()`` to ``path`` (.npz, compressed), atomically."""
    from rig.io.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **amap.arrays())


def registered_accuracy_map(rig_path, registration_path, *, tool=(0.0, 0.0, 0.1),
                            table_height: float = 0.05, x=(-1.0, 1.0), y=(-1.0, 1.0),
                            z=None, spacing: float = 0.02, pixel_sigma: float = 0.06,
                            repeatability: float = 2e-5, tool_marker=(0.16, 0.0, 0.02),
                            facing: str = "up"):
    """The map of a rig file and its registration file (what ``rig accuracy`` computes).

    Parameters
    ----------
    rig_path, registration_path : str or Path
        The rig (.yaml/.xml/.json) and its registration JSON (:func:`load_registration`).
    tool : (float, float, float)
        The tool tip on the flange (m).
    table_height : float
        The safe workspace's floor (m, base frame): goals below are forbidden.
    x, y, spacing, pixel_sigma, repeatability, facing
        As :func:`accuracy_map`.
    z : sequence of float, optional
        Heights of the planes (m); default: the table, ``[table_height]``.
    tool_marker : (float, float, float)
        The closed loop's tool marker in the tool frame (m).

    Returns
    -------
    amap : AccuracyMap
    rig : StereoRig
    T_base_cam : ndarray, shape (4, 4)
    robot : guidance.Puma560
        With the tool and the safe workspace the map was computed for.

    Raises
    ------
    RigFileError
        When fewer than half of the registration's marker visits lie in both views of the
        rig: the two files do not belong together.
    """
    from guidance import Puma560, SafeWorkspace
    from rig.io.rigfiles import load_rig

    rig = load_rig(rig_path)
    T_flange_tool = np.eye(4)
    T_flange_tool[:3, 3] = tool
    robot = Puma560(tool=T_flange_tool, safe_workspace=SafeWorkspace(z_min=table_height))
    T, cov = load_registration(registration_path, robot)
    seen = visits_in_view(rig, T, registration_path, robot)
    if seen < 0.5:
        raise RigFileError(f"{registration_path}: only {100 * seen:.0f} % of its marker visits "
                           f"lie in both views of {rig_path}: the registration was not made "
                           "with this rig; pass the pair from one calibration and registration",
                           registration_path)
    amap = accuracy_map(rig, T, cov, robot, x=x, y=y, z=list(z) if z else [table_height],
                        spacing=spacing, pixel_sigma=pixel_sigma, repeatability=repeatability,
                        tool_marker_offset=tool_marker, facing=facing)
    return amap, rig, T, robot
