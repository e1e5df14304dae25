"""The cameras of a calibration file, with what the quality maps need of them.

A ``camera.json`` (``rig calibrate --images``) holds one camera, a ``rig.json`` two (``left``,
``right``); both carry the projection-uncertainty fields (:mod:`rig.io.projectionfields`)
when written by this version.  Only the project's JSON has them: OpenCV's YAML and ROS
camera_info files are refused with a one-line error saying what to write instead.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.camera import CameraModel
from calibration.errors import CalibrationError
from calibration.poses import rotation_from_rvec
from calibration.projection_uncertainty import (
    CameraCovariance,
    camera_covariance,
    stereo_camera_covariance,
)
from rig.errors import RigFileError, RigFileNotFoundError
from rig.io.camerafiles import CAMERA_FORMAT_NAME
from rig.io.projectionfields import board_extent, camera_covariance_from_doc
from rig.io.rigfiles import FORMAT_NAME, rig_from_dict

#: Points per edge of a view's board polygon when it is drawn in the image (distortion bends
#: the edges).
EDGE_POINTS = 24


@dataclass
class CalibratedCamera:
    """One camera of a calibration file.

    Attributes
    ----------
    name : str
        ``"camera"`` for a camera file, ``"left"`` / ``"right"`` for a rig.
    camera : CameraModel
    covariance : CameraCovariance
    extents : list of arrays, shape (K_i, 2)
        Each view's board polygon (board frame).
    path : Path
    """

    name: str
    camera: CameraModel
    covariance: CameraCovariance
    extents: list
    path: Path

    def coverage_polygons(self) -> list[np.ndarray]:
        """Each view's board polygon in this camera's image, (M_i, 2) px, its edges sampled
        with :data:`EDGE_POINTS` points (the lens bends them)."""
        cc = self.covariance
        R = rotation_from_rvec(cc.rvecs)
        r, t = cc.extrinsic_rt()
        R_cr = rotation_from_rvec(r)
        s = np.linspace(0.0, 1.0, EDGE_POINTS, endpoint=False)[:, None]
        out = []
        for poly, R_i, t_i in zip(self.extents, R, cc.tvecs, strict=True):
            ring = np.concatenate([p + s * (q - p) for p, q in zip(poly, np.roll(poly, -1, 0),
                                                                   strict=True)])
            X = np.column_stack([ring, np.zeros(len(ring))]) @ R_i.T + t_i
            X = X @ R_cr.T + t
            out.append(self.camera.project(X[X[:, 2] > 0]))
        return out

    def coverage_mask(self, uv: np.ndarray) -> np.ndarray:
        """Whether each pixel (N, 2) lies inside some view's board polygon, (N,) bool."""
        from matplotlib.path import Path as PolygonPath

        inside = np.zeros(len(uv), bool)
        for poly in self.coverage_polygons():
            if len(poly) >= 3:
                inside |= PolygonPath(poly).contains_points(uv)
        return inside


def _read_doc(path: Path) -> dict:
    if not path.exists():
        raise RigFileNotFoundError(f"calibration file {path} does not exist; check the path",
                                   path)
    if path.suffix.lower() != ".json":
        raise RigFileError(
            f"{path}: only the project's JSON carries the board poses and the covariance that "
            f"the maps need; calibrate with --out {path.with_suffix('.json').name}", path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RigFileError(f"{path}: not readable JSON ({exc})", path) from exc
    if not isinstance(doc, dict):
        raise RigFileError(f"{path}: a calibration file holds a JSON object", path)
    return doc


def load_calibration(path, camera: str | None = None) -> list[CalibratedCamera]:
    """The cameras of a ``camera.json`` or ``rig.json``.

    Parameters
    ----------
    path : str or Path
    camera : {None, "left", "right"}
        Of a rig: only that camera (default both).

    Raises
    ------
    RigFileError
        Not the project's JSON, a file without the projection fields (written before
        them: calibrate again), a damaged entry (named), or ``camera`` not in the file.
    """
    path = Path(path)
    doc = _read_doc(path)
    fmt = doc.get("format")
    if fmt == CAMERA_FORMAT_NAME:
        if camera not in (None, "camera"):
            raise RigFileError(f"{path} is one camera's file; it has no {camera!r} camera",
                               path)
        try:
            cam = CameraModel.from_dict(doc["camera"])
        except (KeyError, TypeError, ValueError, CalibrationError) as exc:
            raise RigFileError(f"{path}: invalid 'camera' ({exc}); calibrate again", path,
                               "camera") from exc
        cc, extents = camera_covariance_from_doc(doc, path, cam)
        return [CalibratedCamera("camera", cam, cc, extents, path)]
    if fmt == FORMAT_NAME:
        rig = rig_from_dict(doc, path)
        sides = ("left", "right") if camera is None else (camera,)
        if any(s not in ("left", "right") for s in sides):
            raise RigFileError(f"{path} is a rig: its cameras are 'left' and 'right', not "
                               f"{camera!r}", path)
        out = []
        for side in sides:
            cam = getattr(rig, side)
            cc, extents = camera_covariance_from_doc(doc, path, cam, side)
            out.append(CalibratedCamera(side, cam, cc, extents, path))
        return out
    raise RigFileError(f"{path}: format {fmt!r} is neither {CAMERA_FORMAT_NAME!r} nor "
                       f"{FORMAT_NAME!r}; give a file written by rig calibrate --out X.json",
                       path, "format")


def result_cameras(result, board_points, path) -> list[CalibratedCamera]:
    """The cameras of an in-memory calibration, as :func:`load_calibration` reads them back
    from its JSON file (the same covariance, the same board extents).

    Parameters
    ----------
    result : CalibrationResult or StereoCalibrationResult
        With its normal blocks.
    board_points : list of arrays, shape (N_i, 3)
        The board points of each view.
    path : Path
        The file it is (to be) written to, for messages.
    """
    extents = [board_extent(X) for X in board_points]
    if hasattr(result, "mono_left"):
        return [CalibratedCamera(side, getattr(result, side),
                                 stereo_camera_covariance(result, side), extents, Path(path))
                for side in ("left", "right")]
    return [CalibratedCamera("camera", result.camera, camera_covariance(result), extents,
                             Path(path))]


def grid_pixels(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The grid's pixels (H·W, 2), row by row (v outer, u inner)."""
    uu, vv = np.meshgrid(u, v)
    return np.column_stack([uu.ravel(), vv.ravel()])


__all__ = ["CalibratedCamera", "EDGE_POINTS", "grid_pixels", "load_calibration",
           "result_cameras"]
