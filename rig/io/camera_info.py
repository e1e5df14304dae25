"""ROS camera_info YAML, one file per camera.

The keys of ``camera_calibration_parsers`` (``image_width``, ``image_height``,
``camera_name``, ``camera_matrix``, ``distortion_model`` — ``plumb_bob`` (5 coefficients,
the paper's lens and k1k2p1p2k3), ``rational_polynomial`` (8) or ``equidistant`` (4, the
fisheye) —, ``distortion_coefficients``, ``rectification_matrix``, ``projection_matrix``)
with the stereo rectification (``R1/P1`` left, ``R2/P2`` right; ``P2[0, 3] = −fx' B``) so
that ``stereo_image_proc`` works.  Every write is atomic (:mod:`rig.io.atomic`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path

import cv2
import numpy as np

from calibration.camera import CameraModel
from calibration.errors import CalibrationError
from rig.errors import RigFileError
from rig.io.atomic import OutputSet, atomic_write_text
from rig.io.filestorage import (
    checked_rotation,
    fs_image_size,
    fs_node,
    lens_of_coefficients,
    matrix_node,
    open_storage,
)
from rig.stereo.rectify import file_rectification
from rig.stereo.rig import StereoRig

#: ROS camera_info ``distortion_model`` of each lens.
ROS_DISTORTION_MODELS = {"k1k2p1p2": "plumb_bob", "k1k2p1p2k3": "plumb_bob",
                         "rational": "rational_polynomial", "fisheye": "equidistant"}


# --------------------------------------------------------------------------------------
# ROS camera_info
# --------------------------------------------------------------------------------------


def _yaml_float(x: float) -> str:
    """Shortest round-trip text of a float that YAML 1.1 (PyYAML) also reads as a float."""
    x = float(x)
    if not math.isfinite(x):
        return ".nan" if math.isnan(x) else (".inf" if x > 0 else "-.inf")
    s = repr(x)
    if "e" in s:
        mant, exp = s.split("e")
        if "." not in mant:
            mant += ".0"
        if exp[0] not in "+-":
            exp = "+" + exp
        s = f"{mant}e{exp}"
    return s


def _yaml_matrix(name: str, M: np.ndarray) -> str:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    data = ", ".join(_yaml_float(v) for v in M.reshape(-1))
    return f"{name}:\n  rows: {M.shape[0]}\n  cols: {M.shape[1]}\n  data: [{data}]\n"


def camera_info_text(camera: CameraModel, R_rect: np.ndarray, P: np.ndarray,
                     camera_name: str) -> str:
    """The text of one ROS camera_info YAML file (``camera_calibration_parsers`` layout).

    Parameters
    ----------
    camera : CameraModel
    R_rect : array, shape (3, 3)
        ``rectification_matrix``.
    P : array, shape (3, 4)
        ``projection_matrix``.
    camera_name : str
    """
    K, D = camera.to_opencv()
    w, h = camera.image_size
    return (
        f"image_width: {int(w)}\nimage_height: {int(h)}\ncamera_name: {json.dumps(camera_name)}\n"
        + _yaml_matrix("camera_matrix", K)
        + f"distortion_model: {ROS_DISTORTION_MODELS[camera.lens]}\n"
        + _yaml_matrix("distortion_coefficients", D.reshape(1, -1))
        + _yaml_matrix("rectification_matrix", R_rect)
        + _yaml_matrix("projection_matrix", P)
    )


def camera_info_paths(dir_or_prefix: str | os.PathLike) -> tuple[Path, Path]:
    """``(left, right)`` camera_info paths: ``dir/left.yaml`` for an existing directory (or a
    path ending in a separator), else ``<prefix>left.yaml``."""
    s = os.fspath(dir_or_prefix)
    p = Path(s)
    if p.is_dir() or s.endswith(("/", os.sep)):
        return p / "left.yaml", p / "right.yaml"
    return Path(s + "left.yaml"), Path(s + "right.yaml")


def save_camera_info(rig: StereoRig, dir_or_prefix: str | os.PathLike,
                     camera_names: tuple[str, str] = ("left", "right"),
                     output_set: OutputSet | None = None) -> tuple[Path, Path]:
    """Write the rig as two ROS camera_info YAML files (``left.yaml``, ``right.yaml``).

    Each carries its camera's ``K`` and ``D`` and the stereo rectification: ``R1, P1`` in the
    left file, ``R2, P2`` in the right one (``P2[0, 3] = −fx' B``), as
    ``stereo_image_proc`` expects: the pinhole of
    :func:`rig.stereo.rectify.file_rectification`, as in the OpenCV file.

    Parameters
    ----------
    rig : StereoRig
        Both cameras must have the same, non-zero ``image_size``.
    dir_or_prefix : str or path-like
        An existing directory (files ``left.yaml``, ``right.yaml`` in it) or a prefix
        (``out/cam_`` → ``out/cam_left.yaml``, ``out/cam_right.yaml``).
    camera_names : (str, str)
        ``camera_name`` of each file.
    output_set : OutputSet, optional
        Add both files to this set (committed by its owner); default: both written as a set
        of their own (missing directories created).

    Returns
    -------
    left_path, right_path : pathlib.Path
    """
    rect = file_rectification(rig)
    left_path, right_path = camera_info_paths(dir_or_prefix)
    texts = (camera_info_text(rig.left, rect.R1, rect.P1, camera_names[0]),
             camera_info_text(rig.right, rect.R2, rect.P2, camera_names[1]))
    with contextlib.ExitStack() as stack:
        outputs = output_set if output_set is not None else stack.enter_context(OutputSet())
        for p, text in zip((left_path, right_path), texts, strict=True):
            atomic_write_text(outputs.path(p, make_parents=True), text)
    return left_path, right_path


def _info_matrix(fs: cv2.FileStorage, path: Path, key: str, shape: tuple[int, int] | None
                 ) -> np.ndarray:
    """A matrix of a ROS camera_info file (see :func:`matrix_node`)."""
    return matrix_node(fs, path, key, (shape,) if shape else (), opencv=False)


def read_camera_info(path: str | os.PathLike) -> dict:
    """Read one ROS camera_info YAML file.

    Returns
    -------
    info : dict
        ``camera`` (CameraModel), ``R_rect`` (3, 3), ``P`` (3, 4), ``camera_name`` (str).
    """
    path = Path(path)
    fs = open_storage(path)
    try:
        size = fs_image_size(fs, path, required=True)
        name_node = fs_node(fs, path, "camera_name")
        name = "" if name_node.empty() else name_node.string()
        model_node = fs_node(fs, path, "distortion_model")
        if model_node.empty():
            raise RigFileError(f"{path}: missing key 'distortion_model'", path,
                               "distortion_model")
        model = model_node.string()
        if model not in ("plumb_bob", "rational_polynomial", "equidistant"):
            raise RigFileError(
                f"{path}: distortion_model {model!r} is not supported; this package reads "
                "plumb_bob, rational_polynomial and equidistant", path, "distortion_model")
        K = _info_matrix(fs, path, "camera_matrix", (3, 3))
        D = _info_matrix(fs, path, "distortion_coefficients", None).reshape(-1)
        R_rect = _info_matrix(fs, path, "rectification_matrix", (3, 3))
        P = _info_matrix(fs, path, "projection_matrix", (3, 4))
    finally:
        fs.release()
    # plumb_bob: the paper's lens or k1k2p1p2k3 by k3; rational_polynomial: 8 coefficients
    # (camera_calibration_parsers may write 5 with k4–k6 = 0, read as the rational model)
    if model == "equidistant":
        lens = lens_of_coefficients(D, "fisheye", path, "distortion_coefficients")
    elif model == "rational_polynomial":
        lens = "rational"
    else:
        lens = lens_of_coefficients(D[:5], None, path, "distortion_coefficients")
        if D.size > 5:
            raise RigFileError(
                f"{path}: plumb_bob takes 5 distortion_coefficients, got {D.size}; write "
                "rational_polynomial for 8", path, "distortion_coefficients")
    try:
        camera = CameraModel.from_opencv(K, D, image_size=tuple(size), lens=lens)
    except CalibrationError as exc:
        raise RigFileError(f"{path}: {exc}", path) from exc
    return {"camera": camera, "R_rect": R_rect, "P": P, "camera_name": name}




def load_camera_info(left_path: str | os.PathLike, right_path: str | os.PathLike
                     ) -> StereoRig:
    """Build a rig from a pair of ROS camera_info files (as :func:`save_camera_info` writes).

    The extrinsics come from the rectification: ``R = R2ᵀ R1`` and ``T = R2ᵀ t`` with
    ``t = P2[:, :3]⁻¹ P2[:, 3]`` the baseline in the rectified frame.

    Raises
    ------
    RigFileError
        A missing key, rotations that are not rotations, a left ``P`` with a non-zero 4th
        column (files swapped?), a right ``P`` without baseline (not a stereo pair), or the
        two ``P`` not sharing the rectified intrinsics.
    """
    left_path, right_path = Path(left_path), Path(right_path)
    L = read_camera_info(left_path)
    Rt = read_camera_info(right_path)
    R1, P1, R2, P2 = L["R_rect"], L["P"], Rt["R_rect"], Rt["P"]
    fix = "a stereo pair needs the rectification rotations (R1 / R2) of a stereo calibration"
    checked_rotation(R1, left_path, "rectification_matrix", fix)
    checked_rotation(R2, right_path, "rectification_matrix", fix)
    f = max(abs(P2[0, 0]), abs(P2[1, 1]))
    if np.max(np.abs(P1[:, 3])) > 1e-9 * max(f, 1.0):
        raise RigFileError(
            f"{left_path}: projection_matrix has a non-zero 4th column {P1[:, 3]}; the LEFT "
            "camera's P must be [K' | 0] — were the files passed as (right, left)?",
            left_path, "projection_matrix")
    if np.max(np.abs(P2[:, 3])) <= 1e-12 * max(f, 1.0):
        raise RigFileError(
            f"{right_path}: projection_matrix has no baseline term (P[0, 3] = −fx' B is 0); "
            "these are monocular camera_info files, not a rectified stereo pair",
            right_path, "projection_matrix")
    if np.max(np.abs(P1[:2, :2] - P2[:2, :2])) > 1e-6 * f or np.any(P2[2, :3] != P1[2, :3]):
        raise RigFileError(
            f"{left_path} and {right_path}: the projection matrices do not share the rectified "
            "focal lengths; they do not come from one stereo rectification",
            right_path, "projection_matrix")
    t_rect = np.linalg.solve(P2[:, :3], P2[:, 3])
    R = R2.T @ R1
    T = R2.T @ t_rect
    meta = {"loaded_from": [str(left_path), str(right_path)],
            "camera_names": [L["camera_name"], Rt["camera_name"]]}
    return StereoRig(L["camera"], Rt["camera"], R, T, meta=meta)


__all__ = ["ROS_DISTORTION_MODELS", "camera_info_paths", "camera_info_text", "load_camera_info",
           "read_camera_info", "save_camera_info"]
