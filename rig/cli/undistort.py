"""``rig undistort CAL.json --out maps.npz``: ``cv2.remap`` tables of a calibration.

Any lens, the splined one included (which no OpenCV function can undistort): for a
``camera.json`` the tables that undistort its images to a pinhole (``K`` the camera's, or
``--fov`` across the image's width); for a ``rig.json`` the tables that rectify each
camera's images (the rig's pinhole rectification, as its OpenCV file's ``R1 R2 P1 P2``).
The ``.npz`` holds float32 ``(height, width)`` tables ``map_x``, ``map_y`` (a camera) or
``left_map_x``, ``left_map_y``, ``right_map_x``, ``right_map_y`` (a rig), with the target
pinhole (``K``, or ``R1 R2 P1 P2 Q``) and the ``lens``; use them as
``cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR)``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rig.cli import numbers
from rig.errors import RigFileError


def add_parser(sub) -> None:
    """The ``rig undistort`` command's options."""
    u = sub.add_parser(
        "undistort", help="write cv2.remap tables that undistort (a camera) or rectify (a "
        "rig) images, for any lens", description=__doc__.split("\n\n")[1])
    u.add_argument("calibration", metavar="CAL.json",
                   help="a camera.json or rig.json written by rig calibrate")
    u.add_argument("--out", required=True, metavar="MAPS.npz", help="the tables (.npz)")
    u.add_argument("--fov", type=numbers.finite_float(0, 179, True, "°"), metavar="DEG",
                   help="of a camera: the undistorted pinhole's horizontal field of view "
                   "(default: the camera's own focal length)")
    u.set_defaults(func=cmd_undistort)


def _document(path: Path) -> dict:
    if not path.exists():
        raise RigFileError(f"calibration file {path} does not exist; check the path", path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RigFileError(f"{path}: not readable JSON ({exc}); give a camera.json or "
                           "rig.json written by rig calibrate", path) from exc
    if not isinstance(doc, dict):
        raise RigFileError(f"{path}: a calibration file holds a JSON object", path)
    return doc


def camera_tables(camera, fov_deg: float | None = None) -> dict:
    """The undistortion tables of one camera to a pinhole of its size (``K``: its own, or
    the focal length of ``fov_deg`` across the width, centred)."""
    from rig.stereo.rectify import remap_tables

    w, h = camera.image_size
    K = camera.K.copy()
    K[0, 1] = 0.0
    if fov_deg is not None:
        f = 0.5 * w / np.tan(np.radians(fov_deg) / 2)
        K = np.array([[f, 0, 0.5 * (w - 1)], [0, f, 0.5 * (h - 1)], [0, 0, 1.0]])
    map_x, map_y = remap_tables(camera, np.eye(3), K, (w, h))
    return {"map_x": map_x, "map_y": map_y, "K": K, "lens": camera.lens}


def cmd_undistort(args) -> int:
    from calibration.camera import CameraModel
    from calibration.errors import CalibrationError
    from rig.io.atomic import OutputSet
    from rig.io.camerafiles import CAMERA_FORMAT_NAME
    from rig.io.rigfiles import FORMAT_NAME, rig_from_dict
    from rig.stereo.rectify import file_rectification

    path = Path(args.calibration)
    doc = _document(path)
    if doc.get("format") == CAMERA_FORMAT_NAME:
        try:
            camera = CameraModel.from_dict(doc["camera"])
        except (KeyError, TypeError, ValueError, CalibrationError) as exc:
            raise RigFileError(f"{path}: invalid 'camera' ({exc}); calibrate again", path,
                               "camera") from exc
        if min(camera.image_size) < 2:
            raise RigFileError(f"{path}: the camera's image_size is unknown", path, "camera")
        tables = camera_tables(camera, args.fov)
        what = f"undistortion to a pinhole (fx {tables['K'][0, 0]:.1f} px)"
    elif doc.get("format") == FORMAT_NAME:
        rig = rig_from_dict(doc, path)
        rect = file_rectification(rig, maps=True)
        tables = {"left_map_x": rect.map_left[0], "left_map_y": rect.map_left[1],
                  "right_map_x": rect.map_right[0], "right_map_y": rect.map_right[1],
                  "R1": rect.R1, "R2": rect.R2, "P1": rect.P1, "P2": rect.P2, "Q": rect.Q,
                  "lens": f"{rig.left.lens} {rig.right.lens}"}
        what = "rectification of both cameras"
    else:
        raise RigFileError(f"{path}: format {doc.get('format')!r} is not a camera.json or "
                           "rig.json of rig calibrate", path, "format")
    with OutputSet() as outputs, open(outputs.path(args.out), "wb") as f:
        np.savez(f, **tables)
    shape = next(v for v in tables.values() if isinstance(v, np.ndarray) and v.ndim == 2
                 and v.dtype == np.float32).shape
    print(f"wrote {args.out}: cv2.remap tables ({shape[1]}×{shape[0]}), {what}")
    return 0
