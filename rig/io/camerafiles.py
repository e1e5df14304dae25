"""One camera's calibration files: OpenCV's sample YAML, the project's JSON, ROS camera_info.

Formats
-------
``.yaml`` / ``.yml`` / ``.xml`` — OpenCV FileStorage, as OpenCV's ``calibration`` sample
    (``samples/cpp/calibration.cpp``) writes them: ``calibration_time``, ``nr_of_frames``,
    ``image_width``, ``image_height``, ``board_width``, ``board_height``, ``square_size``
    (chessboards), ``camera_matrix`` (3×3), ``distortion_coefficients`` (1×5, k3 = 0),
    ``avg_reprojection_error`` (rms, px), ``per_view_reprojection_errors`` (V×1) and
    ``extrinsic_parameters`` (V×6: rvec, tvec of ``T_cam_board``, board units).
``.json`` — everything: the camera, the uncertainty and the provenance (as a rig.json).
ROS camera_info — one file (``camera.yaml`` in a directory, or ``<prefix>camera.yaml``)
    with identity rectification and ``P = [K | 0]``.

The text of every file is made before any is written (:func:`camera_output_texts`), so a
failure in one format writes nothing; each file is then written atomically.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np

from rig.errors import RigFileError
from rig.io.atomic import atomic_write_text
from rig.io.rigfiles import (
    JSON_SUFFIXES,
    OPENCV_SUFFIXES,
    camera_info_text,
    jsonable,
    pop_provenance,
)

__all__ = ["CAMERA_FORMAT_NAME", "camera_info_path", "camera_opencv_text", "camera_output_texts",
           "camera_to_dict", "check_camera_outputs", "write_camera_outputs"]

#: ``format`` of the project's JSON camera files.
CAMERA_FORMAT_NAME = "stereo-rig-guidance/camera"
CAMERA_FORMAT_VERSION = 1


def check_camera_outputs(outputs) -> list[Path]:
    """Check, before any work, that every ``--out`` can be written.

    Raises
    ------
    RigFileError
        A wrong extension, a directory in the way, a file given twice or a folder that
        cannot be created or written; the message names the path.
    """
    paths = [Path(p) for p in outputs]
    for p in paths:
        if p.suffix.lower() not in OPENCV_SUFFIXES + JSON_SUFFIXES:
            raise RigFileError(f"--out {p}: unknown extension {p.suffix or '(none)'!r}; use "
                               ".yaml, .yml, .xml (OpenCV) or .json", p)
        if p.is_dir():
            raise RigFileError(f"--out {p} is a directory; give a file name", p)
        parent = next((q for q in [p.parent, *p.parent.parents] if q.exists()), Path("."))
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise RigFileError(f"--out {p}: cannot create files under {parent} (not a "
                               "writable folder)", p)
    resolved = [p.resolve() for p in paths]
    twice = next((p for p, q in zip(paths, resolved, strict=True) if resolved.count(q) > 1),
                 None)
    if twice is not None:
        raise RigFileError(f"{twice} is named twice (by --out, or by --out and --camera-info); "
                           "give each output its own file", twice)
    return paths


def camera_opencv_text(cc, suffix: str = ".yaml") -> str:
    """The OpenCV FileStorage text of a :class:`rig.monocular.CameraCalibration`."""
    r = cc.result
    K, D = r.camera.to_opencv()
    fs = cv2.FileStorage("camera" + suffix, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("calibration_time", cc.meta["date"])
    fs.write("nr_of_frames", int(r.n_views))
    fs.write("image_width", int(r.camera.image_size[0]))
    fs.write("image_height", int(r.camera.image_size[1]))
    board = cc.detections.board
    if hasattr(board, "cols"):
        fs.write("board_width", int(board.cols))
        fs.write("board_height", int(board.rows))
    if hasattr(board, "square"):
        fs.write("square_size", float(board.square))
    fs.write("camera_matrix", np.asarray(K, float))
    fs.write("distortion_coefficients", np.asarray(D, float).reshape(1, 5))
    fs.write("avg_reprojection_error", float(r.rms))
    fs.write("per_view_reprojection_errors", np.asarray(r.per_view_rms, float).reshape(-1, 1))
    fs.write("extrinsic_parameters", np.hstack([r.rvecs, r.tvecs]).astype(float))
    return fs.releaseAndGetString()


def camera_to_dict(cc) -> dict:
    """The project's JSON document of one calibrated camera (camera, uncertainty, provenance)."""
    meta = dict(cc.meta)
    provenance = pop_provenance(meta)
    return jsonable({"format": CAMERA_FORMAT_NAME, "format_version": CAMERA_FORMAT_VERSION,
                     "model": meta.pop("model"), "camera": cc.result.camera.to_dict(),
                     "uncertainty": cc.uncertainty, "provenance": provenance, "meta": meta},
                    "camera")


def camera_info_path(dir_or_prefix: str | os.PathLike) -> Path:
    """``dir/camera.yaml`` for an existing directory (or a path ending in a separator), else
    ``<prefix>camera.yaml`` (as :func:`rig.io.rigfiles.camera_info_paths`)."""
    s = os.fspath(dir_or_prefix)
    p = Path(s)
    return p / "camera.yaml" if (p.is_dir() or s.endswith(("/", os.sep))) else \
        Path(s + "camera.yaml")


def camera_output_texts(cc, outputs, camera_info_dir=None) -> list[tuple[Path, str]]:
    """``(path, text)`` of every requested file, made before anything is written."""
    out = []
    for p in map(Path, outputs):
        if p.suffix.lower() in JSON_SUFFIXES:
            out.append((p, json.dumps(camera_to_dict(cc), indent=2, allow_nan=False) + "\n"))
        else:
            out.append((p, camera_opencv_text(cc, p.suffix.lower())))
    if camera_info_dir:
        K, _ = cc.result.camera.to_opencv()
        out.append((camera_info_path(camera_info_dir),
                    camera_info_text(cc.result.camera, np.eye(3),
                                     np.hstack([K, np.zeros((3, 1))]), "camera")))
    return out


def write_camera_outputs(cc, outputs, camera_info_dir=None) -> list[Path]:
    """Write one camera's files (by extension, see the module), each atomically."""
    texts = camera_output_texts(cc, outputs, camera_info_dir)
    for p, text in texts:
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, text)
    return [p for p, _ in texts]
