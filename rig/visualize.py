"""What each stage logs into a rerun :class:`rig.recording.Recording`.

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

from calibration.camera import rotation_from_rvec

from .recording import Recording, stereo_right_pose

T_WORLD_LEFT_DEFAULT = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])


def _pose(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_from_rvec(np.asarray(rvec, float))
    T[:3, 3] = tvec
    return T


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
    T_wl = T_WORLD_LEFT_DEFAULT if T_world_left is None else np.asarray(T_world_left, float)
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
        rec.log_board_pose(f, T_wl @ _pose(s.rvecs[k], s.tvecs[k]), board_pts)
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
