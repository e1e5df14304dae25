"""Latitude–longitude rectification of a stereo pair: rows are epipolar planes, columns angles.

A pinhole rectified view cannot show 180° and wastes most of its pixels beyond ~120°; the
lat-long view (mrcal's ``LENSMODEL_LATLON`` in ``rectified_system``) keeps a constant angle
per pixel over any field of view a fisheye sees.

Conventions
-----------
- The lat-long frame of each camera is ``R_i X_cam`` (``R1``, ``R2`` = ``T_rect_cam``): axes
  parallel for both cameras, ``x`` along the baseline from the left to the right camera,
  ``z`` forward, ``y`` down.  The right optical centre is at ``(b, 0, 0)`` in the left's.
- A ray ``d`` of that frame (unit) has the column angle ``θ = asin(d_x)`` (azimuth in its
  epipolar plane, 0 straight ahead) and the row angle ``φ = atan2(d_y, d_z)`` (the tilt of
  its epipolar plane about the baseline): ``u = cu + θ / s``, ``v = cv + φ / s``, with ``s``
  the angular scale (radians per pixel), ``(cu, cv)`` the same in both images.
- A point's epipolar plane is the same for both cameras, so its rows are equal; its
  disparity ``u_left − u_right`` is the angle ``θ_l − θ_r`` it subtends over the baseline.

Pure mathematics: no file I/O; the rig-level choice lives in :mod:`rig.stereo.rectify`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from calibration.camera import CameraModel
from calibration.errors import InvalidInputError

#: Camera rays closer than this to the image plane (z of a unit ray) are not projected: the
#: camera models are written in ``X/Z`` and fold back there.
MIN_RAY_Z = 1e-3


def rays_of_latlon_pixels(uv: np.ndarray, scale: float, centre) -> np.ndarray:
    """Unit rays (..., 3) in the lat-long frame of lat-long pixels (..., 2)."""
    uv = np.asarray(uv, dtype=float)
    th = (uv[..., 0] - centre[0]) * scale
    ph = (uv[..., 1] - centre[1]) * scale
    c = np.cos(th)
    return np.stack([np.sin(th), c * np.sin(ph), c * np.cos(ph)], axis=-1)


def latlon_pixels_of_rays(d: np.ndarray, scale: float, centre) -> np.ndarray:
    """Lat-long pixels (..., 2) of rays (..., 3) of the lat-long frame (any length)."""
    d = np.asarray(d, dtype=float)
    n = np.linalg.norm(d, axis=-1)
    th = np.arcsin(np.clip(d[..., 0] / n, -1.0, 1.0))
    ph = np.arctan2(d[..., 1], d[..., 2])
    return np.stack([centre[0] + th / scale, centre[1] + ph / scale], axis=-1)


def latlon_map(cam: CameraModel, R_rect: np.ndarray, size: tuple[int, int], scale: float,
               centre, max_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` tables (map_x, map_y), float32 (h, w), of one camera's lat-long view.

    Parameters
    ----------
    cam : CameraModel
    R_rect : array, shape (3, 3)
        ``T_rect_cam`` of this camera.
    size : (int, int)
        ``(width, height)`` of the lat-long image.
    scale : float
        Radians per pixel.
    centre : (float, float)
        ``(cu, cv)``, the pixel of the ray straight ahead.
    max_angle : float
        Rays further than this from the camera's axis (radians) map outside the image (−1):
        beyond it the lens model folds back or leaves the image.
    """
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    ray = rays_of_latlon_pixels(np.stack([u, v], axis=-1), scale, centre) @ R_rect
    ok = (ray[..., 2] > max(MIN_RAY_Z, np.cos(max_angle)))
    z = np.where(ok, ray[..., 2], 1.0)
    src = cam.project(np.concatenate([ray[..., :2], z[..., None]], axis=-1))
    src = np.where(ok[..., None], src, -1.0)
    return src[..., 0].astype(np.float32), src[..., 1].astype(np.float32)


@dataclass(frozen=True)
class LatLonRectification:
    """A lat-long rectified pair (see the module's conventions).

    Attributes
    ----------
    R1, R2 : array, shape (3, 3)
        ``T_rect_cam`` of the left and the right camera; the baseline along ``+x``.
    baseline : float
        Distance between the optical centres (metres).
    scale : float
        Angular scale, radians per pixel, along rows and columns.
    centre : (float, float)
        ``(cu, cv)`` of both images.
    image_size : (int, int)
        ``(width, height)``.
    fov_deg : (float, float)
        Column and row angle spans of the image (degrees).
    max_angle : (float, float)
        Largest angle from each camera's axis that the tables show (radians): where its lens
        model stops moving outwards (< 90°; the models are written in ``X/Z``).
    map_left, map_right : tuple of 2 arrays, shape (height, width), float32, or None
        ``cv2.remap`` tables; None when not computed.
    """

    R1: np.ndarray
    R2: np.ndarray
    baseline: float
    scale: float
    centre: tuple[float, float]
    image_size: tuple[int, int]
    fov_deg: tuple[float, float]
    max_angle: tuple[float, float]
    map_left: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    map_right: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    model = "latlon"
    #: Rows are epipolar planes whatever the rig's layout.
    vertical = False

    def rectified_pixels(self, cam: CameraModel, which: int, uv: np.ndarray) -> np.ndarray:
        """Lat-long pixels (N, 2) of observed pixels (N, 2) of camera ``which`` (0 left),
        seen less than 90° off its axis (:meth:`CameraModel.rays`)."""
        R = self.R1 if which == 0 else self.R2
        return latlon_pixels_of_rays(cam.rays(uv) @ R.T, self.scale, self.centre)

    def remap(self, image_left: np.ndarray, image_right: np.ndarray,
              interpolation: int = cv2.INTER_LINEAR) -> tuple[np.ndarray, np.ndarray]:
        """Rectify a pair of images with the remap tables (``cv2.remap``)."""
        if self.map_left is None or self.map_right is None:
            raise InvalidInputError(
                "this LatLonRectification was computed without remap tables; compute it "
                "with maps=True")
        return (cv2.remap(image_left, *self.map_left, interpolation),
                cv2.remap(image_right, *self.map_right, interpolation))

    def points_from_disparity(self, uv_left, disparity) -> np.ndarray:
        """Points in the LEFT camera frame (N, 3) of lat-long pixels and their disparities.

        In the epipolar plane the rays leave the two centres at ``θ_l`` and
        ``θ_r = θ_l − s·d``; the law of sines over the baseline gives the range from the
        left centre ``r = b cos θ_r / sin(θ_l − θ_r)``.

        Parameters
        ----------
        uv_left : array, shape (N, 2)
            Lat-long pixels in the left image.
        disparity : array, shape (N,)
            ``u_left − u_right`` (pixels); > 0 in front of the rig.

        Returns
        -------
        X_left : array, shape (N, 3)
            NaN where the disparity is not positive (no intersection in front).
        """
        uv = np.asarray(uv_left, dtype=float).reshape(-1, 2)
        d = np.asarray(disparity, dtype=float).reshape(-1)
        if d.shape[0] != uv.shape[0]:
            raise InvalidInputError(f"uv_left has {uv.shape[0]} rows but disparity "
                                    f"{d.shape[0]} values; give one disparity per pixel")
        ray = rays_of_latlon_pixels(uv, self.scale, self.centre)
        th_l = (uv[:, 0] - self.centre[0]) * self.scale
        angle = d * self.scale
        with np.errstate(divide="ignore", invalid="ignore"):
            rng = self.baseline * np.cos(th_l - angle) / np.sin(angle)
        rng = np.where(angle > 0, rng, np.nan)
        return (ray * rng[:, None]) @ self.R1

    def description(self) -> dict:
        """The ``rectification`` object of ``rig.json`` (JSON-ready values)."""
        return {"model": "latlon", "size": list(self.image_size),
                "fov_deg": [float(v) for v in self.fov_deg],
                "angular_scale_rad_per_px": float(self.scale),
                "centre_px": [float(v) for v in self.centre],
                "R1": self.R1.tolist(), "R2": self.R2.tolist(), "baseline_m": self.baseline,
                "projection": "in the frame X_rect = R_i X_cam: u = cu + asin(x/|X|)/s, "
                              "v = cv + atan2(y, z)/s; rows are epipolar planes; range from "
                              "the left centre b cos(θ_r) / sin(θ_l − θ_r)"}


def latlon_frame(R1: np.ndarray, R2: np.ndarray, centre_right: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Rotations of a rectified pair about its ``z`` axis that put the baseline along ``+x``.

    Parameters
    ----------
    R1, R2 : array, shape (3, 3)
        Bouguet's ``T_rect_cam`` (the baseline along ``±x`` or, for a vertical rig, ``±y``).
    centre_right : array, shape (3,)
        The right optical centre in the left rectified frame.

    Returns
    -------
    R1, R2 : array, shape (3, 3)
    """
    cx, cy = float(centre_right[0]), float(centre_right[1])
    if abs(cx) >= abs(cy):
        Rz = np.eye(3) if cx > 0 else np.diag([-1.0, -1.0, 1.0])
    else:  # a vertical rig: its columns become the lat-long rows (a view turned by 90°)
        Rz = (np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]]) if cy > 0
              else np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]))
    return Rz @ R1, Rz @ R2


__all__ = ["LatLonRectification", "latlon_frame", "latlon_map", "latlon_pixels_of_rays",
           "rays_of_latlon_pixels"]
