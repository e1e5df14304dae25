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
    ``stereo_image_proc`` works.  See :mod:`rig.io.camera_info`.
``.json`` — the project's own format
    Everything: ``format``, ``format_version`` (:data:`FORMAT_VERSION`), the calibration
    model, both cameras, ``R``, ``T``, the uncertainty dict, the provenance (inputs,
    package version, date, command line) and the ``rectification`` (model ``pinhole`` or
    ``latlon``, size, field of view, focal length or angular scale, ``R1``, ``R2``, what
    was ``requested``; only ``requested`` is read back).

Every write is atomic (:mod:`rig.io.atomic`): a failed write leaves a previous file untouched.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import sys
from pathlib import Path

import cv2
import numpy as np

from calibration.camera import LENSES, CameraModel, distortion_names, valid_lens
from calibration.errors import CalibrationError, InvalidInputError
from calibration.lens_fit import opencv_cameras
from rig.errors import RigFileError, format_number, quote
from rig.io import jsontext
from rig.io.atomic import atomic_path, atomic_write_text
from rig.io.filestorage import (
    checked_rotation,
    fs_image_size,
    fs_node,
    lens_of_coefficients,
    matrix_node,
    open_storage,
    require_file,
)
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
        ".yaml/.yml/.xml (OpenCV FileStorage) or rig.io.camera_info.save_camera_info for ROS",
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
        "(a pair of ROS camera_info files loads with rig.io.camera_info.load_camera_info)",
        path,
    )














# --------------------------------------------------------------------------------------
# OpenCV FileStorage
# --------------------------------------------------------------------------------------


def _opencv_nodes(rig: StereoRig) -> list[tuple[str, object]]:
    """The (name, value) pairs of an OpenCV stereo file, in the order written (name ``#``:
    a comment)."""
    (left, note_l), (right, note_r) = opencv_cameras(rig.left, rig.right)
    M1, D1 = left.to_opencv()
    M2, D2 = right.to_opencv()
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
    if left.lens != "k1k2p1p2":
        nodes.insert(2, ("lens", left.lens))
    if note_l:
        nodes[:0] = [("#", f"M1 D1: {note_l}"), ("#", f"M2 D2: {note_r}")]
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








def _mat(fs: cv2.FileStorage, path: Path, key: str, shapes: tuple[tuple[int, int], ...]
         ) -> np.ndarray:
    """An ``!!opencv-matrix`` of an OpenCV stereo file (see :func:`matrix_node`)."""
    return matrix_node(fs, path, key, shapes, opencv=True)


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
        present = [key for key, _ in group if not fs_node(fs, path, key).empty()]
        if not present:
            continue
        for key, shape in group:
            if key not in present:
                raise RigFileError(
                    f"{path}: has {', '.join(present)} but not {key!r}; the file is "
                    "incomplete (truncated?); restore it or write it again", path, key)
            _mat(fs, path, key, (shape,))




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
    fs = open_storage(path)
    try:
        if fs_node(fs, path, "M1").empty() and not fs_node(fs, path, "camera_matrix").empty():
            raise RigFileError(
                f"{path}: this is a ROS camera_info file (one camera); load the pair with "
                "rig.io.camera_info.load_camera_info(left_path, right_path)", path, "M1")
        M1 = _mat(fs, path, "M1", ((3, 3),))
        M2 = _mat(fs, path, "M2", ((3, 3),))
        D1 = _mat(fs, path, "D1", ()).reshape(-1)
        D2 = _mat(fs, path, "D2", ()).reshape(-1)
        R = checked_rotation(_mat(fs, path, "R", ((3, 3),)), path, "R", _FIX_R)
        T = _mat(fs, path, "T", ((3, 1), (1, 3))).reshape(3)
        size = fs_image_size(fs, path, required=False)
        _check_derived_keys(fs, path)
        lens_node = fs_node(fs, path, "lens")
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
    if not isinstance(lens, str) or not valid_lens(lens):
        raise RigFileError(f"{path}: {which}.lens {quote(lens)} is not one of {LENSES} or "
                           "splined-NxM-fovAxB", path, f"{which}.lens")
    try:
        expected = " ".join(distortion_names(lens))
    except CalibrationError as exc:
        raise RigFileError(f"{path}: {which}.lens: {exc}", path, f"{which}.lens") from exc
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
    R = checked_rotation(_get(doc, "R", path), path, "R", _FIX_R)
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
    except (CalibrationError, TypeError, ValueError, IndexError, KeyError, OverflowError) as exc:
        raise RigFileError(f"{path}: 'rectification.requested': {exc!r}", path,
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
    require_file(path)
    try:
        doc = jsontext.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RigFileError(f"{path}: not valid JSON ({exc})", path) from exc
    return rig_from_dict(doc, path)


__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "RigFileError",
    "load_json",
    "load_opencv",
    "load_rig",
    "rig_from_dict",
    "rig_to_dict",
    "save_json",
    "save_opencv",
    "save_rig",
]
