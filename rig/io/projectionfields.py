"""The projection-uncertainty fields of the project's JSON calibration files.

``rig uncertainty`` and ``rig compare`` need more of a calibration than its parameters: the
board poses, the noise σ, the covariance of intrinsics *and* poses, and where the boards
were.  They are written under ``uncertainty.projection`` of ``camera.json``
(:mod:`rig.io.camerafiles`) and of ``rig.json`` (:mod:`rig.io.rigfiles`):

``version``
    :data:`FIELDS_VERSION`.
``sigma_px``
    The corners' noise σ (px per coordinate) of the fit.
``rvecs``, ``tvecs``
    V × 3: the board poses ``T_ref_board`` (the camera's own frame for one camera, the left
    camera's for a rig; board units).
``normal``
    ``names`` (the shared parameters: the free intrinsics, ``left.fx`` … ``rvec.x`` …
    ``T.z`` for a rig, and ``warp.x``, ``warp.y`` of the board warp), ``A`` (m × m),
    ``B`` (V × m × 6), ``C`` (V × 6 × 6): JᵀJ of the
    refinement at the optimum for unit noise by blocks, so that ``σ² (JᵀJ)⁻¹`` is the
    covariance of every parameter, poses included, cross terms included
    (:mod:`calibration.projection_uncertainty`).  Normal blocks rather than the covariance:
    their size grows with V, not V².
``noise`` (optional)
    ``A``, ``B``, ``C`` of the shapes of ``normal``'s: ``Σ_v J_vᵀ Σ_v J_v`` of the corners'
    own noise (per-view levels, correlated neighbours; :mod:`calibration.noise_model`, px²),
    so that the covariance is the sandwich ``H⁻¹ M H⁻¹``; without it (files written before
    it) ``σ² (JᵀJ)⁻¹``.
``board_extent``
    Per view the convex hull of the board points it saw (board frame, K_i × 2): with the
    poses, where the views cover the image.

Files written before these fields load as before; :func:`camera_covariance_from_doc` says
to calibrate again.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from calibration.camera import CameraModel, intrinsic_names
from calibration.errors import CalibrationError
from calibration.poses import rvec_from_rotation
from calibration.projection_uncertainty import CameraCovariance, covariance_from_names
from rig.errors import RigFileError

#: ``uncertainty.projection.version`` written.
FIELDS_VERSION = 1
#: Where the fields live in a calibration JSON.
FIELDS_KEY = "projection"


def board_extent(points) -> np.ndarray:
    """Convex hull (K, 2) of one view's board points (N, 2 or 3), counter-clockwise; the
    points themselves when they are collinear or too few for a hull."""
    xy = np.asarray(points, float)[:, :2]
    try:
        return xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):
        return xy


def _fields(sigma, rvecs, tvecs, names, blocks, board_points, meat=None) -> dict:
    A, B, C = blocks
    if len(board_points) != len(rvecs):
        raise ValueError(f"{len(board_points)} views of board points for {len(rvecs)} poses")
    out = {"version": FIELDS_VERSION, "sigma_px": float(sigma),
           "rvecs": np.asarray(rvecs, float), "tvecs": np.asarray(tvecs, float),
           "normal": {"names": list(names), "A": np.asarray(A), "B": np.asarray(B),
                      "C": np.asarray(C)},
           "board_extent": [board_extent(X) for X in board_points]}
    if meat is not None:
        out["noise"] = dict(zip("ABC", (np.asarray(b) for b in meat), strict=True))
    return out


def camera_projection_fields(result, board_points) -> dict:
    """The fields of one camera's :class:`calibration.CalibrationResult`.

    Parameters
    ----------
    result : CalibrationResult
        With ``normal_blocks``.
    board_points : list of arrays, shape (N_i, 3)
        The board points of each view, in the order of ``result.rvecs``.
    """
    return _fields(result.sigma, result.rvecs, result.tvecs,
                   getattr(result, "shared_names", result.free_names), result.normal_blocks,
                   board_points, getattr(result, "meat_blocks", None))


def stereo_projection_fields(stereo, board_points) -> dict:
    """The fields of a :class:`calibration.StereoCalibrationResult` (poses ``T_left_board``).

    The caller (``rig.pipeline.calibrate_rig``) puts them into the rig's uncertainty:
    ``uncertainty={**uncertainty_dict(stereo), "projection": stereo_projection_fields(
    stereo, [v.object_points for v in det.views])}``.
    """
    return _fields(stereo.sigma, stereo.rvecs, stereo.tvecs, stereo.covariance_names,
                   stereo.normal_blocks, board_points, getattr(stereo, "meat_blocks", None))


def _array(d: dict, key, path: Path, shape: tuple, within: str = "") -> np.ndarray:
    """``d[key]`` as a finite float array of ``shape`` (−1: any length), or a RigFileError
    naming ``uncertainty.projection.<within><key>``."""
    where = f"uncertainty.{FIELDS_KEY}.{within}" + (key if isinstance(key, str) else f"[{key}]")
    try:
        a = np.asarray(d[key], dtype=float)
    except (KeyError, IndexError):
        raise RigFileError(f"{path}: missing key {where!r}; calibrate again to write it",
                           path, where) from None
    except (TypeError, ValueError):
        raise RigFileError(f"{path}: {where} must be an array of numbers", path, where) from None
    ok = a.ndim == len(shape) and all(s < 0 or n == s for n, s in zip(a.shape, shape,
                                                                      strict=True))
    if not ok or not np.all(np.isfinite(a)):
        want = " × ".join("n" if s < 0 else str(s) for s in shape)
        raise RigFileError(f"{path}: {where} must be finite numbers of shape {want}, got "
                           f"shape {a.shape}; the file is damaged: calibrate again", path, where)
    return a


def projection_fields(doc: dict, path) -> dict:
    """The fields of a calibration JSON document, checked.

    Returns
    -------
    fields : dict
        ``sigma_px`` (float), ``rvecs``, ``tvecs`` (V, 3), ``names`` (list), ``normal``
        (A, B, C), ``noise`` ((A, B, C) or None) and ``board_extent`` (list of (K_i, 2)).

    Raises
    ------
    RigFileError
        The file has no such fields (written before them: calibrate again), a newer
        version of them, or a damaged entry (named).
    """
    path = Path(path)
    unc = doc.get("uncertainty") if isinstance(doc, dict) else None
    f = unc.get(FIELDS_KEY) if isinstance(unc, dict) else None
    if not isinstance(f, dict):
        raise RigFileError(
            f"{path} carries no board poses and covariance (uncertainty.{FIELDS_KEY}): it "
            "was written by an older version; calibrate again (rig calibrate --out "
            f"{path.name}) to write them", path, f"uncertainty.{FIELDS_KEY}")
    version = f.get("version")
    if not isinstance(version, int) or not 1 <= version <= FIELDS_VERSION:
        raise RigFileError(f"{path}: uncertainty.{FIELDS_KEY}.version {version!r} is not one "
                           f"this version reads (1 … {FIELDS_VERSION}); upgrade the package",
                           path, f"uncertainty.{FIELDS_KEY}.version")
    rvecs = _array(f, "rvecs", path, (-1, 3))
    V = len(rvecs)
    normal = f.get("normal") if isinstance(f.get("normal"), dict) else {}
    names = normal.get("names")
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise RigFileError(f"{path}: uncertainty.{FIELDS_KEY}.normal.names must be a list of "
                           "parameter names; calibrate again", path,
                           f"uncertainty.{FIELDS_KEY}.normal.names")
    m = len(names)
    shapes = (("A", (m, m)), ("B", (V, m, 6)), ("C", (V, 6, 6)))
    blocks = tuple(_array(normal, k, path, s, "normal.") for k, s in shapes)
    noise = f.get("noise")
    if noise is not None and not isinstance(noise, dict):
        raise RigFileError(f"{path}: uncertainty.{FIELDS_KEY}.noise must hold A, B, C; "
                           "calibrate again", path, f"uncertainty.{FIELDS_KEY}.noise")
    meat = None if noise is None else tuple(_array(noise, k, path, s, "noise.")
                                            for k, s in shapes)
    extent = f.get("board_extent")
    if not (isinstance(extent, list) and len(extent) == V):
        raise RigFileError(f"{path}: uncertainty.{FIELDS_KEY}.board_extent must hold one "
                           f"polygon per view ({V}); calibrate again", path,
                           f"uncertainty.{FIELDS_KEY}.board_extent")
    sigma = f.get("sigma_px")
    if not (isinstance(sigma, (int, float)) and np.isfinite(sigma) and sigma >= 0):
        raise RigFileError(f"{path}: uncertainty.{FIELDS_KEY}.sigma_px must be a noise level "
                           f"≥ 0 px, got {sigma!r}", path, f"uncertainty.{FIELDS_KEY}.sigma_px")
    return {"sigma_px": float(sigma), "rvecs": rvecs, "tvecs": _array(f, "tvecs", path, (V, 3)),
            "names": names, "normal": blocks, "noise": meat,
            "board_extent": [_array(extent, i, path, (-1, 2), "board_extent")
                             for i in range(V)]}


def camera_covariance_from_doc(doc: dict, path, camera: CameraModel, side: str | None = None
                               ) -> tuple[CameraCovariance, list]:
    """One camera's :class:`CameraCovariance` and its views' board extents from a file.

    Parameters
    ----------
    doc : dict
        The JSON document (``camera.json`` or ``rig.json``).
    camera : CameraModel
        The camera it describes (for a rig: ``rig.left`` or ``rig.right``).
    side : {None, "left", "right"}
        None for a camera file.
    """
    f = projection_fields(doc, path)
    names = f["names"]
    prefix = "" if side is None else side + "."
    unknown = [n for n in names if n.split(".")[-1] not in intrinsic_names(camera.lens)
               and n.split(".")[0] not in ("rvec", "T", "warp")]
    if unknown:
        raise RigFileError(f"{path}: uncertainty.{FIELDS_KEY}.normal.names has {unknown[0]!r}, "
                           f"not a parameter of lens {camera.lens!r}; calibrate again", path,
                           f"uncertainty.{FIELDS_KEY}.normal.names")
    if not any(n.startswith(prefix) for n in names):
        raise RigFileError(f"{path}: uncertainty.{FIELDS_KEY} does not describe the "
                           f"{side or 'one'} camera; give the file the camera belongs to", path,
                           f"uncertainty.{FIELDS_KEY}.normal.names")
    rvec = T = None
    if side == "right":  # its extrinsics T_right_left (R, T checked by the rig's loader)
        rvec = rvec_from_rotation(np.asarray(doc["R"], float))
        T = np.asarray(doc["T"], float)
    try:
        cc = covariance_from_names(camera, f["rvecs"], f["tvecs"], f["normal"], f["sigma_px"],
                                   names, side, rvec, T, meat=f["noise"])
    except (CalibrationError, ValueError) as exc:
        raise RigFileError(f"{path}: uncertainty.{FIELDS_KEY}: {exc}; calibrate again", path,
                           f"uncertainty.{FIELDS_KEY}") from exc
    return cc, f["board_extent"]


__all__ = ["FIELDS_KEY", "FIELDS_VERSION", "board_extent", "camera_covariance_from_doc",
           "camera_projection_fields", "projection_fields", "stereo_projection_fields"]
