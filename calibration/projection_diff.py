"""Projection difference of two calibrations of one camera (mrcal's ``projection_diff``).

Two calibrations may place the camera frame differently (each fixes it through its own
boards), so their parameters cannot be compared one by one; their projections can, once
the best-fitting transform between the two frames is taken out:

1. grid the image, unproject each pixel ``q`` with camera A to a point at distance ``D``
   (``p_A = D · ray_A(q)``), or to its direction at ``D = inf``;
2. fit ``T_B_A`` — a rotation at infinity (a translation does not move a direction), the
   full rigid transform at a finite distance, as mrcal does — that minimizes
   ``Σ |π_B(T_B_A p_A) − q|²`` over the pixels of a mask (the region both calibrations'
   views cover: outside it neither is measured and the fit would follow their
   extrapolations);
3. the map is ``|π_B(T_B_A p_A) − q|`` (px) after the fit, over the whole grid (NaN
   where A's ray does not project back to its pixel within
   :data:`calibration.projection_uncertainty.ROUND_TRIP_PX`, or B cannot project it).

mrcal fits the transform on the rays' angles; here it is fitted on the pixels, the
quantity the map shows (the two agree to first order for small differences).

The cameras are anything with ``project(X_cam)`` and ``rays(uv)``
(:class:`calibration.camera.CameraModel`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .errors import InvalidInputError
from .poses import rotation_from_rvec
from .projection_uncertainty import valid_rays


@dataclass
class ProjectionDiff:
    """Outcome of :func:`projection_diff`.

    Attributes
    ----------
    diff : array, shape (N,)
        ``|q_B − q|`` (px) after the fit; NaN where a camera cannot map the pixel.
    uv : array, shape (N, 2)
        The query pixels (of camera A).
    uv_b : array, shape (N, 2)
        Where B projects A's point after the fit.
    rvec, tvec : array, shape (3,)
        The fitted ``T_B_A`` (``tvec`` 0 at infinity; board units).
    distance : float
    fit_mask : bool array, shape (N,)
        The pixels the fit used.
    """

    diff: np.ndarray
    uv: np.ndarray
    uv_b: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    distance: float
    fit_mask: np.ndarray


def _points_a(cam_a, uv: np.ndarray, distance: float):
    rays, ok = valid_rays(cam_a, uv)
    return (rays if np.isinf(distance) else rays * distance), ok


def _project_b(cam_b, p_a: np.ndarray, x: np.ndarray, w: float) -> np.ndarray:
    """B's pixels (N, 2) of A's points through ``T_B_A = (x[:3], x[3:])``; NaN behind B."""
    t = x[3:6] if len(x) > 3 else np.zeros(3)
    p_b = p_a @ rotation_from_rvec(x[:3]).T + w * t
    out = np.full((len(p_b), 2), np.nan)
    front = p_b[:, 2] > 1e-9
    if front.any():
        out[front] = cam_b.project(p_b[front])
    return out


def projection_diff(cam_a, cam_b, uv, distance: float | None = None, mask=None
                    ) -> ProjectionDiff:
    """The projection difference of two calibrations of one camera, after the best fit.

    Parameters
    ----------
    cam_a, cam_b : CameraModel
        The two calibrations (the grid is A's pixels).
    uv : array, shape (N, 2)
        Pixels of A (e.g. :func:`calibration.projection_uncertainty.image_grid`).
    distance : float, optional
        Euclidean distance of the points from the camera (board units); None or ``inf``:
        at infinity (a rotation is fitted), else a rigid transform.
    mask : bool array, shape (N,), optional
        The pixels the fit uses (default all): the region both calibrations' views cover.

    Returns
    -------
    ProjectionDiff

    Raises
    ------
    InvalidInputError
        A non-positive distance, a mask of the wrong shape, or too few pixels to fit.
    """
    uv = np.asarray(uv, float).reshape(-1, 2)
    distance = np.inf if distance is None else float(distance)
    if not distance > 0:
        raise InvalidInputError(f"distance must be > 0 (board units) or None for infinity, "
                                f"got {distance}")
    fit = np.ones(len(uv), bool) if mask is None else np.asarray(mask, bool).reshape(-1)
    if fit.shape != (len(uv),):
        raise InvalidInputError(f"mask must have one entry per pixel ({len(uv)}), got "
                                f"{fit.shape}")
    p_a, ok = _points_a(cam_a, uv, distance)
    w = 0.0 if np.isinf(distance) else 1.0
    x0 = np.zeros(3 if w == 0.0 else 6)
    valid = ok & np.all(np.isfinite(_project_b(cam_b, p_a, x0, w)), axis=1)
    fit &= valid
    if fit.sum() < len(x0):
        raise InvalidInputError(
            f"only {int(fit.sum())} pixels to fit the transform between the two calibrations "
            "(the region both cover, where both lenses map): they share no view of the image")
    P, Q = p_a[fit], uv[fit]

    def residuals(x):
        return np.nan_to_num((_project_b(cam_b, P, x, w) - Q).ravel(), nan=1e6)

    # x_scale: radians and board units of a point at the given distance
    scale = np.r_[np.full(3, 1e-3), np.full(len(x0) - 3, 1e-3 * min(distance, 1e12))]
    sol = least_squares(residuals, x0, method="lm", x_scale=scale, xtol=1e-14, ftol=1e-14)
    uv_b = _project_b(cam_b, p_a, sol.x, w)
    diff = np.linalg.norm(uv_b - uv, axis=1)
    diff[~valid] = np.nan
    return ProjectionDiff(diff=diff, uv=uv, uv_b=uv_b, rvec=sol.x[:3].copy(),
                          tvec=sol.x[3:6].copy() if w else np.zeros(3), distance=distance,
                          fit_mask=fit)


__all__ = ["ProjectionDiff", "projection_diff"]
