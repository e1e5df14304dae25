"""What the report draws, per camera, from a stereo or a one-camera calibration."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["CameraData", "camera_data", "view_label"]


@dataclass
class CameraData:
    """One camera's numbers for the report.

    Attributes
    ----------
    name : str
        ``"left"``, ``"right"`` or ``"camera"``.
    image_size : (int, int)
        ``(width, height)``, px.
    labels : list of str
        Each kept view as the per-view chart labels it (:func:`view_label`).
    per_view_rms : array, shape (V,)
        The calibration's own RMS reprojection error of each view (px).
    corners : list of arrays, shape (N_i, 2)
        Detected corners of each view (px).
    residuals : list of arrays, shape (N_i, 2)
        Observed minus reprojected (px), rejected corners included.
    rejected : set of (int, int)
        ``(view, index in the view)`` of the corners the robust loss rejected.
    coverage : dict
        ROS's ``{X, Y, size, skew: {min, max, progress}}`` of the kept views
        (:func:`rig.detection.selection.view_coverage`).
    camera : calibration.camera.CameraModel
    """

    name: str
    image_size: tuple[int, int]
    labels: list
    per_view_rms: np.ndarray
    corners: list
    residuals: list
    rejected: set
    coverage: dict
    camera: object


def view_label(frame: int, name: str) -> str:
    """``"#<frame> <file name>"``: how the summary, the report and the drops list name a
    view, ``frame`` 0-based (the index into the sorted inputs, as the recording's ``frame``
    timeline; ``--exclude`` takes either part)."""
    return f"#{int(frame)} {Path(str(name)).name}"


def camera_data(calibration) -> list[CameraData]:
    """The cameras of a :class:`rig.pipeline.RigCalibration` (left, right) or of a
    :class:`rig.monocular.CameraCalibration` (one)."""
    if hasattr(calibration, "stereo"):
        s, det = calibration.stereo, calibration.detections
        views = det.views
        out = []
        for k, (name, mono, res, size, cam) in enumerate((
                ("left", s.mono_left, s.residuals_left, det.image_size_left, s.left),
                ("right", s.mono_right, s.residuals_right, det.image_size_right, s.right))):
            out.append(CameraData(
                name, tuple(size), [view_label(v.frame, v.names[k]) for v in views],
                np.asarray(s.per_view_rms)[:, k],
                [v.left if k == 0 else v.right for v in views],
                [np.asarray(r) for r in res], {(r.view, r.index) for r in mono.rejected},
                det.coverage[name], cam))
        return out
    r, det = calibration.result, calibration.detections
    return [CameraData("camera", tuple(det.image_size),
                       [view_label(v.frame, v.name) for v in det.views],
                       np.asarray(r.per_view_rms), [v.corners for v in det.views],
                       [np.asarray(x) for x in r.residuals],
                       {(x.view, x.index) for x in r.rejected}, det.coverage["camera"],
                       r.camera)]
