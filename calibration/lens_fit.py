"""The parametric lens nearest to a camera: its projection fitted to the camera's rays.

A file format that knows only OpenCV's lenses (its YAML, ROS camera_info) cannot hold a
splined lens (:mod:`calibration.splined`).  What it can hold is the parametric lens whose
projection is closest to the camera's over the image: grid the image, take each pixel's ray
``d = ray(q)`` of the camera, and fit ``(fx, fy, cx, cy, dist)`` of each candidate lens to
minimize ``Σ |π(d) − q|²`` (the skew held at the camera's).  The result says how far the
stand-in is from the camera (RMS and largest pixel error over the grid), so that a reader
of the file knows what it loses.

Conventions as :mod:`calibration.camera`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .camera import CameraModel, intrinsic_names, projection_rows
from .projection_uncertainty import image_grid, valid_rays
from .splined import is_splined

#: The lenses tried, in OpenCV's reach: the 8-coefficient rational and cv2.fisheye.
CANDIDATES = ("rational", "fisheye")


@dataclass
class NearestLens:
    """A parametric stand-in for a camera.

    Attributes
    ----------
    camera : CameraModel
        The fitted parametric camera.
    rms_px, max_px : float
        Its pixel error against the original over the grid's valid pixels.
    n_pixels : int
    errors : dict
        ``lens: rms_px`` of every candidate tried (NaN where its fit failed).
    """

    camera: CameraModel
    rms_px: float
    max_px: float
    n_pixels: int
    errors: dict

    def note(self, of: str) -> str:
        """One line for a file that holds the stand-in instead of ``of``."""
        return (f"nearest {self.camera.lens} lens fitted to the {of} model over the image "
                f"({self.n_pixels} pixels): RMS {self.rms_px:.3f} px, at most "
                f"{self.max_px:.3f} px; the full model is in the JSON file")


def _fit(lens: str, camera: CameraModel, rays: np.ndarray, uv: np.ndarray):
    n = len(intrinsic_names(lens))
    p0 = np.zeros(n)
    p0[:5] = camera.fx, camera.fy, camera.cx, camera.cy, camera.skew
    free = np.arange(n) != 4
    zero = np.zeros((1, 3))

    def residuals(x):
        p = p0.copy()
        p[free] = x
        q = projection_rows(p, zero, zero, rays[None], lens=lens)[0][0]
        return (q - uv.T).reshape(-1)

    def jacobian(x):
        p = p0.copy()
        p[free] = x
        J = projection_rows(p, zero, zero, rays[None], jacobian=True, free=free, lens=lens)[2]
        return J[0, :free.sum()].reshape(free.sum(), -1).T

    sol = least_squares(residuals, p0[free], jac=jacobian, method="lm", xtol=1e-12,
                        ftol=1e-12, max_nfev=2000)
    p = p0.copy()
    p[free] = sol.x
    return CameraModel.from_params(p, camera.image_size, lens)


def nearest_parametric(camera: CameraModel, lenses=CANDIDATES, n_width: int = 48
                       ) -> NearestLens:
    """The candidate lens whose projection is closest to ``camera``'s over its image.

    Parameters
    ----------
    camera : CameraModel
        Any lens; its ``image_size`` must be known.
    lenses : sequence of str
        Parametric lenses to try (:data:`calibration.camera.LENSES`).
    n_width : int
        Grid columns over the image (rows in proportion).

    Returns
    -------
    NearestLens
        The candidate of the smallest RMS pixel error.
    """
    u, v = image_grid(camera.image_size, n_width)
    uv = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    rays, ok = valid_rays(camera, uv)
    rays, uv = rays[ok], uv[ok]
    best, errors = None, {}
    for lens in lenses:
        try:
            cam = _fit(lens, camera, rays, uv)
            e = np.linalg.norm(cam.project(rays) - uv, axis=1)
            rms = float(np.sqrt(np.mean(e * e)))
        except (ValueError, np.linalg.LinAlgError, ArithmeticError):
            errors[lens] = float("nan")
            continue
        errors[lens] = rms if np.isfinite(rms) else float("nan")
        if np.isfinite(rms) and (best is None or rms < best[1]):
            best = (cam, rms, float(e.max()))
    if best is None:
        raise ValueError(f"no parametric lens ({', '.join(lenses)}) fits this camera's rays")
    return NearestLens(best[0], best[1], best[2], int(len(uv)), errors)


def opencv_cameras(*cameras):
    """``(camera, note)`` of each camera as OpenCV's functions and files can take it: itself
    (note None), or for a splined lens the nearest parametric lens fitted to it
    (:func:`nearest_parametric`, one lens for all the cameras: the first's) and a line
    saying so."""
    if not any(is_splined(c.lens) for c in cameras):
        return [(c, None) for c in cameras]
    out, lenses = [], CANDIDATES
    for c in cameras:
        near = nearest_parametric(c, lenses)
        lenses = (near.camera.lens,)
        out.append((near.camera, near.note(c.lens)))
    return out


__all__ = ["CANDIDATES", "NearestLens", "nearest_parametric", "opencv_cameras"]
