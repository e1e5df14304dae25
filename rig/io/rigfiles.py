"""Stereo-rig files: OpenCV FileStorage, ROS camera_info and the project's own JSON.

Formats
-------
``.yaml`` / ``.yml`` / ``.xml`` — OpenCV FileStorage
    ``image_width image_height M1 D1 M2 D2 R T E F R1 R2 P1 P2 Q`` as OpenCV's
    ``stereo_calib`` sample writes them (``T`` as 3×1); readable by ``cv2.FileStorage`` in
    any language.  Written by ``cv2.FileStorage`` itself.  ``D`` as OpenCV's functions for
    the lens take it: 1×5 (k1 k2 p1 p2 k3, k3 = 0 for the paper's lens), 1×8 for
    ``rational``, 1×4 for ``fisheye`` (``cv2.fisheye``); other lenses than the paper's add
    a ``lens`` string node (see :data:`calibration.camera.LENSES`), without which 4 or 5
    coefficients read as the paper's lens (or k1k2p1p2k3 when k3 ≠ 0) and 8 as ``rational``.
ROS camera_info YAML, one file per camera
    The keys of ``camera_calibration_parsers`` (``image_width``, ``image_height``,
    ``camera_name``, ``camera_matrix``, ``distortion_model`` — ``plumb_bob`` (5
    coefficients, the paper's lens and k1k2p1p2k3), ``rational_polynomial`` (8) or
    ``equidistant`` (4, the fisheye) —,
    ``distortion_coefficients``, ``rectification_matrix``, ``projection_matrix``) with the
    stereo rectification (``R1/P1`` left, ``R2/P2`` right; ``P2[0, 3] = −fx' B``) so that
    ``stereo_image_proc`` works.  See :func:`save_camera_info` / :func:`load_camera_info`.
``.json`` — the project's own format
    Everything: ``format``, ``format_version`` (:data:`FORMAT_VERSION`), the calibration
    model, both cameras, ``R``, ``T``, the uncertainty dict, the provenance (inputs,
    package version, date, command line) and the ``rectification`` (model ``pinhole`` or
    ``latlon``, size, field of view, focal length or angular scale, ``R1``, ``R2``, what
    was ``requested``; only ``requested`` is read back).

Every write is atomic (:mod:`rig.io.atomic`): a failed write leaves a previous file untouched.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import sys
from pathlib import Path

import cv2
import numpy as np

from calibration.camera import LENS_DISTORTION_NAMES, LENSES, CameraModel
from calibration.errors import CalibrationError, InvalidInputError
from calibration.poses import check_rotation
from rig.errors import RigFileError, RigFileNotFoundError, format_number, quote
from rig.io import jsontext
from rig.io.atomic import OutputSet, atomic_path, atomic_write_text
from rig.stereo.rectify import (
    RectificationChoice,
    file_rectification,
    rectification_description,
)
from rig.stereo.rig import StereoRig

#: ``format`` of the project's JSON rig files.
FORMAT_NAME = "stereo-rig-guidance/stereo-rig"
#: Current ``format_version`` written; files with a larger one are refused.
FORMAT_VERSION = 1
#: Distribution name used for the package version in the provenance.
PACKAGE_NAME = "stereo-rig-guidance"

OPENCV_SUFFIXES = (".yaml", ".yml", ".xml")
#: ROS camera_info ``distortion_model`` of each lens.
ROS_DISTORTION_MODELS = {"k1k2p1p2": "plumb_bob", "k1k2p1p2k3": "plumb_bob",
                         "rational": "rational_polynomial", "fisheye": "equidistant"}
JSON_SUFFIXES = (".json",)
_PROVENANCE_KEYS = ("inputs", "package_version", "date", "command_line")
#: What to do about a stereo rotation R that is not one.
_FIX_R = ("R must be the left-to-right rotation of a stereo calibration (X_right = R X_left + T); "
          "re-run rig calibrate or re-export the file")


# --------------------------------------------------------------------------------------
# Dispatch by extension
# --------------------------------------------------------------------------------------


def save_rig(rig: StereoRig, path: str | os.PathLike) -> Path:
    """Write ``rig`` to ``path``, the format chosen by the extension.

    Parameters
    ----------
    rig : StereoRig
    path : str or path-like
        ``.yaml``/``.yml``/``.xml`` (OpenCV FileStorage) or ``.json`` (project format).
        For ROS camera_info files use :func:`save_camera_info`.

    Returns
    -------
    path : pathlib.Path
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in JSON_SUFFIXES:
        return save_json(rig, path)
    if suffix in OPENCV_SUFFIXES:
        return save_opencv(rig, path)
    raise RigFileError(
        f"{path}: unknown rig file extension {suffix!r}; use .json (everything), "
        ".yaml/.yml/.xml (OpenCV FileStorage) or rig.io.rigfiles.save_camera_info for ROS",
        path,
    )


def load_rig(path: str | os.PathLike) -> StereoRig:
    """Read a rig written by :func:`save_rig` (or by OpenCV's stereo_calib sample).

    Parameters
    ----------
    path : str or path-like
        ``.json``, ``.yaml``, ``.yml`` or ``.xml``.

    Returns
    -------
    StereoRig
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in JSON_SUFFIXES:
        return load_json(path)
    if suffix in OPENCV_SUFFIXES:
        return load_opencv(path)
    raise RigFileError(
        f"{path}: unknown rig file extension {suffix!r}; expected .json, .yaml, .yml or .xml "
        "(a pair of ROS camera_info files loads with rig.io.rigfiles.load_camera_info)",
        path,
    )


def _require_file(path: Path) -> None:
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
_CV_ERRORS = (cv2.error, SystemError)


def _cv_reason(exc: BaseException) -> str:
    """The OpenCV message behind ``exc`` in one short line."""
    while not isinstance(exc, cv2.error) and exc.__cause__ is not None:
        exc = exc.__cause__
    text = str(exc).strip().split("error: ", 1)[-1]
    return " ".join(text.split())


def _damaged(path: Path, key: str | None, exc: BaseException) -> RigFileError:
    where = f"key {key!r}: " if key else ""
    return RigFileError(
        f"{path}: {where}the file is damaged (truncated?) or not an OpenCV / ROS calibration "
        f"file ({_cv_reason(exc)}); restore it or write it again", path, key)


def _node(fs: cv2.FileStorage | cv2.FileNode, path: Path, key: str,
          where: str | None = None) -> cv2.FileNode:
    """``fs[key]``, with OpenCV's errors (a root that is not a map, ...) named.

    ``where`` names the key in messages (default ``key``), e.g. ``camera_matrix.rows``.
    """
    try:
        return fs.getNode(key)
    except _CV_ERRORS as exc:
        raise _damaged(path, where or key, exc) from None


def _image_size(fs: cv2.FileStorage, path: Path, required: bool) -> tuple[int, int]:
    """``(image_width, image_height)``: positive integers, or ``(0, 0)`` when both are absent
    and not ``required``."""
    nodes = [(key, _node(fs, path, key)) for key in ("image_width", "image_height")]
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


# --------------------------------------------------------------------------------------
# OpenCV FileStorage
# --------------------------------------------------------------------------------------


def _opencv_nodes(rig: StereoRig) -> list[tuple[str, object]]:
    """The (name, value) pairs of an OpenCV stereo file, in the order written (name ``#``:
    a comment)."""
    M1, D1 = rig.left.to_opencv()
    M2, D2 = rig.right.to_opencv()
    w, h = rig.left.image_size
    if rig.left.lens != rig.right.lens:
        raise RigFileError(
            f"the left lens is {rig.left.lens!r} and the right {rig.right.lens!r}; an OpenCV "
            "stereo file holds one lens model — calibrate both cameras with one lens")
    # An unknown size (0, 0) is left out, as in OpenCV's own intrinsics files.
    nodes: list[tuple[str, object]] = [
        ("image_width", int(w)), ("image_height", int(h))] if w > 0 and h > 0 else []
    nodes += [
        ("M1", M1), ("D1", D1.reshape(1, -1)), ("M2", M2), ("D2", D2.reshape(1, -1)),
        ("R", rig.R), ("T", rig.T.reshape(3, 1)), ("E", rig.E), ("F", rig.F),
    ]
    if rig.left.lens != "k1k2p1p2":
        nodes.insert(2, ("lens", rig.left.lens))
    if w > 0 and h > 0 and tuple(rig.right.image_size) == (w, h):
        try:
            rect = file_rectification(rig)
        except InvalidInputError as exc:  # the rig still saves, without R1 … Q, saying why
            return [("#", f"no R1 R2 P1 P2 Q: {exc}")] + nodes
        (rw, rh), (fh, fv) = rect.image_size, rect.fov_deg
        model = rig.chosen_rectification(maps=False).model
        note = ("" if model == "pinhole" else " The rig's own rectification is lat-long (see "
                "'rectification' in its .json); this is the widest pinhole OpenCV's maps know.")
        # first in the file: a file cut inside it lacks every key and is refused
        nodes.insert(0, ("#", f"R1 R2 P1 P2 Q below: a pinhole rectification, {rw}x{rh} px, focal "
                           f"{rect.P1[0, 0]:.2f} px, field of view {fh:.1f} x {fv:.1f} deg; "
                           "maps: cv2.initUndistortRectifyMap (cv2.fisheye's for a fisheye) "
                           f"with (M, D, R, P) and size ({rw}, {rh}).{note}"))
        nodes += [("R1", rect.R1), ("R2", rect.R2), ("P1", rect.P1), ("P2", rect.P2),
                  ("Q", rect.Q)]
    return nodes


def _write_opencv_nodes(fs: cv2.FileStorage, nodes: list[tuple[str, object]]) -> None:
    for name, value in nodes:
        if name == "#":
            fs.writeComment(value)
            continue
        fs.write(name, np.ascontiguousarray(value, dtype=float)
                 if isinstance(value, np.ndarray) else value)


def save_opencv(rig: StereoRig, path: str | os.PathLike) -> Path:
    """Write an OpenCV FileStorage stereo file (YAML or XML by extension), atomically.

    ``R1 R2 P1 P2 Q`` are the pinhole rectification of
    :func:`rig.stereo.rectify.file_rectification` (the rig's chosen one, or for a lat-long
    choice the widest pinhole), preceded by a comment giving its size, focal length and
    field of view; omitted when the cameras have no common ``image_size``.

    Parameters
    ----------
    rig : StereoRig
    path : str or path-like
        ``.yaml``, ``.yml`` or ``.xml``.

    Returns
    -------
    path : pathlib.Path
    """
    path = Path(path)
    if path.suffix.lower() not in OPENCV_SUFFIXES:
        raise RigFileError(f"{path}: an OpenCV file must end in .yaml, .yml or .xml", path)
    nodes = _opencv_nodes(rig)
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        if not fs.isOpened():
            raise RigFileError(f"{path}: cv2.FileStorage could not open {tmp} to write", path)
        try:
            _write_opencv_nodes(fs, nodes)
        finally:
            fs.release()
    return path


def _open_storage(path: Path) -> cv2.FileStorage:
    _require_file(path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except _CV_ERRORS as exc:
        raise _damaged(path, None, exc) from None
    if not fs.isOpened():
        raise RigFileError(f"{path}: cv2.FileStorage cannot open it; is it YAML or XML?", path)
    return fs


#: ``dt`` of a one-channel OpenCV matrix (uchar, char, ushort, short, int, float, double).
_OPENCV_DTYPES = frozenset("ucwsifd")


def _matrix_node(fs: cv2.FileStorage, path: Path, key: str,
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
    node = _node(fs, path, key)
    if node.empty():
        raise RigFileError(f"{path}: missing key {key!r}", path, key)
    subs = ("rows", "cols", "dt", "data") if opencv else ("rows", "cols", "data")
    if not node.isMap():
        raise RigFileError(f"{path}: key {key!r} must be a matrix with {', '.join(subs)}"
                           + (" (!!opencv-matrix)" if opencv else ""), path, key)
    nodes = {sub: _node(node, path, sub, f"{key}.{sub}") for sub in subs}
    for sub, n in nodes.items():
        if n.empty():
            raise RigFileError(f"{path}: missing key '{key}.{sub}'", path, f"{key}.{sub}")
    for sub in ("rows", "cols"):
        if not nodes[sub].isInt() or nodes[sub].real() < 1:
            raise RigFileError(f"{path}: '{key}.{sub}' must be a positive integer", path,
                               f"{key}.{sub}")
    if opencv and not (nodes["dt"].isString() and nodes["dt"].string() in _OPENCV_DTYPES):
        raise RigFileError(f"{path}: '{key}.dt' must be one of {sorted(_OPENCV_DTYPES)} (a "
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


def _mat(fs: cv2.FileStorage, path: Path, key: str, shapes: tuple[tuple[int, int], ...]
         ) -> np.ndarray:
    """An ``!!opencv-matrix`` of an OpenCV stereo file (see :func:`_matrix_node`)."""
    return _matrix_node(fs, path, key, shapes, opencv=True)


#: Keys that :func:`save_opencv` writes but :func:`load_opencv` does not use, in groups that
#: are written together (E, F always; the rectification when the size is known).
_DERIVED_GROUPS = ((("E", (3, 3)), ("F", (3, 3))),
                   (("R1", (3, 3)), ("R2", (3, 3)), ("P1", (3, 4)), ("P2", (3, 4)),
                    ("Q", (4, 4))))


def _check_derived_keys(fs: cv2.FileStorage, path: Path) -> None:
    """Refuse a file cut short: a derived group present in part, or a malformed member.

    A truncated file is the likeliest bad rig file; its last key is then missing or
    incomplete although the keys that are read (``M1 … T``) may be intact.
    """
    for group in _DERIVED_GROUPS:
        present = [key for key, _ in group if not _node(fs, path, key).empty()]
        if not present:
            continue
        for key, shape in group:
            if key not in present:
                raise RigFileError(
                    f"{path}: has {', '.join(present)} but not {key!r}; the file is "
                    "incomplete (truncated?); restore it or write it again", path, key)
            _mat(fs, path, key, (shape,))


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


def load_opencv(path: str | os.PathLike) -> StereoRig:
    """Read an OpenCV FileStorage stereo file (``M1 D1 M2 D2 R T`` [``image_width``...]).

    ``E F R1 R2 P1 P2 Q`` are derived quantities and are not read.  Files without
    ``image_width``/``image_height`` (OpenCV's ``intrinsics.yml`` + ``extrinsics.yml``
    merged) load with ``image_size = (0, 0)``; present, they must be positive integers.
    ``E F`` and ``R1 R2 P1 P2 Q``, when present, must be complete (a truncated file is
    refused).

    Raises
    ------
    RigFileError
        Naming the file and the missing or malformed key (also for an empty, truncated or
        garbage file, which OpenCV's reader reports as ``SystemError`` / ``cv2.error``).
    RigFileNotFoundError
        The file does not exist.
    """
    path = Path(path)
    fs = _open_storage(path)
    try:
        if _node(fs, path, "M1").empty() and not _node(fs, path, "camera_matrix").empty():
            raise RigFileError(
                f"{path}: this is a ROS camera_info file (one camera); load the pair with "
                "rig.io.rigfiles.load_camera_info(left_path, right_path)", path, "M1")
        M1 = _mat(fs, path, "M1", ((3, 3),))
        M2 = _mat(fs, path, "M2", ((3, 3),))
        D1 = _mat(fs, path, "D1", ()).reshape(-1)
        D2 = _mat(fs, path, "D2", ()).reshape(-1)
        R = _check_rotation(_mat(fs, path, "R", ((3, 3),)), path, "R", _FIX_R)
        T = _mat(fs, path, "T", ((3, 1), (1, 3))).reshape(3)
        size = _image_size(fs, path, required=False)
        _check_derived_keys(fs, path)
        lens_node = _node(fs, path, "lens")
        if not lens_node.empty() and not lens_node.isString():
            raise RigFileError(f"{path}: 'lens' must be a string, one of {LENSES}", path,
                               "lens")
        lens = None if lens_node.empty() else lens_node.string()
    finally:
        fs.release()
    lens_l = lens_of_coefficients(D1, lens, path, "D1")
    lens_r = lens_of_coefficients(D2, lens, path, "D2")
    try:
        left = CameraModel.from_opencv(M1, D1, image_size=tuple(size), lens=lens_l)
        right = CameraModel.from_opencv(M2, D2, image_size=tuple(size), lens=lens_r)
        return StereoRig(left, right, R, T, meta={"loaded_from": str(path)})
    except CalibrationError as exc:
        raise RigFileError(f"{path}: {exc}", path) from exc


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
    """A matrix of a ROS camera_info file (see :func:`_matrix_node`)."""
    return _matrix_node(fs, path, key, (shape,) if shape else (), opencv=False)


def read_camera_info(path: str | os.PathLike) -> dict:
    """Read one ROS camera_info YAML file.

    Returns
    -------
    info : dict
        ``camera`` (CameraModel), ``R_rect`` (3, 3), ``P`` (3, 4), ``camera_name`` (str).
    """
    path = Path(path)
    fs = _open_storage(path)
    try:
        size = _image_size(fs, path, required=True)
        name_node = _node(fs, path, "camera_name")
        name = "" if name_node.empty() else name_node.string()
        model_node = _node(fs, path, "distortion_model")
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


def _check_rotation(M, path: Path, key: str, fix: str) -> np.ndarray:
    """``M`` as a rotation by :func:`calibration.poses.check_rotation`, or a RigFileError."""
    try:
        return check_rotation(M, name=f"{path}: {key!r}", fix=fix)
    except InvalidInputError as exc:
        raise RigFileError(str(exc), path, key) from None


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
    _check_rotation(R1, left_path, "rectification_matrix", fix)
    _check_rotation(R2, right_path, "rectification_matrix", fix)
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


# --------------------------------------------------------------------------------------
# The project's JSON
# --------------------------------------------------------------------------------------


def _package_version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version
    except ImportError:  # pragma: no cover
        return "unknown"
    try:
        return version(PACKAGE_NAME)
    except PackageNotFoundError:
        return "unknown (not installed)"


def jsonable(obj, where: str = "rig"):
    """Plain JSON values of nested dicts/lists/arrays; non-finite floats become null."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist(), where)
    if isinstance(obj, np.generic):
        return jsonable(obj.item(), where)
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, (_dt.datetime, _dt.date)):
        return obj.isoformat()
    raise TypeError(
        f"{where} of type {type(obj).__name__} cannot be written to JSON; store numbers, "
        "strings, lists, dicts or numpy arrays in rig.meta / rig.uncertainty"
    )


def pop_provenance(meta: dict) -> dict:
    """Take the provenance keys out of ``meta`` (in place), filling in the missing ones:
    ``package_version`` (installed distribution), ``date`` (now, UTC, ISO 8601),
    ``command_line`` (``sys.argv``), ``inputs`` (empty)."""
    return {
        "inputs": meta.pop("inputs", []),
        "package_version": meta.pop("package_version", None) or _package_version(),
        "date": meta.pop("date", None)
        or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command_line": meta.pop("command_line", None) or list(sys.argv),
    }


def _camera_dict(camera: CameraModel) -> dict:
    """``camera.to_dict()`` without ``image_size`` when it is unknown (0, 0): a present
    ``image_size`` must be positive to load."""
    d = camera.to_dict()
    if tuple(camera.image_size) == (0, 0):
        d.pop("image_size", None)
    return d


def rig_to_dict(rig: StereoRig) -> dict:
    """The JSON document of a rig (format :data:`FORMAT_NAME`, version :data:`FORMAT_VERSION`).

    Provenance keys missing from ``rig.meta`` are filled in: ``package_version`` (installed
    distribution), ``date`` (now, UTC, ISO 8601), ``command_line`` (``sys.argv``),
    ``inputs`` (empty).
    """
    meta = dict(rig.meta)
    model = meta.pop("model", None)
    provenance = pop_provenance(meta)
    doc = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "model": model,
        "left": _camera_dict(rig.left),
        "right": _camera_dict(rig.right),
        "R": rig.R,
        "T": rig.T,
        "baseline_m": rig.baseline,
        "uncertainty": rig.uncertainty,
        "provenance": provenance,
        "meta": meta,
    }
    if min(*rig.left.image_size, *rig.right.image_size) > 0:
        try:
            doc["rectification"] = rectification_description(rig)
        except InvalidInputError as exc:  # the rig still saves; why it has none is said
            doc["rectification"] = {"requested": rig.rectification_choice.to_dict(),
                                    "error": str(exc)}
    return jsonable(doc)


def save_json(rig: StereoRig, path: str | os.PathLike) -> Path:
    """Write the project's JSON rig file atomically (see :func:`rig_to_dict`).

    Floats are written with the shortest text that reads back to the same double.
    """
    path = Path(path)
    text = json.dumps(rig_to_dict(rig), indent=2, allow_nan=False) + "\n"
    atomic_write_text(path, text)
    return path


def _get(d: dict, key: str, path: Path, where: str = ""):
    if not isinstance(d, dict) or key not in d:
        full = f"{where}.{key}" if where else key
        raise RigFileError(f"{path}: missing key {full!r}", path, full)
    return d[key]


def _camera_from_json(d, path: Path, which: str) -> CameraModel:
    if not isinstance(d, dict):
        raise RigFileError(f"{path}: {which!r} must be an object with fx, fy, cx, cy, dist",
                           path, which)
    for key in ("fx", "fy", "cx", "cy", "dist"):
        _get(d, key, path, which)
    if "image_size" in d:
        size = d["image_size"]
        if not (isinstance(size, list) and len(size) == 2
                and all(isinstance(v, int) and not isinstance(v, bool) and v >= 1
                        for v in size)):
            raise RigFileError(
                f"{path}: {which}.image_size must be [width, height] in pixels, two positive "
                f"integers, got {size!r} (leave the key out when the size is unknown)", path,
                f"{which}.image_size")
    lens = d.get("lens", "k1k2p1p2")
    if not isinstance(lens, str) or lens not in LENSES:
        raise RigFileError(f"{path}: {which}.lens {quote(lens)} is not one of {LENSES}", path,
                           f"{which}.lens")
    expected = " ".join(LENS_DISTORTION_NAMES[lens])
    order = d.get("dist_order", expected)
    if order != expected:
        raise RigFileError(f"{path}: {which}.dist_order {quote(order)} is not {expected!r} "
                           f"(the order of lens {lens!r})", path, f"{which}.dist_order")
    try:
        return CameraModel.from_dict(d)
    except (CalibrationError, TypeError, ValueError) as exc:
        raise RigFileError(f"{path}: invalid camera {which!r}: {exc}", path, which) from exc


def rig_from_dict(doc: dict, path: str | os.PathLike = "<dict>") -> StereoRig:
    """Inverse of :func:`rig_to_dict`; ``path`` only names the source in errors."""
    path = Path(path)
    if not isinstance(doc, dict):
        raise RigFileError(f"{path}: a rig file holds a JSON object, got {type(doc).__name__}",
                           path)
    fmt = _get(doc, "format", path)
    if fmt != FORMAT_NAME:
        raise RigFileError(f"{path}: format is {fmt!r}, expected {FORMAT_NAME!r}", path,
                           "format")
    version = _get(doc, "format_version", path)
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        got = format_number(version) if isinstance(version, int) else quote(version)
        raise RigFileError(f"{path}: format_version must be a positive integer, got {got}",
                           path, "format_version")
    if version > FORMAT_VERSION:
        raise RigFileError(
            f"{path} was written by a newer version of {PACKAGE_NAME} (format_version "
            f"{format_number(version)}, this one reads up to {FORMAT_VERSION}); upgrade the "
            "package to read it",
            path, "format_version")
    left = _camera_from_json(_get(doc, "left", path), path, "left")
    right = _camera_from_json(_get(doc, "right", path), path, "right")
    R = _check_rotation(_get(doc, "R", path), path, "R", _FIX_R)
    T = _get(doc, "T", path)
    for key in ("meta", "provenance", "uncertainty"):
        if not isinstance(doc.get(key) or {}, dict):
            raise RigFileError(f"{path}: {key!r} must be an object (or null), got "
                               f"{type(doc[key]).__name__}", path, key)
    if not isinstance(doc.get("model"), (str, type(None))):
        raise RigFileError(f"{path}: 'model' must be a string (or null)", path, "model")
    choice = _rectification_choice(doc.get("rectification"), path)
    meta = dict(doc.get("meta") or {})
    if doc.get("model") is not None:
        meta["model"] = doc["model"]
    meta.update(doc.get("provenance") or {})
    try:
        return StereoRig(left, right, np.asarray(R, dtype=float), np.asarray(T, dtype=float),
                         meta=meta, uncertainty=doc.get("uncertainty") or {},
                         rectification_choice=choice)
    except (CalibrationError, TypeError, ValueError) as exc:
        raise RigFileError(f"{path}: invalid R or T: {exc}", path) from exc


def _rectification_choice(doc, path: Path) -> RectificationChoice | None:
    """The ``requested`` rectification of a rig.json's ``rectification`` object (the rest is
    derived from the rig and not read), or None when there is none."""
    if doc is None:
        return None
    requested = doc.get("requested") if isinstance(doc, dict) else None
    if not isinstance(requested, dict):
        raise RigFileError(f"{path}: 'rectification' must be an object with 'requested' "
                           "{model, fov_deg, size}; write the file again (rig calibrate)",
                           path, "rectification.requested")
    try:
        return RectificationChoice.from_dict(requested)
    except (CalibrationError, TypeError, ValueError, IndexError) as exc:
        raise RigFileError(f"{path}: 'rectification.requested': {exc}", path,
                           "rectification.requested") from exc


def load_json(path: str | os.PathLike) -> StereoRig:
    """Read the project's JSON rig file.

    Raises
    ------
    RigFileError
        Not JSON, another format, a ``format_version`` newer than :data:`FORMAT_VERSION`
        ("written by a newer version, upgrade"), or a missing key (named).
    """
    path = Path(path)
    _require_file(path)
    try:
        doc = jsontext.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RigFileError(f"{path}: not valid JSON ({exc})", path) from exc
    return rig_from_dict(doc, path)


__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "RigFileError",
    "camera_info_paths",
    "camera_info_text",
    "load_camera_info",
    "load_json",
    "load_opencv",
    "load_rig",
    "read_camera_info",
    "rig_from_dict",
    "rig_to_dict",
    "save_camera_info",
    "save_json",
    "save_opencv",
    "save_rig",
]
