"""One camera's calibration files: OpenCV's sample YAML, the project's JSON, ROS camera_info.

Formats
-------
``.yaml`` / ``.yml`` / ``.xml`` — OpenCV FileStorage, as OpenCV's ``calibration`` sample
    (``samples/cpp/calibration.cpp``) writes them: ``calibration_time``, ``nr_of_frames``,
    ``image_width``, ``image_height``, ``board_width``, ``board_height``, ``square_size``
    (chessboards), ``camera_matrix`` (3×3), ``distortion_coefficients`` (1×5, k3 = 0),
    ``avg_reprojection_error`` (rms, px), ``per_view_reprojection_errors`` (V×1) and
    ``extrinsic_parameters`` (V×6: rvec, tvec of ``T_cam_board``, board units).
``.json`` — everything: the camera, the uncertainty and the provenance (as a rig.json);
    ``uncertainty.projection`` holds what ``rig uncertainty`` / ``rig compare`` need
    (:mod:`rig.io.projectionfields`).
ROS camera_info — one file, ``DIR/camera.yaml``, with identity rectification and
    ``P = [K | 0]``.

The paths are checked before any work (:func:`camera_output_paths`) and the files written as
one set (:class:`rig.io.atomic.OutputSet`): a failure replaces none of them.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import cv2
import numpy as np

from rig.io.atomic import (
    OutputSet,
    check_distinct_outputs,
    check_output_dir,
    check_output_file,
)
from rig.io.camera_info import camera_info_text
from rig.io.projectionfields import FIELDS_KEY, camera_projection_fields
from rig.io.rigfiles import (
    JSON_SUFFIXES,
    OPENCV_SUFFIXES,
    jsonable,
    opencv_cameras,
    pop_provenance,
)

__all__ = ["CAMERA_FORMAT_NAME", "CAMERA_INFO_NAME", "camera_opencv_text", "camera_output_paths",
           "camera_output_texts", "camera_to_dict", "write_camera_outputs"]

#: ``format`` of the project's JSON camera files.
CAMERA_FORMAT_NAME = "stereo-rig-guidance/camera"
CAMERA_FORMAT_VERSION = 1
#: The camera_info file's name in ``--camera-info DIR``.
CAMERA_INFO_NAME = "camera.yaml"


def camera_output_paths(outputs, camera_info_dir=None) -> list[Path]:
    """Every file that :func:`write_camera_outputs` will write, checked before any work.

    Parameters
    ----------
    outputs : list of path
        ``.yaml``/``.yml``/``.xml`` (OpenCV's sample format) or ``.json``.
    camera_info_dir : path, optional
        Directory of the ROS camera_info ``camera.yaml``.

    Returns
    -------
    paths : list of pathlib.Path
        The camera files, then the camera_info file.

    Raises
    ------
    OutputPathError
        A wrong extension, an unwritable path, or one file given twice (named).
    """
    paths = [check_output_file(out, "--out", OPENCV_SUFFIXES + JSON_SUFFIXES)
             for out in outputs]
    if camera_info_dir is not None:
        paths.append(check_output_dir(camera_info_dir, "--camera-info") / CAMERA_INFO_NAME)
    return check_distinct_outputs(paths, "by --out, or by --out and --camera-info")


def camera_opencv_text(cc, suffix: str = ".yaml") -> str:
    """The OpenCV FileStorage text of a :class:`rig.monocular.CameraCalibration`."""
    r = cc.result
    camera, note = opencv_camera(r.camera)
    K, D = camera.to_opencv()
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
    # 1×5 (k3 = 0) for the paper's lens, else the lens's own OpenCV coefficients
    fs.write("distortion_coefficients", np.asarray(D, float).reshape(1, -1))
    if camera.lens != "k1k2p1p2":
        fs.write("distortion_model", camera.lens)
    if note:
        fs.write("lens_note", note)
    fs.write("avg_reprojection_error", float(r.rms))
    fs.write("per_view_reprojection_errors", np.asarray(r.per_view_rms, float).reshape(-1, 1))
    fs.write("extrinsic_parameters", np.hstack([r.rvecs, r.tvecs]).astype(float))
    return fs.releaseAndGetString()


def opencv_camera(camera):
    """``(camera, note)``: the camera as an OpenCV file holds it
    (:func:`rig.io.rigfiles.opencv_cameras`)."""
    return opencv_cameras(camera)[0]


def camera_to_dict(cc) -> dict:
    """The project's JSON document of one calibrated camera (camera, uncertainty, provenance)."""
    meta = dict(cc.meta)
    provenance = pop_provenance(meta)
    return jsonable({"format": CAMERA_FORMAT_NAME, "format_version": CAMERA_FORMAT_VERSION,
                     "model": meta.pop("model"), "camera": cc.result.camera.to_dict(),
                     "uncertainty": uncertainty_with_projection_fields(cc),
                     "provenance": provenance, "meta": meta},
                    "camera")


def uncertainty_with_projection_fields(cc) -> dict:
    """``cc.uncertainty`` with the projection-uncertainty fields
    (:mod:`rig.io.projectionfields`: board poses, σ, normal blocks, the views' extents)
    under ``"projection"``, when the result carries its normal blocks."""
    if getattr(cc.result, "normal_blocks", None) is None:
        return cc.uncertainty
    return {**cc.uncertainty, FIELDS_KEY: camera_projection_fields(
        cc.result, [v.object_points for v in cc.detections.views])}


def camera_output_texts(cc, outputs, camera_info_dir=None) -> list[tuple[Path, str]]:
    """``(path, text)`` of every requested file (see :func:`camera_output_paths`)."""
    paths = camera_output_paths(outputs, camera_info_dir)
    out = []
    for p in paths[:len(outputs)]:
        if p.suffix.lower() in JSON_SUFFIXES:
            out.append((p, json.dumps(camera_to_dict(cc), indent=2, allow_nan=False) + "\n"))
        else:
            out.append((p, camera_opencv_text(cc, p.suffix.lower())))
    if camera_info_dir is not None:
        camera = opencv_camera(cc.result.camera)[0]
        K, _ = camera.to_opencv()
        out.append((paths[-1], camera_info_text(camera, np.eye(3),
                                                np.hstack([K, np.zeros((3, 1))]), "camera")))
    return out


def write_camera_outputs(cc, outputs, camera_info_dir=None,
                         output_set: OutputSet | None = None) -> list[Path]:
    """Write one camera's files (by extension, see the module) as one set.

    Parameters
    ----------
    cc : rig.monocular.CameraCalibration
    outputs, camera_info_dir
        See :func:`camera_output_paths` (checked here too; camera_info's directory is
        created).
    output_set : OutputSet, optional
        Add the files to this set (its owner commits them with its other files); default:
        a set of their own, committed before returning.

    Returns
    -------
    paths : list of pathlib.Path
    """
    texts = camera_output_texts(cc, outputs, camera_info_dir)
    with contextlib.ExitStack() as stack:
        outs = output_set if output_set is not None else stack.enter_context(OutputSet())
        for p, text in texts:
            outs.path(p, make_parents=True).write_text(text, encoding="utf-8")
    return [p for p, _ in texts]
