"""Reading calibration files through ``cv2.FileStorage``: the checks of a file before it is
opened, its nodes and matrices read element by element with every error named (key and
file), the lens of a coefficient vector, the check of a rotation.

One reader for the OpenCV stereo files (:mod:`rig.io.rigfiles`) and ROS camera_info
(:mod:`rig.io.camera_info`).  No writing here.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np

from calibration.camera import LENS_DISTORTION_NAMES, LENSES
from calibration.errors import InvalidInputError
from calibration.poses import check_rotation
from rig.errors import RigFileError, RigFileNotFoundError


def require_file(path: Path) -> None:
    """Raise a one-line error naming ``path`` unless it is a readable, non-empty file."""
    if not path.exists():
        raise RigFileNotFoundError(f"rig file {path} does not exist; check the path", path)
    if not path.is_file():
        raise RigFileNotFoundError(f"rig file {path} is a directory, not a file; give the "
                                   "file's path", path)
    if not os.access(path, os.R_OK):
        raise RigFileError(f"rig file {path}: no permission to read it", path)
    if path.stat().st_size == 0:
        raise RigFileError(f"rig file {path} is empty; write it again (rig calibrate --out)",
                           path)


#: What ``cv2.FileStorage`` raises on a malformed file: ``cv2.error``, or ``SystemError``
#: ("returned a result with an exception set") from its constructor.
CV_ERRORS = (cv2.error, SystemError)


def cv_reason(exc: BaseException) -> str:
    """The OpenCV message behind ``exc`` in one short line."""
    while not isinstance(exc, cv2.error) and exc.__cause__ is not None:
        exc = exc.__cause__
    text = str(exc).strip().split("error: ", 1)[-1]
    return " ".join(text.split())


def damaged(path: Path, key: str | None, exc: BaseException) -> RigFileError:
    where = f"key {key!r}: " if key else ""
    return RigFileError(
        f"{path}: {where}the file is damaged (truncated?) or not an OpenCV / ROS calibration "
        f"file ({cv_reason(exc)}); restore it or write it again", path, key)


def fs_node(fs: cv2.FileStorage | cv2.FileNode, path: Path, key: str,
          where: str | None = None) -> cv2.FileNode:
    """``fs[key]``, with OpenCV's errors (a root that is not a map, ...) named.

    ``where`` names the key in messages (default ``key``), e.g. ``camera_matrix.rows``.
    """
    try:
        return fs.getNode(key)
    except CV_ERRORS as exc:
        raise damaged(path, where or key, exc) from None


def fs_image_size(fs: cv2.FileStorage, path: Path, required: bool) -> tuple[int, int]:
    """``(image_width, image_height)``: positive integers, or ``(0, 0)`` when both are absent
    and not ``required``."""
    nodes = [(key, fs_node(fs, path, key)) for key in ("image_width", "image_height")]
    if not required and all(n.empty() for _, n in nodes):
        return (0, 0)
    size = []
    for key, node in nodes:
        if node.empty():
            raise RigFileError(f"{path}: missing key {key!r}", path, key)
        value = node.real() if (node.isInt() or node.isReal()) else math.nan
        if not (math.isfinite(value) and value == int(value) and value >= 1):
            raise RigFileError(f"{path}: {key!r} must be a positive integer (pixels), got "
                               f"{node.string() if node.isString() else value!r}", path, key)
        size.append(int(value))
    return size[0], size[1]


def open_storage(path: Path) -> cv2.FileStorage:
    require_file(path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except CV_ERRORS as exc:
        raise damaged(path, None, exc) from None
    if not fs.isOpened():
        raise RigFileError(f"{path}: cv2.FileStorage cannot open it; is it YAML or XML?", path)
    return fs


#: ``dt`` of a one-channel OpenCV matrix (uchar, char, ushort, short, int, float, double).
OPENCV_DTYPES = frozenset("ucwsifd")


def matrix_node(fs: cv2.FileStorage, path: Path, key: str,
                 shapes: tuple[tuple[int, int], ...], opencv: bool) -> np.ndarray:
    """The matrix ``key`` (``rows``, ``cols``, ``data`` [, ``dt``]) read element by element.

    One reader for OpenCV's ``!!opencv-matrix`` (``opencv=True``: ``dt`` too) and ROS
    camera_info's matrices.  ``FileNode.mat()`` is not used: on a damaged node it raises
    ``SystemError``, tries to allocate tens of GB (``rows: x``) or aborts the process.

    Returns
    -------
    M : array, shape (rows, cols), float
        One of ``shapes`` (any shape when ``shapes`` is empty), finite.
    """
    node = fs_node(fs, path, key)
    if node.empty():
        raise RigFileError(f"{path}: missing key {key!r}", path, key)
    subs = ("rows", "cols", "dt", "data") if opencv else ("rows", "cols", "data")
    if not node.isMap():
        raise RigFileError(f"{path}: key {key!r} must be a matrix with {', '.join(subs)}"
                           + (" (!!opencv-matrix)" if opencv else ""), path, key)
    nodes = {sub: fs_node(node, path, sub, f"{key}.{sub}") for sub in subs}
    for sub, n in nodes.items():
        if n.empty():
            raise RigFileError(f"{path}: missing key '{key}.{sub}'", path, f"{key}.{sub}")
    for sub in ("rows", "cols"):
        if not nodes[sub].isInt() or nodes[sub].real() < 1:
            raise RigFileError(f"{path}: '{key}.{sub}' must be a positive integer", path,
                               f"{key}.{sub}")
    if opencv and not (nodes["dt"].isString() and nodes["dt"].string() in OPENCV_DTYPES):
        raise RigFileError(f"{path}: '{key}.dt' must be one of {sorted(OPENCV_DTYPES)} (a "
                           "one-channel matrix, e.g. d)", path, f"{key}.dt")
    data = nodes["data"]
    items = [data.at(i) for i in range(data.size())] if data.isSeq() else []
    if not data.isSeq() or not all(v.isInt() or v.isReal() for v in items):
        raise RigFileError(f"{path}: '{key}.data' must be a list of numbers", path,
                           f"{key}.data")
    r, c = int(nodes["rows"].real()), int(nodes["cols"].real())
    values = np.array([v.real() for v in items], dtype=float)
    if values.size != r * c:
        raise RigFileError(
            f"{path}: '{key}.data' has {values.size} values, rows × cols = {r} × {c}", path,
            f"{key}.data")
    if not np.all(np.isfinite(values)):
        raise RigFileError(f"{path}: '{key}.data' holds NaN or inf", path, f"{key}.data")
    M = values.reshape(r, c)
    if shapes and M.shape not in shapes:
        raise RigFileError(f"{path}: key {key!r} has shape {M.shape}, expected "
                           f"{' or '.join(map(str, shapes))}", path, key)
    return M


def lens_of_coefficients(D: np.ndarray, lens: str | None, path: Path, key: str) -> str:
    """The lens of OpenCV coefficients ``D`` (n,), named by ``lens`` or told by their count.

    Without a name: 4 or 5 coefficients are the paper's lens (k1k2p1p2k3 when k3 ≠ 0), 8 the
    rational model.  Raises a RigFileError naming the file and key otherwise.
    """
    n = D.size
    if lens is not None:
        if lens not in LENSES:
            raise RigFileError(f"{path}: lens {lens!r} is not one of {LENSES}", path, "lens")
        want = len(LENS_DISTORTION_NAMES[lens])
        if n != want and not (lens == "k1k2p1p2" and n == 5):
            raise RigFileError(
                f"{path}: {key} has {n} coefficients but lens {lens!r} takes {want} "
                f"({' '.join(LENS_DISTORTION_NAMES[lens])})", path, key)
        return lens
    if n in (4, 5):
        return "k1k2p1p2k3" if n == 5 and D[4] != 0.0 else "k1k2p1p2"
    if n == 8:
        return "rational"
    raise RigFileError(
        f"{path}: {key} has {n} distortion coefficients; this package reads 4 or 5 (k1 k2 p1 "
        "p2 [k3]), 8 (the rational model) or a fisheye's 4 with a 'lens: fisheye' node",
        path, key)


def checked_rotation(M, path: Path, key: str, fix: str) -> np.ndarray:
    """``M`` as a rotation by :func:`calibration.poses.check_rotation`, or a RigFileError."""
    try:
        return check_rotation(M, name=f"{path}: {key!r}", fix=fix)
    except InvalidInputError as exc:
        raise RigFileError(str(exc), path, key) from None


__all__ = ["CV_ERRORS", "OPENCV_DTYPES", "checked_rotation", "cv_reason", "damaged",
           "fs_image_size", "fs_node", "lens_of_coefficients", "matrix_node", "open_storage",
           "require_file"]
