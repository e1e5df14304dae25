"""What each stage logs into a rerun :class:`rig.viz.recording.Recording`.

World frame: the robot base frame, Z up (``RIGHT_HAND_Z_UP``).  Without a robot (``rig
calibrate`` on a user's data) the world is the left camera frame turned Z up:
``T_WORLD_LEFT_DEFAULT`` maps camera x (right) to world x, camera z (forward) to world y and
camera y (down) to world −z.

Entities
--------
- ``rig/left``, ``rig/right``: Transform3D + Pinhole (K of the calibration), images on the
  ``frame`` timeline at ``rig/{cam}/image``, with ``detected`` (green), ``reprojected``
  (red) corners and ``residuals`` arrows ×``exaggerate``.
- ``board``: the board pose and its points on the ``frame`` timeline.
- ``plots/per_view_rms/{left,right}``: per-view RMS on ``frame``.
- ``plots/residuals/{left,right}``: histogram of the residual norms (px).
- ``plots/stage1_vs_stage2/{left,right}/{fx,fy,cx,cy}``: stage-1 (initial) and final value.
- ``log/calibration``: text entries (summary, rejected frames with their reason).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calibration.poses import check_transform, stereo_right_pose, transform_from_rvec
from rig.viz.recording import Recording

T_WORLD_LEFT_DEFAULT = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])


def default_blueprint():
    """The viewer layout of the recordings: the 3-D world, both camera views, the plots
    (in tabs) and the text log."""
    import rerun.blueprint as rrb

    plots = rrb.Tabs(
        rrb.TimeSeriesView(origin="/plots/per_view_rms", name="per-view RMS (px)"),
        rrb.BarChartView(origin="/plots/residuals/left", name="residuals left (px)"),
        rrb.BarChartView(origin="/plots/residuals/right", name="residuals right (px)"),
        rrb.TimeSeriesView(origin="/plots/stage1_vs_stage2", name="stage 1 vs stage 2"),
        rrb.TimeSeriesView(origin="/plots/joints", name="joints (rad)"),
        rrb.TimeSeriesView(origin="/plots/drive_state", name="drive states"),
        rrb.TimeSeriesView(origin="/plots/ik", name="IK error (m)"),
        rrb.TimeSeriesView(origin="/plots/guidance", name="tool-tip error (mm)"),
        rrb.TimeSeriesView(origin="/plots/tool_tip", name="tracking (mm)"),
    )
    cameras = rrb.Horizontal(rrb.Spatial2DView(origin="/rig/left", name="left camera"),
                             rrb.Spatial2DView(origin="/rig/right", name="right camera"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/", name="world (robot base, Z up)"),
            rrb.Vertical(cameras, plots, rrb.TextLogView(origin="/log", name="log"),
                         row_shares=[2, 2, 1]),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def _read_gray(name: str):
    import cv2

    p = Path(name)
    if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm") and \
            p.is_file():
        return cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    return None


def log_rig_calibration(rec: Recording, rc, T_world_left=None, log_images: bool = True,
                        exaggerate: float = 20.0, images=None) -> None:
    """Log a :class:`rig.pipeline.RigCalibration` (cameras, views, residuals, plots, text).

    Parameters
    ----------
    rec : Recording
    rc : RigCalibration
    T_world_left : array, shape (4, 4), optional
        Pose of the left camera in the world (default :data:`T_WORLD_LEFT_DEFAULT`).
    log_images : bool
        Read the kept frames' images back from disk (image-folder inputs) and log them.
    images : dict, optional
        ``{frame: (left_image, right_image)}`` to log instead of reading files.
    """
    T_wl = (T_WORLD_LEFT_DEFAULT if T_world_left is None
            else check_transform(T_world_left, name="T_world_left"))
    s = rc.stereo
    rig = rc.rig
    T_wr = stereo_right_pose(T_wl, rig.R, rig.T)
    rec.log_camera("left", rig.left, T_wl)
    rec.log_camera("right", rig.right, T_wr)
    board_pts = rc.detections.board.object_points()
    for k, view in enumerate(rc.detections.views):
        f = int(view.frame)
        ims = images.get(f) if images else None
        if ims is None and log_images:
            ims = (_read_gray(view.names[0]), _read_gray(view.names[1]))
        if ims is not None:
            for cam, im in zip(("left", "right"), ims, strict=True):
                if im is not None:
                    rec.log_image(cam, im, frame=f)
        rec.log_corners("left", f, view.left, view.left - s.residuals_left[k], exaggerate)
        rec.log_corners("right", f, view.right, view.right - s.residuals_right[k], exaggerate)
        rec.log_board_pose(f, T_wl @ transform_from_rvec(s.rvecs[k], s.tvecs[k]), board_pts)
        rec.log_scalar("plots/per_view_rms/left", s.per_view_rms[k, 0], frame=f)
        rec.log_scalar("plots/per_view_rms/right", s.per_view_rms[k, 1], frame=f)
    for cam, res in (("left", s.residuals_left), ("right", s.residuals_right)):
        rec.log_histogram(f"plots/residuals/{cam}",
                          np.linalg.norm(np.concatenate(res), axis=1), bins=40)
    for cam, mono, final in (("left", s.mono_left, s.left), ("right", s.mono_right, s.right)):
        for i, name in enumerate(("fx", "fy", "cx", "cy")):
            rec.log_scalar(f"plots/stage1_vs_stage2/{cam}/{name}",
                           [mono.stage1.params[i], final.params[i]], frame=0)
    rec.log_text("log/calibration", "detection: " + rc.detections.summary())
    for f, reason in rc.detections.rejected:
        rec.log_text("log/calibration", f"rejected frame {f}: {reason}", level="WARN",
                     frame=int(f))
    rec.log_text("log/calibration", s.summary())


def log_registration(rec: Recording, reg, p_cam, marker_true, images=None, T_world_left=None,
                     visit_times=None) -> None:
    """Marker observations of the hand–eye registration, in the world (base) frame.

    ``registration/marker/triangulated`` (the rig's measurements mapped by the estimated
    ``T_base_cam``), ``registration/marker/true`` (ground truth, when known),
    ``registration/residuals`` (arrows ×20), and the visit images at
    ``registration/{cam}`` on ``sim_time`` at the moment the arm reached each visit.
    """
    T = check_transform(reg.T_base_cam if T_world_left is None else T_world_left,
                        name="T_world_left")
    P = np.asarray(p_cam, float) @ T[:3, :3].T + T[:3, 3]
    labels = [f"visit {i}" for i in range(len(P))]
    rec.log_points3d("registration/marker/triangulated", P, colors=[0, 160, 255],
                     radii=0.006, labels=labels)
    if marker_true is not None and len(marker_true):
        rec.log_points3d("registration/marker/true", marker_true, colors=[255, 255, 255],
                         radii=0.004)
    import rerun as rr

    # residuals ×20 for visibility
    rec.log("registration/residuals",
            rr.Arrows3D(origins=P, vectors=-np.asarray(reg.residuals) * 20.0,
                        colors=[255, 200, 0]), static=True)
    for i, pair in (images or {}).items():
        t = float(visit_times[i]) if visit_times is not None else float(i)
        for cam, im in zip(("left", "right"), pair, strict=True):
            rec.log(f"registration/{cam}", rr.Image(im), t=t)
    rec.log_text("log/registration",
                 f"{reg.n_visits} visits: residual rms {1000 * reg.rms:.3f} mm, max "
                 f"{1000 * reg.max_residual:.3f} mm; marker offset "
                 f"{np.round(1000 * reg.marker_flange, 2).tolist()} mm ± "
                 f"{np.round(1000 * reg.sigma_marker, 2).tolist()}")


def log_targets(rec: Recording, found: dict, T_base_cam, T_base_targets=None,
                images=None) -> None:
    """Triangulated targets (with 3σ ellipsoids) and the true ones, in the base frame."""
    T = check_transform(T_base_cam, name="T_base_cam")
    ids = sorted(found)
    if ids:
        X = np.array([found[k].X_left for k in ids]) @ T[:3, :3].T + T[:3, 3]
        cov = np.array([T[:3, :3] @ found[k].covariance @ T[:3, :3].T for k in ids])
        rec.log_points3d("targets/triangulated", X, colors=[255, 80, 80], radii=0.006,
                         labels=[f"target {k}" for k in ids])
        rec.log_ellipsoids("targets/uncertainty", X, cov, n_sigma=3.0, colors=[255, 80, 80])
    if T_base_targets:
        k_true = sorted(T_base_targets)
        rec.log_points3d("targets/true", np.array([T_base_targets[k][:3, 3] for k in k_true]),
                         colors=[255, 255, 255], radii=0.004,
                         labels=[f"true {k}" for k in k_true])
    if images is not None:
        import rerun as rr

        for cam, im in zip(("left", "right"), images, strict=True):
            rec.log(f"targets/images/{cam}", rr.Image(im), static=True)
    for k in ids:
        t = found[k]
        rec.log_text("log/targets", f"target {k}: camera frame "
                     f"{np.round(t.X_left, 4).tolist()} m, reprojection "
                     f"{t.reprojection_error:.3f} px, 1σ "
                     f"{np.round(1000 * np.sqrt(np.diag(t.covariance)), 3).tolist()} mm")


JOINTS = [f"joint{i}" for i in range(1, 7)]


def log_guidance(rec: Recording, robot, record: dict, moves: list, urdf_path,
                 t_visit=(), max_samples: int = 1500) -> None:
    """The arm over ``sim_time``: URDF (static), joint transforms, tool-tip paths, plots.

    ``record`` is :meth:`guidance.commander.MoveRecord.arrays` (per bus cycle ``t``,
    ``q_commanded``, ``q_reported``, ``statusword``, …); ``moves`` the demo's per-target
    dicts.
    """
    from guidance.cia402 import state_from_statusword

    rec.log_robot_urdf(urdf_path)
    t = record["t"]
    if len(t) == 0:
        return
    step = max(1, int(np.ceil(len(t) / max_samples)))
    idx = np.arange(0, len(t), step)
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    tip_cmd = robot.fk_batch(record["q_commanded"][idx])[:, :3, 3]
    tip_rep = robot.fk_batch(record["q_reported"][idx])[:, :3, 3]
    rec.log_path3d("robot/tool_path/commanded", tip_cmd, color=[80, 160, 255], radius=0.002)
    rec.log_path3d("robot/tool_path/reported", tip_rep, color=[80, 255, 120], radius=0.001)
    sw = record["statusword"]
    for j, k in enumerate(idx):
        tk = float(t[k])
        q = record["q_reported"][k]
        rec.log_joint_transforms(JOINTS, q, tk)
        rec.log_points3d("robot/tool_tip", tip_rep[j][None], colors=[80, 255, 120],
                         radii=0.008, t=tk)
        rec.log_scalar("plots/joints/reported_rad", q, t=tk)
        rec.log_scalar("plots/joints/commanded_rad", record["q_commanded"][k], t=tk)
        rec.log_scalar("plots/drive_state",
                       [int(state_from_statusword(int(s))) for s in sw[k]], t=tk)
        rec.log_scalar("plots/tool_tip/commanded_minus_reported_mm",
                       1000 * np.linalg.norm(tip_cmd[j] - tip_rep[j]), t=tk)
    for tv in t_visit:
        rec.log_text("log/registration", "marker visit reached", t=float(tv))
    for m in moves:
        rec.log_scalar("plots/ik/position_error_m", m["ik_position_error"], t=m["t_end"])
        rec.log_scalar("plots/guidance/tool_tip_error_mm", m["tool_tip_error_mm"],
                       t=m["t_end"])
        rec.log_text("log/guidance", f"target {m['target']}: reached, tool tip "
                     f"{m['tool_tip_error_mm']:.3f} mm from the true target "
                     f"(arrival {1e6 * m['arrival_error']:.1f} µm, {m['branch']})",
                     t=m["t_end"])


def log_closed_loop(rec: Recording, loop_steps: dict, moves: list) -> None:
    """Each observation of the closed loop on ``sim_time``: the views at
    ``closed_loop/{left,right}``, the measured tool tip and target (base frame) at
    ``closed_loop/tool_tip`` and ``closed_loop/target``, the gap at ``closed_loop/gap``,
    its norm at ``plots/guidance/gap_mm``, and a line per observation in ``log/guidance``.

    ``loop_steps``: per target, the observations of :func:`rig.demo.close_the_loop`
    (dicts with ``t``, ``images`` and, when both sheets were seen, ``gap_base``,
    ``tip_base``, ``target_base``, m); ``moves``: the demo's per-target dicts.
    """
    import rerun as rr

    status = {m["target"]: m for m in moves}
    for k, steps in loop_steps.items():
        for i, s in enumerate(steps):
            t = float(s["t"])
            for cam, im in zip(("left", "right"), s["images"], strict=True):
                rec.log(f"closed_loop/{cam}", rr.Image(im), t=t)
            if "gap_base" not in s:
                rec.log_text("log/guidance", f"target {k}, look {i}: the tool marker or the "
                             "target not seen", level="WARN", t=t)
                continue
            gap = np.asarray(s["gap_base"], float)
            rec.log_points3d("closed_loop/tool_tip", np.asarray(s["tip_base"])[None],
                             colors=[255, 160, 0], radii=0.004, t=t)
            rec.log_points3d("closed_loop/target", np.asarray(s["target_base"])[None],
                             colors=[255, 80, 80], radii=0.004, t=t)
            rec.log("closed_loop/gap", rr.Arrows3D(origins=np.asarray(s["tip_base"])[None],
                                                   vectors=(gap * 20.0)[None],
                                                   colors=[255, 200, 0]), t=t)
            rec.log_scalar("plots/guidance/gap_mm", 1000 * float(np.linalg.norm(gap)), t=t)
            rec.log_text("log/guidance", f"target {k}, look {i}: measured gap "
                         f"{np.round(1000 * gap, 3).tolist()} mm (|·| "
                         f"{1000 * np.linalg.norm(gap):.3f} mm)", t=t)
        m = status.get(k)
        if m is not None:
            rec.log_text("log/guidance", f"target {k}: {m['loop_status']}; open loop "
                         f"{m['open_loop_error_mm']:.3f} mm → {m['tool_tip_error_mm']:.3f} mm "
                         f"from the true target after {m['corrections']} corrections",
                         t=float(m["t_end"]))
