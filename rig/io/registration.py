"""``T_base_cam`` (rig-to-robot registration) from configs and files, validated.

Every ``T_base_cam`` that enters the application goes through
:func:`calibration.poses.check_transform`: a scaled, reflected, zero or sheared rotation, or
a projective last row, would put every camera-frame target somewhere else in the robot base
frame — the arm would move, confidently, to the wrong place.

Accepted layouts (a JSON object or a TOML table):

- ``{"T_base_cam": [[…4 numbers…] × 4]}`` — what ``rig demo`` writes to
  ``registration.json`` (``RegistrationResult.to_config``);
- ``{"rotation_vector": [rx, ry, rz], "translation": [x, y, z]}`` (rad, m).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from calibration.errors import InvalidInputError
from calibration.poses import check_transform, rotation_from_rvec, transform_from_rt
from rig.errors import RigFileError
from rig.io import jsontext

#: What to do about a T_base_cam that is not a rigid transform.
FIX = ("T_base_cam must be a rigid transform (rotation with det +1, last row 0 0 0 1, metres); "
       "re-run the registration (rig demo writes registration.json) or fix the file")


def T_base_cam_from_config(cfg: dict, source: str | os.PathLike = "config",
                           key: str = "T_base_cam") -> np.ndarray:
    """``T_base_cam`` (4, 4) from a config mapping, checked to be rigid.

    Parameters
    ----------
    cfg : dict
        ``{key: 4×4 nested list}`` or ``{"rotation_vector": [rx, ry, rz], "translation":
        [x, y, z]}`` (rad, m).
    source : str or path
        The file (or other source) ``cfg`` came from, named in every error.
    key : str
        Name of the 4×4 entry, as the message should show it (e.g. ``"meta.T_base_cam"``
        for a rig file's meta); the mapping itself holds it under ``"T_base_cam"``.

    Returns
    -------
    T_base_cam : ndarray, shape (4, 4)
        Maps camera coordinates into the robot base frame (metres).

    Raises
    ------
    RigFileError
        One line naming ``source`` and the key: missing, not numbers, not rigid (scale,
        reflection, zero rotation, shear, last row), with what to do.
    """
    if not isinstance(cfg, dict):
        raise RigFileError(f"{source}: the registration must be a mapping (JSON object / TOML "
                           f"table), got {type(cfg).__name__}", source)
    try:
        if "T_base_cam" in cfg:
            return check_transform(cfg["T_base_cam"], name=f"{source}: {key}", fix=FIX)
        if "rotation_vector" in cfg and "translation" in cfg:
            return _from_rotation_vector(cfg, source)
    except InvalidInputError as exc:
        raise RigFileError(str(exc), source, key) from None
    raise RigFileError(f"{source}: missing key {key!r} (a 4×4 rigid transform; or "
                       "rotation_vector + translation)", source, key)


def _from_rotation_vector(cfg: dict, source) -> np.ndarray:
    parts = []
    for name in ("rotation_vector", "translation"):
        try:
            v = np.asarray(cfg[name], dtype=float)
        except (TypeError, ValueError):
            v = np.zeros(0)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise RigFileError(f"{source}: {name} must be 3 finite numbers "
                               f"({'rad' if name == 'rotation_vector' else 'm'})", source, name)
        parts.append(v)
    return transform_from_rt(rotation_from_rvec(parts[0]), parts[1])


def load_T_base_cam(path: str | os.PathLike, key: str = "T_base_cam") -> np.ndarray:
    """``T_base_cam`` (4, 4) from a JSON file, checked to be rigid.

    Parameters
    ----------
    path : str or path
        A ``registration.json`` (key ``"T_base_cam"``) or a rig JSON file whose ``meta``
        holds it (``key="meta.T_base_cam"``).
    key : str
        Dotted path of the entry in the document.

    Raises
    ------
    RigFileError
        Unreadable or not JSON, the key missing, or not a rigid transform (one line naming
        the file and the key).
    """
    path = Path(path)
    try:
        doc = jsontext.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RigFileError(f"{path}: cannot read the registration ({exc.strerror})",
                           path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RigFileError(f"{path}: the registration is not valid JSON ({exc})", path) from None
    *parents, leaf = key.split(".")
    for part in parents:
        doc = doc.get(part) if isinstance(doc, dict) else None
    if not isinstance(doc, dict) or leaf not in doc:
        raise RigFileError(f"{path}: missing key {key!r} (a 4×4 rigid transform)", path, key)
    return T_base_cam_from_config({"T_base_cam": doc[leaf]}, path, key)


def save_registration(path: str | os.PathLike, reg, q_visits) -> None:
    """Write a registration (``guidance.RegistrationResult``) to a JSON file, atomically:
    ``T_base_cam`` and ``marker_flange`` (:meth:`RegistrationResult.to_config`), the fit's
    figures (``rms_m``, ``max_residual_m``, ``sigma_*``, ``n_visits``), its ``covariance``
    (9 × 9: rotation rad, translation m, marker m), and the visits it was solved from
    (``residuals_m`` (M, 3), ``q_visits`` (M, 6) rad), from which the covariance can be
    derived again (:func:`guidance.registration.registration_covariance`)."""
    from rig.io.atomic import atomic_write_text
    from rig.io.rigfiles import jsonable

    atomic_write_text(path, json.dumps(jsonable({
        **reg.to_config(), "rms_m": reg.rms, "max_residual_m": reg.max_residual,
        "sigma_rotation_rad": reg.sigma_rotation,
        "sigma_translation_m": reg.sigma_translation, "sigma_marker_m": reg.sigma_marker,
        "n_visits": reg.n_visits, "covariance": reg.covariance, "residuals_m": reg.residuals,
        "q_visits": np.asarray(q_visits, dtype=float)}), indent=2))


__all__ = ["FIX", "T_base_cam_from_config", "load_T_base_cam", "save_registration"]
