"""Stereo-rig files: OpenCV FileStorage, ROS camera_info and the project's own JSON.

Formats
-------
``.yaml`` / ``.yml`` / ``.xml`` — OpenCV FileStorage
    ``image_width image_height M1 D1 M2 D2 R T E F R1 R2 P1 P2 Q`` as OpenCV's
    ``stereo_calib`` sample writes them (``D`` as 1×5 with k3 = 0, ``T`` as 3×1); readable by
    ``cv2.FileStorage`` in any language.  Written by ``cv2.FileStorage`` itself.
ROS camera_info YAML, one file per camera
    The keys of ``camera_calibration_parsers`` (``image_width``, ``image_height``,
    ``camera_name``, ``camera_matrix``, ``distortion_model: plumb_bob``,
    ``distortion_coefficients``, ``rectification_matrix``, ``projection_matrix``) with the
    stereo rectification (``R1/P1`` left, ``R2/P2`` right; ``P2[0, 3] = −fx' B``) so that
    ``stereo_image_proc`` works.  See :func:`save_camera_info` / :func:`load_camera_info`.
``.json`` — the project's own format
    Everything: ``format``, ``format_version`` (:data:`FORMAT_VERSION`), the calibration
    model, both cameras, ``R``, ``T``, the uncertainty dict and the provenance (inputs,
    package version, date, command line).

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

from calibration.camera import CameraModel
from calibration.errors import CalibrationError, InvalidInputError
from calibration.poses import check_rotation
from rig.errors import RigFileError
from rig.io.atomic import atomic_path, atomic_write_text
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
    if not path.is_file():
        raise FileNotFoundError(f"rig file {path} does not exist; check the path")


# --------------------------------------------------------------------------------------
# OpenCV FileStorage
# --------------------------------------------------------------------------------------


def _opencv_nodes(rig: StereoRig, alpha: float) -> list[tuple[str, object]]:
    """The (name, value) pairs of an OpenCV stereo file, in the order written."""
    M1, D1 = rig.left.to_opencv()
    M2, D2 = rig.right.to_opencv()
    w, h = rig.left.image_size
    nodes: list[tuple[str, object]] = [
        ("image_width", int(w)), ("image_height", int(h)),
        ("M1", M1), ("D1", D1.reshape(1, 5)), ("M2", M2), ("D2", D2.reshape(1, 5)),
        ("R", rig.R), ("T", rig.T.reshape(3, 1)), ("E", rig.E), ("F", rig.F),
    ]
    if w > 0 and h > 0 and tuple(rig.right.image_size) == (w, h):
        rect = rig.rectify(alpha=alpha, maps=False)
        nodes += [("R1", rect.R1), ("R2", rect.R2), ("P1", rect.P1), ("P2", rect.P2),
                  ("Q", rect.Q)]
    return nodes


def _write_opencv_nodes(fs: cv2.FileStorage, nodes: list[tuple[str, object]]) -> None:
    for name, value in nodes:
        fs.write(name, np.ascontiguousarray(value, dtype=float)
                 if isinstance(value, np.ndarray) else value)


def save_opencv(rig: StereoRig, path: str | os.PathLike, alpha: float = 0.0) -> Path:
    """Write an OpenCV FileStorage stereo file (YAML or XML by extension), atomically.

    Parameters
    ----------
    rig : StereoRig
    path : str or path-like
        ``.yaml``, ``.yml`` or ``.xml``.
    alpha : float
        Free scaling of the rectification written as ``R1 R2 P1 P2 Q`` (omitted when the
        cameras have no common ``image_size``).

    Returns
    -------
    path : pathlib.Path
    """
    path = Path(path)
    if path.suffix.lower() not in OPENCV_SUFFIXES:
        raise RigFileError(f"{path}: an OpenCV file must end in .yaml, .yml or .xml", path)
    nodes = _opencv_nodes(rig, alpha)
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
    except cv2.error as exc:
        raise RigFileError(f"{path}: not a readable OpenCV FileStorage / YAML file ({exc})",
                           path) from exc
    if not fs.isOpened():
        raise RigFileError(f"{path}: cv2.FileStorage cannot open it; is it YAML or XML?", path)
    return fs


def _mat(fs: cv2.FileStorage, path: Path, key: str, shapes: tuple[tuple[int, int], ...]
         ) -> np.ndarray:
    node = fs.getNode(key)
    if node.empty():
        raise RigFileError(f"{path}: missing key {key!r}", path, key)
    m = node.mat()
    if m is None:
        raise RigFileError(f"{path}: key {key!r} is not an OpenCV matrix (!!opencv-matrix)",
                           path, key)
    m = np.asarray(m, dtype=float)
    if m.ndim == 1:
        m = m[:, None]
    if shapes and m.shape not in shapes:
        raise RigFileError(
            f"{path}: key {key!r} has shape {m.shape}, expected one of {list(shapes)}",
            path, key)
    return m


def load_opencv(path: str | os.PathLike) -> StereoRig:
    """Read an OpenCV FileStorage stereo file (``M1 D1 M2 D2 R T`` [``image_width``...]).

    ``E F R1 R2 P1 P2 Q`` are derived quantities and are not read.  Files without
    ``image_width``/``image_height`` (OpenCV's ``intrinsics.yml`` + ``extrinsics.yml``
    merged) load with ``image_size = (0, 0)``.

    Raises
    ------
    RigFileError
        Naming the file and the missing or malformed key.
    """
    path = Path(path)
    fs = _open_storage(path)
    try:
        if fs.getNode("M1").empty() and not fs.getNode("camera_matrix").empty():
            raise RigFileError(
                f"{path}: this is a ROS camera_info file (one camera); load the pair with "
                "rig.io.rigfiles.load_camera_info(left_path, right_path)", path, "M1")
        M1 = _mat(fs, path, "M1", ((3, 3),))
        M2 = _mat(fs, path, "M2", ((3, 3),))
        D1 = _mat(fs, path, "D1", ()).reshape(-1)
        D2 = _mat(fs, path, "D2", ()).reshape(-1)
        R = _check_rotation(_mat(fs, path, "R", ((3, 3),)), path, "R", _FIX_R)
        T = _mat(fs, path, "T", ((3, 1), (1, 3))).reshape(3)
        size = []
        for key in ("image_width", "image_height"):
            node = fs.getNode(key)
            size.append(0 if node.empty() else int(round(node.real())))
    finally:
        fs.release()
    try:
        left = CameraModel.from_opencv(M1, D1, image_size=tuple(size))
        right = CameraModel.from_opencv(M2, D2, image_size=tuple(size))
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
        + "distortion_model: plumb_bob\n"
        + _yaml_matrix("distortion_coefficients", D.reshape(1, 5))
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


def save_camera_info(rig: StereoRig, dir_or_prefix: str | os.PathLike, alpha: float = 0.0,
                     camera_names: tuple[str, str] = ("left", "right")) -> tuple[Path, Path]:
    """Write the rig as two ROS camera_info YAML files (``left.yaml``, ``right.yaml``).

    Each carries its camera's ``K`` and ``D`` and the stereo rectification: ``R1, P1`` in the
    left file, ``R2, P2`` in the right one (``P2[0, 3] = −fx' B``), as
    ``stereo_image_proc`` expects.

    Parameters
    ----------
    rig : StereoRig
        Both cameras must have the same, non-zero ``image_size``.
    dir_or_prefix : str or path-like
        An existing directory (files ``left.yaml``, ``right.yaml`` in it) or a prefix
        (``out/cam_`` → ``out/cam_left.yaml``, ``out/cam_right.yaml``).
    alpha : float
        Free scaling of the rectification (see :meth:`StereoRig.rectify`).
    camera_names : (str, str)
        ``camera_name`` of each file.

    Returns
    -------
    left_path, right_path : pathlib.Path
    """
    rect = rig.rectify(alpha=alpha, maps=False)
    left_path, right_path = camera_info_paths(dir_or_prefix)
    texts = (camera_info_text(rig.left, rect.R1, rect.P1, camera_names[0]),
             camera_info_text(rig.right, rect.R2, rect.P2, camera_names[1]))
    for p, text in zip((left_path, right_path), texts, strict=True):
        atomic_write_text(p, text)
    return left_path, right_path


def _info_matrix(fs: cv2.FileStorage, path: Path, key: str, shape: tuple[int, int] | None
                 ) -> np.ndarray:
    node = fs.getNode(key)
    if node.empty():
        raise RigFileError(f"{path}: missing key {key!r}", path, key)
    rows, cols, data = node.getNode("rows"), node.getNode("cols"), node.getNode("data")
    for sub, n in (("rows", rows), ("cols", cols), ("data", data)):
        if n.empty():
            raise RigFileError(f"{path}: missing key '{key}.{sub}'", path, f"{key}.{sub}")
    if not data.isSeq():
        raise RigFileError(f"{path}: '{key}.data' must be a list of numbers", path,
                           f"{key}.data")
    r, c = int(rows.real()), int(cols.real())
    values = np.array([data.at(i).real() for i in range(data.size())], dtype=float)
    if values.size != r * c:
        raise RigFileError(
            f"{path}: '{key}.data' has {values.size} values, rows × cols = {r} × {c}", path,
            f"{key}.data")
    M = values.reshape(r, c)
    if shape is not None and M.shape != shape:
        raise RigFileError(f"{path}: {key!r} is {M.shape}, expected {shape}", path, key)
    return M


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
        size = []
        for key in ("image_width", "image_height"):
            node = fs.getNode(key)
            if node.empty():
                raise RigFileError(f"{path}: missing key {key!r}", path, key)
            size.append(int(round(node.real())))
        name_node = fs.getNode("camera_name")
        name = "" if name_node.empty() else name_node.string()
        model_node = fs.getNode("distortion_model")
        if model_node.empty():
            raise RigFileError(f"{path}: missing key 'distortion_model'", path,
                               "distortion_model")
        model = model_node.string()
        if model not in ("plumb_bob", "rational_polynomial"):
            raise RigFileError(
                f"{path}: distortion_model {model!r} is not supported; this model reads "
                "plumb_bob (k1, k2, p1, p2, k3 = 0)", path, "distortion_model")
        K = _info_matrix(fs, path, "camera_matrix", (3, 3))
        D = _info_matrix(fs, path, "distortion_coefficients", None).reshape(-1)
        R_rect = _info_matrix(fs, path, "rectification_matrix", (3, 3))
        P = _info_matrix(fs, path, "projection_matrix", (3, 4))
    finally:
        fs.release()
    try:
        camera = CameraModel.from_opencv(K, D, image_size=tuple(size))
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
        "left": rig.left.to_dict(),
        "right": rig.right.to_dict(),
        "R": rig.R,
        "T": rig.T,
        "baseline_m": rig.baseline,
        "uncertainty": rig.uncertainty,
        "provenance": provenance,
        "meta": meta,
    }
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
    order = d.get("dist_order", "k1 k2 p1 p2")
    if order != "k1 k2 p1 p2":
        raise RigFileError(f"{path}: {which}.dist_order {order!r} is not 'k1 k2 p1 p2'", path,
                           f"{which}.dist_order")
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
        raise RigFileError(f"{path}: format_version must be a positive integer, got {version!r}",
                           path, "format_version")
    if version > FORMAT_VERSION:
        raise RigFileError(
            f"{path} was written by a newer version of {PACKAGE_NAME} (format_version "
            f"{version}, this one reads up to {FORMAT_VERSION}); upgrade the package to read it",
            path, "format_version")
    left = _camera_from_json(_get(doc, "left", path), path, "left")
    right = _camera_from_json(_get(doc, "right", path), path, "right")
    R = _check_rotation(_get(doc, "R", path), path, "R", _FIX_R)
    T = _get(doc, "T", path)
    meta = dict(doc.get("meta") or {})
    if doc.get("model") is not None:
        meta["model"] = doc["model"]
    meta.update(doc.get("provenance") or {})
    try:
        return StereoRig(left, right, np.asarray(R, dtype=float), np.asarray(T, dtype=float),
                         meta=meta, uncertainty=doc.get("uncertainty") or {})
    except (CalibrationError, TypeError, ValueError) as exc:
        raise RigFileError(f"{path}: invalid R or T: {exc}", path) from exc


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
        doc = json.loads(path.read_text(encoding="utf-8"))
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
