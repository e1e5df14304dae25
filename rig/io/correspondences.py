"""Point-correspondence files for ``rig calibrate-points``.

Two layouts are read:

- The project's JSON (``.json``)::

    {"format": "rig-correspondences", "format_version": 1,
     "image_size": [width, height],
     "views": [{"name": "view0",
                "object_points": [[x, y, 0], ...],   # board frame, z = 0
                "image_points": [[u, v], ...]}, ...]}  # pixels

- Zhang's 2000 layout: a ``Model.txt`` (one square per line, ``x1 y1 … x4 y4``) with
  ``data1.txt`` … ``dataN.txt`` beside it (the same layout, pixels).  Pass the folder or the
  ``Model.txt`` path.  The image size comes from ``CalibIm*.png`` beside them when present,
  else from ``--image-size`` (Zhang's images are 640×480).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.errors import CorrespondenceFileError, format_number, quote
from rig.io import jsontext
from rig.io.atomic import atomic_write_text
from rig.io.frames import natural_key


def parse_zhang_points(text: str) -> np.ndarray:
    """Points of one Zhang-layout file's text, shape (N, 2), in file order.

    Zhang's 2000 layout: ``Model.txt`` holds the model plane, one square per line as
    ``x1 y1 x2 y2 x3 y3 x4 y4``; each ``dataN.txt`` holds the detected image corners of view N
    in the same order and layout.
    """
    if "_" in text:  # float() and numpy read '1_000' as 1000
        raise ValueError("numbers must be written without underscores (1000, not 1_000)")
    vals = np.array(text.split(), dtype=float)
    if vals.size % 2:
        raise ValueError("a Zhang-layout file must hold an even number of values")
    return vals.reshape(-1, 2)


@dataclass
class Correspondences:
    object_points: list
    image_points: list
    image_size: tuple | None
    names: list
    source: str


def read_correspondences(path, image_size=None) -> Correspondences:
    """Read a JSON or Zhang-layout correspondence set (see the module docstring).

    Parameters
    ----------
    path : str or Path
        A ``.json`` file, a folder holding Zhang's ``Model.txt``, or that ``Model.txt``.
    image_size : (int, int), optional
        ``(width, height)`` (pixels) when the file does not give it.

    Returns
    -------
    Correspondences
        Object points (N_i, 3) on z = 0 and image points (N_i, 2) per view; their shapes are
        checked by :func:`calibration.calibrate_camera`, which names the view.

    Raises
    ------
    CorrespondenceFileError
        A missing or unreadable file, or a key of the wrong type (named).
    """
    path = Path(path)
    if not path.exists():
        raise CorrespondenceFileError(f"{path}: no such file or folder")
    if path.is_dir() or path.name.lower() == "model.txt":
        return _read_zhang(path if path.is_dir() else path.parent, image_size)
    if path.suffix.lower() != ".json":
        raise CorrespondenceFileError(
            f"{path}: expected a .json correspondence file or a folder with Zhang's Model.txt")
    try:
        doc = jsontext.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError
        raise CorrespondenceFileError(f"{path}: not readable JSON ({quote(str(exc))})") from None
    if not isinstance(doc, dict):
        raise CorrespondenceFileError(
            f"{path}: expected a JSON object with 'image_size' and 'views', got "
            f"{type(doc).__name__}")
    version = doc.get("format_version", 1)
    if isinstance(version, bool) or not isinstance(version, int | float):
        raise CorrespondenceFileError(
            f"{path}: format_version must be a number, got {quote(version)}")
    if version > 1:
        raise CorrespondenceFileError(
            f"{path}: written by a newer version (format_version {format_number(version)}); "
            "upgrade this tool")
    if "views" not in doc:
        raise CorrespondenceFileError(f"{path}: missing key 'views'")
    if not isinstance(doc["views"], list):
        raise CorrespondenceFileError(
            f"{path}: 'views' must be a list of views, got {type(doc['views']).__name__}")
    obj, img, names = [], [], []
    for i, v in enumerate(doc["views"]):
        X, U, name = _json_view(v, i, path)
        obj.append(X)
        img.append(U)
        names.append(name)
    size = doc.get("image_size") or image_size
    if size is None:
        raise CorrespondenceFileError(f"{path}: missing key 'image_size' (or pass --image-size)")
    return Correspondences(obj, img, _image_size(size, path), names, str(path))


def _json_view(v, i: int, path: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """Object points (N, 3), image points (N, 2) and name of ``views[i]`` of a JSON file."""
    if not isinstance(v, dict):
        raise CorrespondenceFileError(
            f"{path}: views[{i}] must be an object with 'object_points' and 'image_points', "
            f"got {type(v).__name__}")
    arrays = []
    for key, width in (("object_points", (2, 3)), ("image_points", (2,))):
        if key not in v:
            raise CorrespondenceFileError(f"{path}: views[{i}] has no key '{key}'")
        try:
            A = np.asarray(v[key], dtype=float)
        except (TypeError, ValueError, OverflowError) as exc:
            raise CorrespondenceFileError(
                f"{path}: views[{i}].{key} must be a list of numbers, one row per point "
                f"({quote(str(exc))})") from None
        if A.ndim != 2 or A.shape[1] not in width:
            raise CorrespondenceFileError(
                f"{path}: views[{i}].{key} must be rows of {' or '.join(map(str, width))} "
                f"numbers, got an array of shape {A.shape}")
        arrays.append(A)
    X, U = arrays
    if X.shape[1] == 2:
        X = np.column_stack([X, np.zeros(len(X))])
    name = v.get("name", f"view{i}")
    if not isinstance(name, str):
        raise CorrespondenceFileError(f"{path}: views[{i}].name must be a string, got "
                                      f"{quote(name)}")
    return X, U, name


def _image_size(size, source) -> tuple[int, int]:
    """``(width, height)`` from a file's ``image_size`` (or ``--image-size``), checked."""
    ok = (isinstance(size, list | tuple) and len(size) == 2
          and all(isinstance(s, int | float | np.integer | np.floating)
                  and not isinstance(s, bool) and 0 < s < 2**20 and float(s).is_integer()
                  for s in size))
    if not ok:
        raise CorrespondenceFileError(
            f"{source}: image_size must be [width, height] in pixels (two positive integers), "
            f"got {quote(size)}")
    return int(size[0]), int(size[1])


def _read_zhang(folder: Path, image_size) -> Correspondences:
    model = folder / "Model.txt"
    if not model.exists():
        raise CorrespondenceFileError(f"{folder}: no Model.txt (Zhang's layout)")
    M = _parse(model)
    X = np.column_stack([M, np.zeros(len(M))])
    data = sorted(folder.glob("data*.txt"), key=lambda p: natural_key(p.name))
    if not data:
        raise CorrespondenceFileError(f"{folder}: no data*.txt beside Model.txt")
    img, names = [], []
    for p in data:
        uv = _parse(p)
        if len(uv) != len(X):
            raise CorrespondenceFileError(
                f"{p}: {len(uv)} points but Model.txt has {len(X)}; they must correspond")
        img.append(uv)
        names.append(p.stem)
    if image_size is None:
        ims = sorted(folder.glob("CalibIm*.png"))
        if ims:
            import cv2

            im = cv2.imread(str(ims[0]), cv2.IMREAD_UNCHANGED)
            if im is not None:
                image_size = (im.shape[1], im.shape[0])
    if image_size is None:
        raise CorrespondenceFileError(
            f"{folder}: the image size is unknown (no CalibIm*.png); pass --image-size WxH")
    return Correspondences([X] * len(img), img, _image_size(image_size, folder), names,
                           str(folder))


def _parse(path: Path) -> np.ndarray:
    try:
        return parse_zhang_points(path.read_text())
    except (OSError, ValueError) as exc:
        raise CorrespondenceFileError(f"{path}: {quote(str(exc))}") from None


def write_correspondences(path, object_points, image_points, image_size, names=None) -> None:
    """Write the project's JSON layout atomically."""
    doc = {
        "format": "rig-correspondences", "format_version": 1,
        "image_size": [int(image_size[0]), int(image_size[1])],
        "views": [{"name": (names[i] if names else f"view{i}"),
                   "object_points": np.asarray(X, float).tolist(),
                   "image_points": np.asarray(u, float).tolist()}
                  for i, (X, u) in enumerate(zip(object_points, image_points, strict=True))],
    }
    atomic_write_text(path, json.dumps(doc))
