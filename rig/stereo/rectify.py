"""Bouguet rectification of a stereo rig, remap tables and the vertical disparity.

Conventions
-----------
- Extrinsics as OpenCV's ``stereoCalibrate``: ``X_right = R @ X_left + T``, i.e. ``(R, T)``
  is ``T_right_left``.  Metres, radians, pixels.
- ``R1, R2`` are ``T_rect_cam`` of each camera; ``P1, P2`` project into the rectified
  images, in the rectified LEFT frame, as ``cv2.stereoRectify`` returns them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from calibration.camera import CameraModel
from calibration.errors import InvalidInputError
from calibration.lenses import distort
from rig.stereo.checks import checked_correspondences
from rig.stereo.triangulate import XY_LIMIT

if TYPE_CHECKING:
    from rig.stereo.rig import StereoRig


@dataclass(frozen=True)
class Rectification:
    """Bouguet rectification of a rig, as ``cv2.stereoRectify`` computes it.

    Attributes
    ----------
    R1, R2 : array, shape (3, 3)
        Rotations ``T_rect_cam`` of the left and right camera into their rectified frames.
    P1, P2 : array, shape (3, 4)
        Projection matrices of the rectified cameras, in the rectified LEFT frame
        (``P2[0, 3] = fx' Tx`` for a horizontal rig, ``P2[1, 3] = fy' Ty`` for a vertical one).
    Q : array, shape (4, 4)
        Disparity-to-depth matrix.
    roi_left, roi_right : tuple of 4 int
        Valid pixel rectangles ``(x, y, w, h)`` in the rectified images.
    image_size : (int, int)
        ``(width, height)`` of the rectified images.
    alpha : float
        The free scaling parameter used (0: only valid pixels, 1: all source pixels).
    map_left, map_right : tuple of 2 arrays, shape (height, width), float32, or None
        ``cv2.remap`` tables (x and y source coordinates of each rectified pixel); None when
        not computed (``maps=False``).
    """

    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    roi_left: tuple[int, int, int, int]
    roi_right: tuple[int, int, int, int]
    image_size: tuple[int, int]
    alpha: float
    map_left: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    map_right: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def vertical(self) -> bool:
        """The rig is vertical (cameras stacked): epipolar lines are image columns."""
        return abs(self.P2[1, 3]) > abs(self.P2[0, 3])

    def remap(self, image_left: np.ndarray, image_right: np.ndarray,
              interpolation: int = cv2.INTER_LINEAR) -> tuple[np.ndarray, np.ndarray]:
        """Rectify a pair of images with the remap tables (``cv2.remap``)."""
        if self.map_left is None or self.map_right is None:
            raise InvalidInputError(
                "this Rectification was computed without remap tables; call "
                "StereoRig.rectify(maps=True)"
            )
        return (cv2.remap(image_left, *self.map_left, interpolation),
                cv2.remap(image_right, *self.map_right, interpolation))


@dataclass(frozen=True)
class VerticalDisparity:
    """Residual disparity across the epipolar lines of rectified correspondences.

    Attributes
    ----------
    dy : array, shape (N,)
        ``y_right − y_left`` of the rectified points (pixels); ``x_right − x_left`` for a
        vertical rig.
    mean_abs, max_abs, rms : float
        Statistics of ``|dy|`` (pixels).
    """

    dy: np.ndarray
    mean_abs: float
    max_abs: float
    rms: float


def rectify(rig: StereoRig, alpha: float = 0.0,
            new_image_size: tuple[int, int] | None = None, zero_disparity: bool = True,
            maps: bool = True) -> Rectification:
    """Bouguet rectification, as ``cv2.stereoRectify`` (which computes it).

    A fisheye pair (both ``lens="fisheye"``) is rectified by ``cv2.fisheye.stereoRectify``
    into pinhole views, with ``alpha`` as its ``balance``.

    Parameters
    ----------
    rig : rig.stereo.rig.StereoRig
        The cameras (both of one ``image_size``) and ``(rig.R, rig.T) = T_right_left``.
    alpha : float
        Free scaling in [0, 1], or −1 for OpenCV's default: 0 keeps only valid pixels,
        1 keeps every source pixel.
    new_image_size : (int, int), optional
        ``(width, height)`` of the rectified images; the cameras' size by default.
    zero_disparity : bool
        ``cv2.CALIB_ZERO_DISPARITY``: same principal point in both rectified images.
    maps : bool
        Also compute the ``cv2.remap`` tables of both cameras.  They come from
        ``cv2.initUndistortRectifyMap`` for cameras without skew; OpenCV ignores the
        skew of ``K`` when distorting, so cameras with skew get tables computed with
        their own model (same layout, float32).

    Returns
    -------
    Rectification
    """
    size = tuple(int(v) for v in rig.left.image_size)
    if size[0] <= 0 or size[1] <= 0:
        raise InvalidInputError(
            "the left camera has no image_size; set CameraModel.image_size=(width, "
            "height) (both cameras must share it) before rectifying"
        )
    if tuple(rig.right.image_size) != size:
        raise InvalidInputError(
            f"the cameras' image sizes differ ({size} and {rig.right.image_size}); "
            "Bouguet rectification as OpenCV implements it needs one size: resize one "
            "camera's images to the other's size (every frame alike) and calibrate again, "
            "or calibrate each camera alone (rig calibrate --images)"
        )
    alpha = float(alpha)
    if not (alpha == -1.0 or 0.0 <= alpha <= 1.0):
        raise InvalidInputError(f"alpha must be in [0, 1] or -1, got {alpha}")
    out_size = size if new_image_size is None else tuple(int(v) for v in new_image_size)
    if out_size[0] <= 0 or out_size[1] <= 0:
        raise InvalidInputError(f"new_image_size must be positive, got {new_image_size}")
    M1, D1 = rig.left.to_opencv()
    M2, D2 = rig.right.to_opencv()
    flags = cv2.CALIB_ZERO_DISPARITY if zero_disparity else 0
    if rig.left.lens == "fisheye" or rig.right.lens == "fisheye":
        if rig.left.lens != rig.right.lens:
            raise InvalidInputError(
                f"the left lens is {rig.left.lens!r} and the right {rig.right.lens!r}; "
                "rectify a fisheye only with a fisheye (calibrate both with one lens)")
        # cv2.fisheye.stereoRectify: rectified pinhole views of the pair; its balance in
        # [0, 1] plays alpha's part, and it reports no valid regions (the whole image)
        R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(
            M1, D1, M2, D2, size, rig.R, rig.T.reshape(3, 1), flags=flags,
            newImageSize=out_size, balance=max(alpha, 0.0), fov_scale=1.0)
        roi1 = roi2 = (0, 0, out_size[0], out_size[1])
    else:
        R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
            M1, D1, M2, D2, size, rig.R, rig.T.reshape(3, 1), flags=flags, alpha=alpha,
            newImageSize=out_size,
        )
    map_l = map_r = None
    if maps:
        map_l = _rectify_map(rig.left, R1, P1, out_size)
        map_r = _rectify_map(rig.right, R2, P2, out_size)
    return Rectification(R1=R1, R2=R2, P1=P1, P2=P2, Q=Q, roi_left=tuple(roi1),
                         roi_right=tuple(roi2), image_size=out_size, alpha=alpha,
                         map_left=map_l, map_right=map_r)


def rectify_points(rig: StereoRig, uv_left, uv_right,
                   rectification: Rectification | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rectified pixels of observed (distorted) pixels.

    Parameters
    ----------
    rig : rig.stereo.rig.StereoRig
    uv_left, uv_right : array, shape (N, 2)
    rectification : Rectification, optional
        ``rectify(rig, alpha=0, maps=False)`` by default.

    Returns
    -------
    uv_left_rect, uv_right_rect : array, shape (N, 2)
    """
    uv_l, uv_r = checked_correspondences(uv_left, uv_right)
    rect = rectification or rectify(rig, alpha=0.0, maps=False)
    return (_rectified_pixels(rig.left, rect.R1, rect.P1, uv_l),
            _rectified_pixels(rig.right, rect.R2, rect.P2, uv_r))


def vertical_disparity(rig: StereoRig, uv_left, uv_right,
                       rectification: Rectification | None = None) -> VerticalDisparity:
    """Disparity across the epipolar lines of rectified correspondences.

    Zero for perfect correspondences and a perfect calibration; its size measures the
    calibration's (or the matching's) error.

    Parameters
    ----------
    rig : rig.stereo.rig.StereoRig
    uv_left, uv_right : array, shape (N, 2)
        Observed (distorted) pixels of the same points.
    rectification : Rectification, optional
        ``rectify(rig, alpha=0, maps=False)`` by default.

    Returns
    -------
    VerticalDisparity
        ``dy`` (N,) = ``y_right − y_left`` after rectification (``x`` for a vertical
        rig) and the mean, max and RMS of ``|dy|`` (pixels).
    """
    rect = rectification or rectify(rig, alpha=0.0, maps=False)
    a, b = rectify_points(rig, uv_left, uv_right, rect)
    axis = 0 if rect.vertical else 1
    dy = b[:, axis] - a[:, axis]
    if dy.size == 0:
        return VerticalDisparity(dy=dy, mean_abs=float("nan"), max_abs=float("nan"),
                                 rms=float("nan"))
    return VerticalDisparity(dy=dy, mean_abs=float(np.mean(np.abs(dy))),
                             max_abs=float(np.max(np.abs(dy))),
                             rms=float(np.sqrt(np.mean(dy**2))))


def _rectified_pixels(cam: CameraModel, R_rect: np.ndarray, P: np.ndarray,
                      uv: np.ndarray) -> np.ndarray:
    """Pixels in a rectified image of observed pixels (N, 2) of ``cam``."""
    xy = cam.undistort_normalized(uv)
    ray = np.column_stack([xy, np.ones(len(xy))]) @ (P[:, :3] @ R_rect).T
    return ray[:, :2] / ray[:, 2:3]


def _rectify_map(cam: CameraModel, R_rect: np.ndarray, P: np.ndarray,
                 size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` tables (map_x, map_y), float32 (h, w), from rectified to source pixels."""
    M, D = cam.to_opencv()
    if cam.skew == 0.0 and cam.lens == "fisheye":
        return cv2.fisheye.initUndistortRectifyMap(M, D, R_rect, P, size, cv2.CV_32FC1)
    if cam.skew == 0.0:
        return cv2.initUndistortRectifyMap(M, D, R_rect, P, size, cv2.CV_32FC1)
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    uv1 = np.stack([u, v, np.ones_like(u)], axis=-1)
    ray = uv1 @ np.linalg.inv(P[:, :3] @ R_rect).T  # rays in the camera frame
    xy = np.clip(ray[..., :2] / ray[..., 2:3], -XY_LIMIT, XY_LIMIT)
    src = cam.pixels_from_distorted(distort(xy, cam.dist, lens=cam.lens))
    src = np.where(ray[..., 2:3] > 0, src, -1.0)  # behind the camera: outside the image
    return src[..., 0].astype(np.float32), src[..., 1].astype(np.float32)


__all__ = ["Rectification", "VerticalDisparity", "rectify", "rectify_points",
           "vertical_disparity"]
