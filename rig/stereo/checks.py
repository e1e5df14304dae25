"""Checks of the point arrays given to the stereo rig: one row per point, finite values.

Each raises :class:`calibration.errors.InvalidInputError` naming the argument and the rows
at fault.
"""

from __future__ import annotations

import numpy as np

from calibration.errors import InvalidInputError


def checked_points(name: str, value, dim: int) -> np.ndarray:
    """``value`` as a float array of shape (N, dim), finite.

    Parameters
    ----------
    name : str
        The argument's name, for the error message.
    value : array_like, shape (N, dim)
    dim : int
        2 for pixels, 3 for points.

    Returns
    -------
    points : array, shape (N, dim)
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise InvalidInputError(
            f"{name} must have shape (N, {dim}), got {arr.shape}; pass one row per point"
        )
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        raise InvalidInputError(
            f"{name} contains NaN or inf in rows {bad[:10].tolist()}; remove those points first"
        )
    return arr


def checked_correspondences(uv_left, uv_right) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of the same N points in the left and the right image, each (N, 2), checked."""
    uv_l = checked_points("uv_left", uv_left, 2)
    uv_r = checked_points("uv_right", uv_right, 2)
    if uv_l.shape != uv_r.shape:
        raise InvalidInputError(
            f"uv_left and uv_right must hold the same number of correspondences, got "
            f"{uv_l.shape[0]} and {uv_r.shape[0]}"
        )
    return uv_l, uv_r


__all__ = ["checked_correspondences", "checked_points"]
