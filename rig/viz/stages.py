"""What each stage logs into a rerun :class:`rig.viz.recording.Recording`.

World frame: the robot base frame, Z up (``RIGHT_HAND_Z_UP``).  Without a robot (``rig
calibrate`` on a user's data) the world is the left camera frame turned Z up:
``T_WORLD_LEFT_DEFAULT`` maps camera x (right) to world x, camera z (forward) to world y and
camera y (down) to world −z.

Entities
--------
- ``rig/left``, ``rig/right``: Transform3D + Pinhole (K of the calibration).  Their images
  at ``rig/{cam}/image``: the calibration frames on the ``frame`` timeline, with
  ``detected`` (green), ``reprojected`` (red) corners and ``residuals`` arrows
  ×``exaggerate``; the registration visits and the targets' pair on ``sim_time``.  Every
  image is under a pinhole, so the 3-D view draws it in its camera's frustum (an image
  without one puts an error badge on the 3-D view).
- ``board``: the board pose and its points on the ``frame`` timeline.
- ``plots/per_view_rms/{left,right}``: per-view RMS on ``frame``.
- ``plots/residuals/{left,right}``: histogram of the residual norms (px).
- ``plots/stage1_vs_stage2/{left,right}``: bars of final − stage-1 (initial) fx, fy, cx, cy
  (px); both values are in the log.
- ``registration/marker/…``, ``targets/…`` (base frame): only the targets' labels
  (``T{id}``) are drawn in the 3-D view; the visits' and true targets' labels show on
  hover, so that they do not pile up.
- ``calibration/{camera}/uncertainty``: the projection-uncertainty heat map of the camera
  (static Image, :func:`log_uncertainty_maps`; the PNG's colours, its figures in the log).
- ``log/…``: text entries, each on the timeline of its moment (a text without a time would
  be shown on no timeline): the calibration's on ``frame``, the arm's on ``sim_time``.

The layout of these entities (the views, the plot tabs, the timeline the viewer opens on) is
in :mod:`rig.viz.layout`; its names are also importable from here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from calibration.poses import (
    check_transform,
    rotation_from_rvec,
    rvec_from_rotation,
    stereo_right_pose,
    transform_from_rvec,
)
from rig.viz.layout import (  # noqa: F401 - the layout of these entities, importable here
    CALIBRATION_PLOTS,
    ROBOT_PLOTS,
    default_blueprint,
    default_layout,
)
from rig.viz.recording import (
    CAMERA_COLORS,
    DETECTED_STYLE,
    PIXEL_OFFSET,
    Recording,
    ellipsoid_axes,
)

#: Depth of the camera frustums drawn in the 3-D view (m), and the widest their image plane
#: may be (m): a fisheye's plane 15 cm ahead would be 60 cm wide and hide the board.
FRUSTUM_DEPTH = 0.15
FRUSTUM_WIDTH = 0.15
T_WORLD_LEFT_DEFAULT = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])


def frustum_depth(camera, depth: float = FRUSTUM_DEPTH) -> float:
    """Distance (m) of ``camera``'s image plane in the 3-D view: ``depth``, nearer for a wide
    lens so that the plane is at most :data:`FRUSTUM_WIDTH` wide (``width · fx / w``)."""
    fx, w = float(np.asarray(camera.K)[0, 0]), float(camera.image_size[0])
    return float(min(depth, FRUSTUM_WIDTH * fx / w)) if fx > 0 and w > 0 else depth


def _log_series_style(rec: Recording, path: str, camera: str) -> None:
    """The line of ``camera``'s series at ``path`` in its colour (:data:`CAMERA_COLORS`),
    named for the camera (static: it styles every point of the series)."""
    rec.log(path, rr.SeriesLines(colors=[CAMERA_COLORS[camera]], names=[camera], widths=[2.0]),
            static=True)


def _read_gray(name: str):
    import cv2

    p = Path(name)
    if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm") and \
            p.is_file():
        return cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    return None


def log_rig_calibration(rec: Recording, rc, T_world_left=None, log_images: bool = True,
                        exaggerate: float = 20.0, images=None,
                        sim_time: float | None = None) -> None:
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
    sim_time : float, optional
        Also log the last calibration images on ``sim_time`` at this time (the demo's 0):
        a camera view on ``sim_time`` shows the latest image at or before its cursor, and
        was empty ("No data available") until the arm's first visit.
    """
    T_wl = (T_WORLD_LEFT_DEFAULT if T_world_left is None
            else check_transform(T_world_left, name="T_world_left"))
    s = rc.stereo
    rig = rc.rig
    T_wr = stereo_right_pose(T_wl, rig.R, rig.T)
    # Frustums 15 cm deep: the images are seen in the 3-D view at the rig's scale.
    rec.log_camera("left", rig.left, T_wl, image_plane_distance=frustum_depth(rig.left))
    rec.log_camera("right", rig.right, T_wr, image_plane_distance=frustum_depth(rig.right))
    board_pts = rc.detections.board.object_points()
    last_images: dict = {}
    for k, view in enumerate(rc.detections.views):
        f = int(view.frame)
        ims = images.get(f) if images else None
        if ims is None and log_images:
            ims = (_read_gray(view.names[0]), _read_gray(view.names[1]))
        if ims is not None:
            for cam, im in zip(("left", "right"), ims, strict=True):
                if im is not None:
                    rec.log_image(cam, im, frame=f)
                    last_images[cam] = im
        rec.log_corners("left", f, view.left, view.left - s.residuals_left[k], exaggerate)
        rec.log_corners("right", f, view.right, view.right - s.residuals_right[k], exaggerate)
        rec.log_board_pose(f, T_wl @ transform_from_rvec(s.rvecs[k], s.tvecs[k]), board_pts)
        rec.log_scalar("plots/per_view_rms/left", s.per_view_rms[k, 0], frame=f)
        rec.log_scalar("plots/per_view_rms/right", s.per_view_rms[k, 1], frame=f)
    if sim_time is not None:
        for cam, im in last_images.items():
            rec.log_image(cam, im, t=float(sim_time))
    for cam, res in (("left", s.residuals_left), ("right", s.residuals_right)):
        _log_series_style(rec, f"plots/per_view_rms/{cam}", cam)
        rec.log_histogram(f"plots/residuals/{cam}",
                          np.linalg.norm(np.concatenate(res), axis=1), bins=40,
                          color=CAMERA_COLORS[cam])
    # On the frame timeline (at its start): text without a time is shown on no timeline.
    rec.log_text("log/calibration", "detection: " + rc.detections.summary(), frame=0)
    _log_stage_change(rec, (("left", s.mono_left, s.left), ("right", s.mono_right, s.right)))
    for f, reason in rc.detections.rejected:
        rec.log_text("log/calibration", f"rejected frame {f}: {reason}", level="WARN",
                     frame=int(f))
    if getattr(rc, "lens_selection", None) is not None:
        rec.log_text_rows("log/calibration", rc.lens_selection.table(), frame=0)
    rec.log_text_rows("log/calibration", s.summary(views=False), frame=0)
    log_rejected_corners(rec, rig.meta.get("corners_rejected", []), rc.detections.views,
                         board_pts)
    R_rl = np.asarray(rig.R, float)
    poses = {"left": {int(v.frame): (s.rvecs[k], s.tvecs[k])
                      for k, v in enumerate(rc.detections.views)},
             "right": {int(v.frame): (rvec_from_rotation(R_rl @ rotation_from_rvec(s.rvecs[k])),
                                      R_rl @ np.ravel(s.tvecs[k]) + np.ravel(rig.T))
                       for k, v in enumerate(rc.detections.views)}}
    log_dropped_corners(rec, rc.detections.drops, {"left": rig.left, "right": rig.right},
                        poses, board_pts)


def log_camera_calibration(rec: Recording, cc, T_world_cam=None, log_images: bool = True,
                           exaggerate: float = 20.0) -> None:
    """Log a :class:`rig.monocular.CameraCalibration` (the camera, views, residuals, text).

    The camera is ``camera`` (``rig/camera/image``), at ``T_world_cam`` (default
    :data:`T_WORLD_LEFT_DEFAULT`); the rest as :func:`log_rig_calibration`.
    """
    T_wc = (T_WORLD_LEFT_DEFAULT if T_world_cam is None
            else check_transform(T_world_cam, name="T_world_cam"))
    r = cc.result
    rec.log_camera("camera", r.camera, T_wc, image_plane_distance=frustum_depth(r.camera))
    board_pts = cc.detections.board.object_points()
    for k, view in enumerate(cc.detections.views):
        f = int(view.frame)
        im = _read_gray(view.name) if log_images else None
        if im is not None:
            rec.log_image("camera", im, frame=f)
        rec.log_corners("camera", f, view.corners, view.corners - r.residuals[k], exaggerate)
        rec.log_board_pose(f, T_wc @ transform_from_rvec(r.rvecs[k], r.tvecs[k]), board_pts)
        rec.log_scalar("plots/per_view_rms/camera", r.per_view_rms[k], frame=f)
    _log_series_style(rec, "plots/per_view_rms/camera", "camera")
    rec.log_histogram("plots/residuals/camera",
                      np.linalg.norm(np.concatenate(r.residuals), axis=1), bins=40,
                      color=CAMERA_COLORS["camera"])
    rec.log_text("log/calibration", "detection: " + cc.detections.summary(), frame=0)
    _log_stage_change(rec, (("camera", r, r.camera),))
    for f, reason in cc.detections.rejected:
        rec.log_text("log/calibration", f"rejected frame {f} ({cc.detections.names[f]}): "
                     f"{reason}", level="WARN", frame=int(f))
    if getattr(cc, "lens_selection", None) is not None:
        rec.log_text_rows("log/calibration", cc.lens_selection.table(), frame=0)
    rec.log_text_rows("log/calibration", r.summary(views=False), frame=0)
    log_rejected_corners(rec, cc.meta["corners_rejected"], cc.detections.views, board_pts)
    poses = {int(v.frame): (r.rvecs[k], r.tvecs[k]) for k, v in enumerate(cc.detections.views)}
    log_dropped_corners(rec, cc.detections.drops, {"camera": r.camera}, {"camera": poses},
                        board_pts)


def log_uncertainty_maps(rec: Recording, maps: list[dict]) -> None:
    """The projection-uncertainty maps of a calibration
    (:func:`rig.quality.uncertainty.uncertainty_map`): each camera's heat map as a static
    image at ``calibration/{camera}/uncertainty`` (the PNG's colour map and log scale), its
    figures as a text entry."""
    from rig.quality.uncertainty import map_rgb, summary_lines

    for m in maps:
        rgb, (lo, hi) = map_rgb(m)
        rec.log(f"calibration/{m['camera']}/uncertainty", rr.Image(rgb), static=True)
        # the summary's own line: a fisheye's image corners lie beyond its image circle
        # (no corner figure), a distance may be infinity
        rec.log_text("log/calibration", f"{summary_lines(m)[0]}; colours {lo:.2g} … "
                     f"{hi:.2g} px, log scale", frame=0)


def log_rejected_corners(rec: Recording, rejected: list[dict], views, board_pts=None) -> None:
    """The corners a robust loss rejected: a WARN text entry each, and magenta points in
    ``rig/{camera}/image/rejected`` at their frames.

    Parameters
    ----------
    rejected : list of dict
        ``{"camera", "frame", "corner", "residual_px", "name"}`` (``meta["corners_rejected"]``).
    views : list
        The calibrated views: ``frame``, ``ids`` and the pixels, as ``left``/``right``
        (stereo) or ``corners`` (one camera), shape (M, 2).
    """
    by_frame = {int(v.frame): v for v in views}
    groups: dict[tuple[str, int], list] = {}
    for d in rejected:
        rec.log_text("log/calibration", f"rejected corner {d['corner']} of {d['camera']} "
                     f"frame {d['frame']} ({d['name']}): residual {d['residual_px']:.2f} px",
                     level="WARN", frame=int(d["frame"]))
        groups.setdefault((d["camera"], int(d["frame"])), []).append(int(d["corner"]))
    for (cam, f), ids in groups.items():
        v = by_frame[f]
        uv = getattr(v, cam) if cam in ("left", "right") else v.corners
        uv = uv[np.searchsorted(v.ids, ids)]
        rec.log(f"rig/{cam}/image/rejected",
                rr.Points2D(uv + PIXEL_OFFSET, colors=[255, 0, 255], radii=-4.0,
                            labels=[f"#{i}" for i in ids]), frame=f)
    # The viewer shows the latest points at or before the current frame: without a clear,
    # a frame's rejected corners stayed drawn over every later frame's image.
    for cam in {c for c, _ in groups}:
        for f in sorted(by_frame):
            if (cam, f) not in groups:
                rec.log(f"rig/{cam}/image/rejected", rr.Clear(recursive=False), frame=f)


def log_dropped_corners(rec: Recording, drops, cameras: dict, poses: dict,
                        board_pts: np.ndarray) -> None:
    """The corners the detector dropped in the kept views (:mod:`rig.detection.drops`): a
    text entry per camera and frame naming each corner and its reason, and cyan squares in
    ``rig/{camera}/image/dropped``, labelled ``#id`` (the reason is in the text entry), where
    the calibrated camera puts the corner at the view's pose (the detector keeps no position
    of a dropped corner; the grid's prediction through the calibration stands in; one
    outside the image is in the text only).

    Parameters
    ----------
    drops : Drops or None
    cameras : dict
        ``{camera: CameraModel}`` (``"left"``/``"right"`` or ``"camera"``).
    poses : dict
        ``{camera: {frame: (rvec, tvec)}}``, board in that camera's frame.
    board_pts : array, shape (N, 3)
    """
    if drops is None:
        return
    rec.log_text("log/calibration", drops.summary_line(), frame=0)
    groups: dict[tuple[str, int], list] = {}
    for d in drops.corners:
        groups.setdefault((d.camera, d.frame), []).append(d)
    for (cam, f), ds in groups.items():
        rec.log_text("log/calibration", f"{cam} frame {f} ({ds[0].name}): dropped "
                     + "; ".join(f"corner {d.corner} ({d.reason})" for d in ds),
                     level="WARN", frame=f)
        if cam not in cameras or f not in poses.get(cam, {}):
            continue
        ids = np.array([d.corner for d in ds])
        uv = cameras[cam].project_points(board_pts[ids], *poses[cam][f])
        w, h = cameras[cam].image_size
        inside = np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= -0.5) & (uv[:, 1] >= -0.5) \
            & (uv[:, 0] < w - 0.5) & (uv[:, 1] < h - 0.5)
        if inside.any():
            rec.log(f"rig/{cam}/image/dropped",
                    # half_sizes count the boxes (rerun's required component): one each
                    rr.Boxes2D(centers=uv[inside] + PIXEL_OFFSET,
                               half_sizes=np.full((int(inside.sum()), 2), 5.0),
                               colors=[0, 200, 255],
                               # the id only: a wide lens drops runs of neighbours whose
                               # reasons would cover each other; the reasons are in the log
                               labels=[f"#{d.corner}"
                                       for d, ok in zip(ds, inside, strict=True) if ok]),
                    frame=f)
        else:
            rec.log(f"rig/{cam}/image/dropped", rr.Clear(recursive=False), frame=f)
    # as the rejected corners: cleared at every other kept frame, else drawn over them
    for cam in {c for c, _ in groups}:
        for f in sorted(poses.get(cam, {})):
            if (cam, f) not in groups:
                rec.log(f"rig/{cam}/image/dropped", rr.Clear(recursive=False), frame=f)


def _log_stage_change(rec: Recording, cameras) -> None:
    """Stage 2 − stage 1 of fx, fy, cx, cy (px) per camera: grouped bars (left at
    x = 0…3 − 0.2, right + 0.2), and both values in the log.

    ``cameras``: ``(name, mono, final)`` with ``mono.stage1.params`` and ``final.params``
    starting with fx, fy, cx, cy.  Bars, not time series: one value per parameter would be
    a single, invisible point of a line plot.
    """
    import rerun as rr

    names = ("fx", "fy", "cx", "cy")
    for j, (cam, mono, final) in enumerate(cameras):
        p1 = np.asarray(mono.stage1.params[:4], float)
        p2 = np.asarray(final.params[:4], float)
        rec.log(f"plots/stage1_vs_stage2/{cam}",
                rr.BarChart(p2 - p1, abscissa=np.arange(4) + (0.4 * j - 0.2),
                            widths=np.full(4, 0.4), color=CAMERA_COLORS.get(cam)),
                static=True)
        rec.log_text("log/calibration", f"{cam} stage 1 → stage 2: " + ", ".join(
            f"{n} {a:.2f} → {b:.2f}" for n, a, b in zip(names, p1, p2, strict=True)) + " px",
            frame=0)


def log_registration(rec: Recording, reg, p_cam, marker_true, images=None, T_world_left=None,
                     visit_times=None) -> None:
    """Marker observations of the hand–eye registration, in the world (base) frame.

    ``registration/marker/triangulated`` (the rig's measurements mapped by the estimated
    ``T_base_cam``; labels ``v{i}`` kept off the 3-D view, shown on hover or selection),
    ``registration/marker/true`` (ground truth, when known), ``registration/residuals``
    (arrows ×20), and the visit images in the camera views (``rig/{cam}/image``, under the
    cameras' pinholes) on ``sim_time`` at the moment the arm reached each visit.
    """
    T = check_transform(reg.T_base_cam if T_world_left is None else T_world_left,
                        name="T_world_left")
    P = np.asarray(p_cam, float) @ T[:3, :3].T + T[:3, 3]
    rec.log_points3d("registration/marker/triangulated", P, colors=[0, 160, 255],
                     radii=0.006, labels=[f"v{i}" for i in range(len(P))], show_labels=False)
    if marker_true is not None and len(marker_true):
        rec.log_points3d("registration/marker/true", marker_true, colors=[255, 255, 255],
                         radii=0.004)
    import rerun as rr

    # residuals ×20 for visibility
    rec.log("registration/residuals",
            rr.Arrows3D(origins=P, vectors=-np.asarray(reg.residuals) * 20.0,
                        colors=[255, 200, 0]), static=True)
    times = [float(visit_times[i]) if visit_times is not None else float(i)
             for i in (images or {})]
    for t, pair in zip(times, (images or {}).values(), strict=True):
        for cam, im in zip(("left", "right"), pair, strict=True):
            rec.log_image(cam, im, t=t)
    rec.log_text("log/registration",
                 f"{reg.n_visits} visits: residual rms {1000 * reg.rms:.3f} mm, max "
                 f"{1000 * reg.max_residual:.3f} mm; marker offset "
                 f"{np.round(1000 * reg.marker_flange, 2).tolist()} mm ± "
                 f"{np.round(1000 * reg.sigma_marker, 2).tolist()}",
                 t=max(times) if times else None)


def log_targets(rec: Recording, found: dict, T_base_cam, T_base_targets=None,
                images=None, t: float | None = None) -> None:
    """Triangulated targets (with 3σ ellipsoids) and the true ones, in the base frame.

    Labels: ``T{id}`` on the triangulated targets (drawn), ``true {id}`` on the true ones
    (kept off the 3-D view: they sit on the triangulated ones).  ``images`` (left, right) go
    to the camera views at ``sim_time = t`` (required with images: the moment they were
    taken), like the registration's visit images.
    """
    if images is not None and t is None:
        raise ValueError("log_targets: pass t, the sim_time at which the images were taken")
    T = check_transform(T_base_cam, name="T_base_cam")
    ids = sorted(found)
    if ids:
        X = np.array([found[k].X_left for k in ids]) @ T[:3, :3].T + T[:3, 3]
        cov = np.array([T[:3, :3] @ found[k].covariance @ T[:3, :3].T for k in ids])
        rec.log_points3d("targets/triangulated", X, colors=[255, 80, 80], radii=0.006,
                         labels=[f"T{k}" for k in ids])
        rec.log_ellipsoids("targets/uncertainty", X, cov, n_sigma=3.0, colors=[255, 80, 80])
    if T_base_targets:
        k_true = sorted(T_base_targets)
        rec.log_points3d("targets/true", np.array([T_base_targets[k][:3, 3] for k in k_true]),
                         colors=[255, 255, 255], radii=0.004,
                         labels=[f"true {k}" for k in k_true], show_labels=False)
    for cam, im in zip(("left", "right"), images if images is not None else (), strict=True):
        rec.log_image(cam, im, t=t)
    for k in ids:
        tk = found[k]
        rec.log_text("log/targets", f"target {k}: camera frame "
                     f"{np.round(tk.X_left, 4).tolist()} m, reprojection "
                     f"{tk.reprojection_error:.3f} px, 1σ "
                     f"{np.round(1000 * np.sqrt(np.diag(tk.covariance)), 3).tolist()} mm", t=t)


#: Colours of the arm's six joints in the joint plots (the commanded and the reported value
#: of a joint in one colour).
JOINT_COLORS = ((230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
                (145, 30, 180))


def _log_joint_series(rec: Recording, joint_names) -> None:
    """Name the joint series as the arm (its URDF) names its joints, one colour per joint:
    ``plots/joints/reported_rad`` ``joint1`` …, ``plots/joints_commanded/commanded_rad``
    ``joint1 commanded`` … (a view of their own: rerun lists hidden series in the legend
    too, and twelve rows would fill the plot), ``plots/drive_state`` ``joint1`` …."""
    names = list(joint_names)
    colors = [JOINT_COLORS[i % len(JOINT_COLORS)] for i in range(len(names))]
    for path, labels in (("plots/joints/reported_rad", names), ("plots/drive_state", names),
                         ("plots/joints_commanded/commanded_rad",
                          [f"{n} commanded" for n in names])):
        rec.log(path, rr.SeriesLines(colors=colors, names=labels), static=True)


def truth_of(moves) -> str:
    """What the tool tip's error is measured from: the demo knows where its targets truly
    are; rig guide only the goal it was given."""
    known = moves and all(getattr(m, "true_base", None) is not None for m in moves)
    return "the true target" if known else "the goal"


def log_guidance(rec: Recording, robot, record, moves: list, t_visit=(),
                 max_samples: int = 1500) -> None:
    """The arm over ``sim_time``: URDF (static), joint transforms, tool-tip paths, plots.

    Parameters
    ----------
    rec : Recording
    robot : guidance.Puma560
        The arm as commanded (its tool, its URDF: :meth:`Recording.log_robot_urdf`).
    record : guidance.MoveRecord or guidance.GuidanceReport
        Per bus cycle: ``t`` (K,), ``q_commanded``, ``q_reported`` (K, 6), ``statusword``.
    moves : list of guidance.MoveReport or the demo's moves
        Report objects with ``target`` (a label), ``t_start``, ``t_end``,
        ``ik_position_error`` (m), ``arrival_error`` (m), ``tool_tip_error_mm``, ``branch``.
    t_visit : sequence of float
        Bus times of the registration's marker visits.
    max_samples : int
        At most this many cycles are drawn.
    """
    from guidance.cia402 import state_from_statusword

    rec.log_robot_urdf(robot)
    joints = list(robot.joint_names)
    _log_joint_series(rec, joints)
    record = {"t": np.asarray(record.t, float),
              "q_commanded": np.asarray(record.q_commanded, float).reshape(-1, 6),
              "q_reported": np.asarray(record.q_reported, float).reshape(-1, 6),
              "statusword": np.asarray(record.statusword, int).reshape(-1, 6)}
    t = record["t"]
    if len(t) == 0:
        return
    step = max(1, int(np.ceil(len(t) / max_samples)))
    idx = np.arange(0, len(t), step)
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    tip_cmd = robot.fk_batch(record["q_commanded"][idx])[:, :3, 3]
    tip_rep = robot.fk_batch(record["q_reported"][idx])[:, :3, 3]
    # The registration's visits (long joint-space moves between far poses) apart from the
    # moves to the targets, so that the straight lines between targets are what one sees.
    starts = [m.t_start for m in moves if m.t_start is not None] if len(t_visit) else []
    first = min(int(np.searchsorted(t[idx], min(starts))), len(idx) - 2) if starts else 0
    if first > 1:
        rec.log_path3d("robot/registration_path", tip_cmd[:first + 1], color=[130, 130, 150],
                       radius=0.001)
    rec.log_path3d("robot/tool_path/commanded", tip_cmd[first:], color=[80, 160, 255],
                   radius=0.002)
    rec.log_path3d("robot/tool_path/reported", tip_rep[first:], color=[80, 255, 120],
                   radius=0.001)
    sw = record["statusword"]
    for j, k in enumerate(idx):
        tk = float(t[k])
        q = record["q_reported"][k]
        rec.log_joint_transforms(joints, q, tk)
        rec.log_points3d("robot/tool_tip", tip_rep[j][None], colors=[80, 255, 120],
                         radii=0.008, t=tk)
        rec.log_scalar("plots/joints/reported_rad", q, t=tk)
        rec.log_scalar("plots/joints_commanded/commanded_rad", record["q_commanded"][k],
                       t=tk)
        rec.log_scalar("plots/drive_state",
                       [int(state_from_statusword(int(s))) for s in sw[k]], t=tk)
        rec.log_scalar("plots/tool_tip/commanded_minus_reported_mm",
                       1000 * np.linalg.norm(tip_cmd[j] - tip_rep[j]), t=tk)
    for tv in t_visit:
        rec.log_text("log/registration", "marker visit reached", t=float(tv))
    # one value per move: markers (a line of one point is not drawn)
    rec.log("plots/guidance/tool_tip_error_mm",
            rr.SeriesPoints(names=[f"tool tip to {truth_of(moves)}, at each arrival"],
                            colors=[[230, 25, 75]], markers=["circle"], marker_sizes=[4.0]),
            static=True)
    rec.log("plots/ik/position_error_m", rr.SeriesPoints(
        names=["IK: goal − forward kinematics"], colors=[[0, 130, 200]], markers=["circle"],
        marker_sizes=[4.0]), static=True)
    for m in moves:
        rec.log_scalar("plots/ik/position_error_m", m.ik_position_error, t=m.t_end)
        rec.log_scalar("plots/guidance/tool_tip_error_mm", m.tool_tip_error_mm, t=m.t_end)
        truth = truth_of([m])
        # the demo's targets are numbered; rig guide's one move is labelled "target"
        what = m.target if isinstance(m.target, str) else f"target {m.target}"
        # two rows, each of a width the log view shows whole
        rec.log_text_rows("log/guidance", f"{what}: reached, tool tip "
                          f"{m.tool_tip_error_mm:.3f} mm from {truth}\n{what}: arrival "
                          f"{1e3 * m.arrival_error:.4f} mm, IK branch {m.branch}", t=m.t_end)


#: Radius of a triangulated point in the 3-D view (m).
TRIANGULATED_RADIUS = 0.004


def visible_scale(half_axes, radius: float = TRIANGULATED_RADIUS) -> float:
    """The factor (1, 2, 5, 10, 20, …; at least 1) by which ellipsoids of ``half_axes``
    (N, 3, m) are drawn so that the median longest half-axis reaches twice a point's
    ``radius``: true to scale they hide inside the points' spheres."""
    h = np.asarray(half_axes, float).reshape(-1, 3)
    h = h[np.all(np.isfinite(h), axis=1)]
    need = 2 * radius / np.median(h.max(axis=1)) if len(h) else 1.0
    if not need > 1:
        return 1.0
    step = 10 ** np.floor(np.log10(need))
    return float(next(s * step for s in (1, 2, 5, 10) if s * step >= need))


def log_triangulation(rec: Recording, rig, tri, labels, T_world_left=None,
                      max_labels: int = 30, images=None, uv=None) -> None:
    """Points of ``rig triangulate`` with their 3σ ellipsoids, and the two cameras with
    their images.

    The ellipsoids are drawn ×:func:`visible_scale` (said in the log and the entity's name
    ``points/uncertainty_3sigma_x{k}``) when true to scale they would hide inside the points.

    Parameters
    ----------
    rec : Recording
    rig : StereoRig
        Its cameras are drawn at ``T_world_left`` and ``stereo_right_pose``.
    tri : Triangulation
        ``X_left`` (N, 3) in the left camera frame (m), ``cov_left`` (N, 3, 3) (m², NaN where
        singular: those points get no ellipsoid), ``error_left`` / ``error_right`` (px).
    labels : list of str, length N
    T_world_left : array, shape (4, 4), optional
        Default :data:`T_WORLD_LEFT_DEFAULT` (the left camera frame turned Z up).
    max_labels : int
        More points than this keep their labels off the 3-D view (shown on hover).
    images : (ndarray, ndarray), optional
        The left and right images the points come from (static, in the camera views).
    uv : (array (N, 2), array (N, 2)), optional
        The points' pixels in those images, drawn as detected corners.
    """
    T_wl = T_WORLD_LEFT_DEFAULT if T_world_left is None else np.asarray(T_world_left, float)
    # the images sit on the frustums' far planes: keep those well in front of the points,
    # which they would hide from a viewpoint behind the rig
    depth = np.asarray(tri.X_left, float)[:, 2]
    depth = depth[np.isfinite(depth) & (depth > 0)]
    plane = frustum_depth(rig.left) if images is None or not len(depth) else \
        float(np.clip(0.1 * np.median(depth), 0.01, frustum_depth(rig.left)))
    rec.log_camera("left", rig.left, T_wl, image_plane_distance=plane)
    rec.log_camera("right", rig.right, stereo_right_pose(T_wl, rig.R, rig.T),
                   image_plane_distance=plane)
    for k, cam in enumerate(("left", "right")):
        if images is not None:
            rec.log_image(cam, images[k])
        if uv is not None:
            rec.log(f"rig/{cam}/image/detected",
                    rr.Points2D(np.asarray(uv[k], float) + PIXEL_OFFSET, **DETECTED_STYLE),
                    static=True)
    R, t = T_wl[:3, :3], T_wl[:3, 3]
    X = np.asarray(tri.X_left, float) @ R.T + t
    rec.log_points3d("points/triangulated", X, colors=[255, 80, 80], radii=TRIANGULATED_RADIUS,
                     labels=list(labels), show_labels=len(X) <= max_labels)
    cov = np.asarray(tri.cov_left, float)
    ok = np.all(np.isfinite(cov), axis=(1, 2))
    scale = 1.0
    if np.any(ok):
        cov_world = R @ cov[ok] @ R.T
        scale = visible_scale(ellipsoid_axes(cov_world, 3.0)[0])
        name = "points/uncertainty_3sigma" + ("" if scale == 1 else f"_x{scale:g}")
        rec.log_ellipsoids(name, X[ok], scale**2 * cov_world, n_sigma=3.0,
                           colors=[255, 80, 80])
    err = np.maximum(tri.error_left, tri.error_right)
    drawn = "" if scale == 1 else f"\nellipsoids: 3σ, drawn ×{scale:g} to be seen"
    # rows of a width the log view shows whole
    rec.log_text_rows("log/triangulation",
                      f"{len(X)} points, {int(np.sum(~ok))} without covariance\nreprojection "
                      f"error median {np.median(err):.3f} px, max {np.max(err):.3f} px{drawn}")


def log_closed_loop(rec: Recording, loop_steps: dict, moves: list) -> None:
    """Each observation of the closed loop on ``sim_time``: the views in the camera views
    (``rig/{cam}/image``, under the cameras' pinholes, like the registration's), the
    measured tool tip and target (base frame) at ``closed_loop/tool_tip`` and
    ``closed_loop/target``, the gap at ``closed_loop/gap``,
    its norm at ``plots/guidance/gap_mm``, and a line per observation in ``log/guidance``.

    ``loop_steps``: per target, the observations of :func:`rig.mission.loop.close_the_loop`
    (dicts with ``t``, ``images`` and, when both sheets were seen, ``gap_base``,
    ``tip_base``, ``target_base``, m); ``moves``: the demo's moves (``target``,
    ``loop_status``, ``open_loop_error_mm``, ``tool_tip_error_mm``, ``corrections``,
    ``t_end``).
    """
    import rerun as rr

    status = {m.target: m for m in moves}
    named = False
    for k, steps in loop_steps.items():
        for i, s in enumerate(steps):
            t = float(s["t"])
            for cam, im in zip(("left", "right"), s["images"], strict=True):
                rec.log_image(cam, im, t=t)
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
            if not named:
                rec.log("plots/guidance/gap_mm", rr.SeriesPoints(
                    names=["closed loop: measured gap"], colors=[[255, 200, 0]],
                    markers=["diamond"], marker_sizes=[4.0]), static=True)
                named = True
            rec.log_text("log/guidance", f"target {k}, look {i}: measured gap "
                         f"{np.round(1000 * gap, 3).tolist()} mm (|·| "
                         f"{1000 * np.linalg.norm(gap):.3f} mm)", t=t)
        m = status.get(k)
        if m is not None:
            rec.log_text("log/guidance", f"target {k}: {m.loop_status}; open loop "
                         f"{m.open_loop_error_mm:.3f} mm → {m.tool_tip_error_mm:.3f} mm "
                         f"from the true target after {m.corrections} corrections",
                         t=float(m.t_end))
