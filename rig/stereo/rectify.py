"""Rectification of a stereo rig (Bouguet's rotations; a pinhole or a lat-long view of
chosen focal length and field of view), remap tables and the vertical disparity.

Two families:

- :func:`rectify` is OpenCV's (``cv2.stereoRectify`` / ``cv2.fisheye.stereoRectify`` with
  its ``alpha`` / ``balance``).  On a strong fisheye its defaults collapse the view to a
  focal length of a thousandth of a pixel.
- :func:`chosen_rectification` is the one ``rig calibrate`` writes: the same rotations, a
  focal length and field of view that are chosen (:class:`RectificationChoice`) — a pinhole
  keeping the original focal length at the centre up to :data:`PINHOLE_MAX_AUTO_FOV_DEG`, a
  lat-long view (:mod:`rig.stereo.rectify_latlon`) beyond.  The pinhole of OpenCV's files is
  :func:`file_rectification`.

Conventions
-----------
- Extrinsics as OpenCV's ``stereoCalibrate``: ``X_right = R @ X_left + T``, i.e. ``(R, T)``
  is ``T_right_left``.  Metres, radians, pixels.
- ``R1, R2`` are ``T_rect_cam`` of each camera; ``P1, P2`` project into the rectified
  images, in the rectified LEFT frame, as ``cv2.stereoRectify`` returns them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

from calibration.camera import CameraModel
from calibration.errors import InvalidInputError
from calibration.lens_fit import opencv_cameras
from calibration.lenses import distort
from calibration.splined import is_splined
from rig.stereo.checks import checked_correspondences
from rig.stereo.rectify_latlon import LatLonRectification, latlon_frame, latlon_map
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
        The free scaling parameter used (0: only valid pixels, 1: all source pixels); NaN
        for a chosen rectification (:func:`pinhole_rectification`).
    map_left, map_right : tuple of 2 arrays, shape (height, width), float32, or None
        ``cv2.remap`` tables (x and y source coordinates of each rectified pixel); None when
        not computed (``maps=False``).
    fov_deg : (float, float) or None
        Horizontal and vertical field of view of a chosen rectification (degrees).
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
    fov_deg: tuple[float, float] | None = None

    model = "pinhole"

    @property
    def vertical(self) -> bool:
        """The rig is vertical (cameras stacked): epipolar lines are image columns."""
        return abs(self.P2[1, 3]) > abs(self.P2[0, 3])

    def rectified_pixels(self, cam: CameraModel, which: int, uv: np.ndarray) -> np.ndarray:
        """Rectified pixels (N, 2) of observed pixels (N, 2) of camera ``which`` (0 left)."""
        if which == 0:
            return _rectified_pixels(cam, self.R1, self.P1, uv)
        return _rectified_pixels(cam, self.R2, self.P2, uv)

    def description(self) -> dict:
        """The ``rectification`` object of ``rig.json`` (JSON-ready values)."""
        fov = None if self.fov_deg is None else [float(v) for v in self.fov_deg]
        return {"model": "pinhole", "size": list(self.image_size), "fov_deg": fov,
                "focal_px": float(self.P1[0, 0]),
                "centre_px": [float(self.P1[0, 2]), float(self.P1[1, 2])],
                "R1": self.R1.tolist(), "R2": self.R2.tolist(), "P1": self.P1.tolist(),
                "P2": self.P2.tolist()}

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
    # a splined lens: OpenCV's geometry from its nearest parametric stand-in (the maps
    # below are the lens's own)
    (left, _), (right, _) = opencv_cameras(rig.left, rig.right)
    M1, D1 = left.to_opencv()
    M2, D2 = right.to_opencv()
    flags = cv2.CALIB_ZERO_DISPARITY if zero_disparity else 0
    if left.lens == "fisheye" or right.lens == "fisheye":
        if left.lens != right.lens:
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
                   rectification: Rectification | LatLonRectification | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Rectified pixels of observed (distorted) pixels.

    Parameters
    ----------
    rig : rig.stereo.rig.StereoRig
    uv_left, uv_right : array, shape (N, 2)
    rectification : Rectification or LatLonRectification, optional
        ``rectify(rig, alpha=0, maps=False)`` by default.

    Returns
    -------
    uv_left_rect, uv_right_rect : array, shape (N, 2)
    """
    uv_l, uv_r = checked_correspondences(uv_left, uv_right)
    rect = rectification or rectify(rig, alpha=0.0, maps=False)
    return rect.rectified_pixels(rig.left, 0, uv_l), rect.rectified_pixels(rig.right, 1, uv_r)


def vertical_disparity(rig: StereoRig, uv_left, uv_right,
                       rectification: Rectification | LatLonRectification | None = None
                       ) -> VerticalDisparity:
    """Disparity across the epipolar lines of rectified correspondences.

    Zero for perfect correspondences and a perfect calibration; its size measures the
    calibration's (or the matching's) error.

    Parameters
    ----------
    rig : rig.stereo.rig.StereoRig
    uv_left, uv_right : array, shape (N, 2)
        Observed (distorted) pixels of the same points.
    rectification : Rectification or LatLonRectification, optional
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


# --------------------------------------------------------------------------------------
# Chosen rectifications: a focal length and a field of view that are chosen
# --------------------------------------------------------------------------------------

#: ``RectificationChoice(model="auto")`` takes a pinhole up to this field of view and a
#: lat-long view beyond it: a wider pinhole spends most of its pixels on the edges.
PINHOLE_MAX_AUTO_FOV_DEG = 120.0
#: The rectification models.
RECTIFICATION_MODELS = ("auto", "pinhole", "latlon")
#: A board must keep this share of its span in the rectified images for the vertical
#: disparity of its corners to be reported (a collapsed view puts every corner on one pixel).
MIN_BOARD_SCALE = 1.0 / 3.0
#: Slack (degrees) on the lens coverage when a field of view is checked against it.
_FOV_SLACK_DEG = 0.5


@dataclass(frozen=True)
class RectificationChoice:
    """What a user asks of a rectification (``rig calibrate --rectification --rectify-fov
    --rectify-size``).

    Attributes
    ----------
    model : {"auto", "pinhole", "latlon"}
        ``auto``: pinhole when the field of view (asked, or else the one the lens covers) is
        at most :data:`PINHOLE_MAX_AUTO_FOV_DEG`, lat-long beyond.
    fov_deg : float, optional
        Horizontal field of view (degrees, along the baseline); default the lens's, a pinhole
        capped at :data:`PINHOLE_MAX_AUTO_FOV_DEG`.
    size : (int, int), optional
        ``(width, height)`` of the rectified images; default from the field of view at the
        original focal length (the original angular scale at the centre).
    """

    model: str = "auto"
    fov_deg: float | None = None
    size: tuple[int, int] | None = None

    def __post_init__(self):
        if self.model not in RECTIFICATION_MODELS:
            raise InvalidInputError(f"rectification model {self.model!r} is not one of "
                                    f"{RECTIFICATION_MODELS} (--rectification)")
        if self.fov_deg is not None and not (0.0 < float(self.fov_deg) <= 180.0):
            raise InvalidInputError(f"--rectify-fov {self.fov_deg}: give a field of view in "
                                    "degrees, above 0 and at most 180 (lat-long)")
        if self.model == "pinhole" and self.fov_deg is not None:
            _checked_fov(float(self.fov_deg), 180.0, "pinhole", "--rectify-fov")
        if self.size is not None and (len(self.size) != 2 or min(self.size) < 2):
            raise InvalidInputError(f"--rectify-size {self.size}: give WIDTHxHEIGHT, at least "
                                    "2 pixels each")

    def to_dict(self) -> dict:
        return {"model": self.model, "fov_deg": self.fov_deg,
                "size": None if self.size is None else [int(v) for v in self.size]}

    @classmethod
    def from_dict(cls, d: dict) -> RectificationChoice:
        size = d.get("size")
        return cls(model=d.get("model", "auto"), fov_deg=d.get("fov_deg"),
                   size=None if size is None else (int(size[0]), int(size[1])))


def rectified_rotations(rig: StereoRig) -> tuple[np.ndarray, np.ndarray]:
    """Bouguet's ``R1, R2`` (``T_rect_cam``), as ``cv2.stereoRectify`` computes them.

    They depend on ``(R, T)`` alone (half the rotation to each camera, then the baseline
    onto ``x``, or ``y`` for a vertical rig), so any lens shares them.
    """
    K = np.eye(3)
    R1, R2 = cv2.stereoRectify(K, np.zeros(5), K, np.zeros(5), (2, 2), rig.R,
                               rig.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY)[:2]
    return R1, R2


def _sizes(rig: StereoRig) -> tuple[tuple[int, int], tuple[int, int]]:
    sizes = tuple(tuple(int(v) for v in c.image_size) for c in (rig.left, rig.right))
    for name, s in zip(("left", "right"), sizes, strict=True):
        if s[0] <= 0 or s[1] <= 0:
            raise InvalidInputError(
                f"the {name} camera has no image_size; set CameraModel.image_size=(width, "
                "height) before rectifying")
    return sizes


def _max_angle(cam: CameraModel, R_rect: np.ndarray, direction: np.ndarray) -> float:
    """Largest angle (radians, < 90°) from the rectified axis along ``direction`` (a unit
    vector ⟂ z of the rectified frame) up to which ``cam`` sees every ray inside its image,
    its projection moving outwards (a polynomial lens folds back beyond some angle)."""
    a = np.radians(np.arange(0.0, 90.0, 0.05))
    d = np.outer(np.sin(a), direction) + np.outer(np.cos(a), [0.0, 0.0, 1.0])
    X = d @ R_rect  # rays in the camera frame (R_rectᵀ d)
    ok = X[:, 2] > np.cos(np.radians(89.95))
    uv = cam.project(np.where(ok[:, None], X, [0.0, 0.0, 1.0]))
    w, h = cam.image_size
    ok &= (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    ok[1:] &= np.diff(np.linalg.norm(uv - uv[0], axis=1)) > 0
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return float(a[-1])
    return float(a[bad[0] - 1]) if bad[0] > 0 else 0.0


def lens_coverage_deg(rig: StereoRig, R1: np.ndarray, R2: np.ndarray) -> tuple[float, float]:
    """Horizontal and vertical fields of view (degrees) that both cameras fill, centred on
    the rectified axis: twice the smallest angle over both cameras and both sides."""
    out = []
    for axis in (np.array([1.0, 0, 0]), np.array([0.0, 1, 0])):
        out.append(2.0 * np.degrees(min(_max_angle(cam, R, s * axis)
                                        for cam, R in ((rig.left, R1), (rig.right, R2))
                                        for s in (1.0, -1.0))))
    return out[0], out[1]


def _common_coverage(rig: StereoRig, R1: np.ndarray, R2: np.ndarray) -> tuple[float, float]:
    """:func:`lens_coverage_deg`, refused when the cameras share (almost) no view there."""
    cover_h, cover_v = lens_coverage_deg(rig, R1, R2)
    if min(cover_h, cover_v) < 1.0:
        raise InvalidInputError(
            f"the two cameras share no view around the rectified axis (horizontal "
            f"{cover_h:.1f}°, vertical {cover_v:.1f}°), so no rectification can be drawn; "
            "check the calibration's R, T and principal points")
    return cover_h, cover_v


def _original_focal(rig: StereoRig) -> float:
    """The cameras' mean focal length (px): the rectified scale at the centre by default."""
    return float(np.mean([rig.left.fx, rig.left.fy, rig.right.fx, rig.right.fy]))


def _checked_fov(fov: float, cover: float, model: str, what: str) -> float:
    if model == "pinhole" and fov >= 180.0:
        raise InvalidInputError(
            f"{what} {fov:g}°: a pinhole rectification cannot show 180° or more; ask "
            "--rectification latlon, or a smaller --rectify-fov")
    if model == "latlon" and fov > 180.0:
        raise InvalidInputError(f"{what} {fov:g}°: a lat-long rectification spans at most "
                                "180° along the baseline; ask a smaller --rectify-fov")
    if fov > cover + _FOV_SLACK_DEG:
        raise InvalidInputError(
            f"{what} {fov:g}°: the calibrated lenses fill only {cover:.1f}° around the "
            "rectified axis; ask at most that (--rectify-fov), or a smaller --rectify-size")
    return fov


def pinhole_rectification(rig: StereoRig, fov_deg: float | None = None,
                          size: tuple[int, int] | None = None, maps: bool = True
                          ) -> Rectification:
    """A pinhole rectification of chosen focal length and field of view, for any lens.

    Bouguet's rotations (:func:`rectified_rotations`); the rectified focal length is the
    cameras' mean focal length (the original scale at the centre) unless both ``fov_deg``
    and ``size`` are given (then ``f = w / 2 / tan(fov / 2)``); the principal point is the
    image centre, the same in both images (zero disparity at infinity).

    Parameters
    ----------
    rig : rig.stereo.rig.StereoRig
    fov_deg : float, optional
        Horizontal field of view (degrees); default what the lenses fill, at most
        :data:`PINHOLE_MAX_AUTO_FOV_DEG`.
    size : (int, int), optional
        ``(width, height)``; default from the field of view, with the left image's aspect
        (its height limited to what the lenses fill).
    maps : bool
        Also the ``cv2.remap`` tables (``cv2.initUndistortRectifyMap`` /
        ``cv2.fisheye.initUndistortRectifyMap``).

    Returns
    -------
    Rectification
        ``R1 R2 P1 P2 Q`` as ``cv2.stereoRectify`` lays them out.

    Raises
    ------
    InvalidInputError
        A field of view of 180° or more, or wider than the lenses fill (named as
        ``--rectify-fov`` / ``--rectify-size``).
    """
    (w0, h0), _ = _sizes(rig)
    R1, R2 = rectified_rotations(rig)
    cover_h, cover_v = _common_coverage(rig, R1, R2)
    f = _original_focal(rig)
    if size is None:
        fov = min(cover_h, PINHOLE_MAX_AUTO_FOV_DEG) if fov_deg is None else float(fov_deg)
        _checked_fov(fov, cover_h, "pinhole", "--rectify-fov")
        w = int(round(2.0 * f * np.tan(np.radians(fov) / 2.0)))
        h_cover = 2.0 * f * np.tan(np.radians(min(cover_v, 179.0)) / 2.0)
        h = int(round(min(w * h0 / w0, h_cover)))
    else:
        w, h = (int(v) for v in size)
        if fov_deg is not None:
            f = w / 2.0 / np.tan(np.radians(_checked_fov(float(fov_deg), cover_h, "pinhole",
                                                         "--rectify-fov")) / 2.0)
        _checked_fov(2.0 * np.degrees(np.arctan(w / 2.0 / f)), cover_h, "pinhole",
                     f"--rectify-size {w}x{h}: a field of view of")
    fov = (2.0 * np.degrees(np.arctan(w / 2.0 / f)), 2.0 * np.degrees(np.arctan(h / 2.0 / f)))
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    P1 = np.array([[f, 0.0, cx, 0.0], [0.0, f, cy, 0.0], [0.0, 0.0, 1.0, 0.0]])
    P2 = P1.copy()
    t = R2 @ rig.T  # the right camera's translation in the rectified frame
    Q = np.array([[1.0, 0, 0, -cx], [0, 1.0, 0, -cy], [0, 0, 0, f], [0, 0, 0, 0]])
    axis = 1 if abs(t[1]) > abs(t[0]) else 0  # a vertical rig: the baseline along y
    P2[axis, 3] = f * t[axis]
    Q[3, 2] = -1.0 / t[axis]
    out = (w, h)
    map_l = _rectify_map(rig.left, R1, P1, out) if maps else None
    map_r = _rectify_map(rig.right, R2, P2, out) if maps else None
    return Rectification(R1=R1, R2=R2, P1=P1, P2=P2, Q=Q, roi_left=(0, 0, w, h),
                         roi_right=(0, 0, w, h), image_size=out, alpha=float("nan"),
                         map_left=map_l, map_right=map_r, fov_deg=fov)


def latlon_rectification(rig: StereoRig, fov_deg: float | None = None,
                         size: tuple[int, int] | None = None, maps: bool = True
                         ) -> LatLonRectification:
    """A latitude–longitude rectification (:mod:`rig.stereo.rectify_latlon`) of any rig.

    The angular scale is one over the cameras' mean focal length (the original scale at
    the centre) unless both ``fov_deg`` and ``size`` are given (then ``fov / width``).

    Parameters
    ----------
    rig : rig.stereo.rig.StereoRig
    fov_deg : float, optional
        Column-angle span (degrees, along the baseline, ≤ 180); default what the lenses fill.
    size : (int, int), optional
        ``(width, height)``; default from the fields of view the lenses fill.
    maps : bool
        Also the ``cv2.remap`` tables.

    Returns
    -------
    LatLonRectification
    """
    _sizes(rig)
    R1, R2 = rectified_rotations(rig)
    R1, R2 = latlon_frame(R1, R2, R1 @ (-rig.R.T @ rig.T))
    cover_h, cover_v = _common_coverage(rig, R1, R2)
    scale = 1.0 / _original_focal(rig)
    if size is None:
        fov = min(cover_h, 180.0) if fov_deg is None else float(fov_deg)
        _checked_fov(fov, cover_h, "latlon", "--rectify-fov")
        w = int(round(np.radians(fov) / scale))
        h = int(round(np.radians(min(cover_v, 180.0)) / scale))
    else:
        w, h = (int(v) for v in size)
        if fov_deg is not None:
            scale = np.radians(_checked_fov(float(fov_deg), cover_h, "latlon",
                                            "--rectify-fov")) / w
        _checked_fov(np.degrees(w * scale), cover_h, "latlon",
                     f"--rectify-size {w}x{h}: a field of view of")
    centre = ((w - 1) / 2.0, (h - 1) / 2.0)
    max_angle = tuple(_fold_angle(cam) for cam in (rig.left, rig.right))
    rect = LatLonRectification(R1=R1, R2=R2, baseline=rig.baseline, scale=float(scale),
                               centre=centre, image_size=(w, h),
                               fov_deg=(float(np.degrees(w * scale)),
                                        float(np.degrees(h * scale))),
                               max_angle=max_angle)
    if not maps:
        return rect
    return replace(rect, map_left=latlon_map(rig.left, R1, (w, h), scale, centre, max_angle[0]),
                   map_right=latlon_map(rig.right, R2, (w, h), scale, centre, max_angle[1]))


def _fold_angle(cam: CameraModel) -> float:
    """The angle from the camera's axis (radians, < 90°) up to which its projection moves
    outwards along ``x``: beyond it a polynomial lens folds back into the image."""
    a = np.radians(np.arange(0.0, 90.0, 0.05))
    uv = cam.project(np.column_stack([np.sin(a), np.zeros_like(a), np.cos(a)]))
    grows = np.diff(np.linalg.norm(uv - uv[0], axis=1)) > 0
    stop = np.flatnonzero(~grows)
    return float(a[stop[0]] if stop.size else a[-1])


def chosen_rectification(rig: StereoRig, choice: RectificationChoice | None = None,
                         maps: bool = True) -> Rectification | LatLonRectification:
    """The rectification ``choice`` asks for (default ``rig.rectification_choice``).

    ``model="auto"`` is a pinhole when the field of view (asked, else the lenses') is at
    most :data:`PINHOLE_MAX_AUTO_FOV_DEG`, a lat-long view beyond.
    """
    choice = choice or rig.rectification_choice
    model = choice.model
    if model == "auto":
        fov = choice.fov_deg
        if fov is None:
            R1, R2 = rectified_rotations(rig)
            _sizes(rig)
            fov = lens_coverage_deg(rig, R1, R2)[0]
        model = "pinhole" if fov <= PINHOLE_MAX_AUTO_FOV_DEG else "latlon"
    make = pinhole_rectification if model == "pinhole" else latlon_rectification
    return make(rig, fov_deg=choice.fov_deg, size=choice.size, maps=maps)


def file_rectification(rig: StereoRig, maps: bool = False) -> Rectification:
    """The pinhole rectification written as ``R1 R2 P1 P2 Q`` in OpenCV's files.

    The chosen one when it is a pinhole; for a lat-long choice, the widest pinhole of
    :data:`PINHOLE_MAX_AUTO_FOV_DEG` at most (OpenCV's maps know only pinholes).
    """
    choice = rig.rectification_choice
    rect = chosen_rectification(rig, choice, maps=False)
    if isinstance(rect, Rectification):
        return rect if not maps else chosen_rectification(rig, choice, maps=True)
    fov = min(PINHOLE_MAX_AUTO_FOV_DEG, rect.fov_deg[0])
    return pinhole_rectification(rig, fov_deg=fov, maps=maps)


def rectification_description(rig: StereoRig) -> dict:
    """The ``rectification`` object of ``rig.json``: the chosen rectification's model, size,
    field of view, scale, ``R1``, ``R2``, what was asked (``requested``) and the pinhole of
    the OpenCV files (``opencv_files``, for a lat-long choice)."""
    rect = chosen_rectification(rig, maps=False)
    doc = rect.description()
    doc["requested"] = rig.rectification_choice.to_dict()
    if isinstance(rect, LatLonRectification):
        pin = file_rectification(rig)
        doc["opencv_files"] = {k: v for k, v in pin.description().items()
                               if k in ("model", "size", "fov_deg", "focal_px")}
    return doc


def board_scale(rig: StereoRig, views_left, views_right,
                rectification: Rectification | LatLonRectification) -> float:
    """Median, over views and cameras, of the board's span in the rectified image over its
    span in the original (RMS distance of the corners from their centroid).

    Parameters
    ----------
    views_left, views_right : list of array, shape (N_i, 2)
        Observed corners of each view in each camera.
    """
    ratios = []
    for which, cam, views in ((0, rig.left, views_left), (1, rig.right, views_right)):
        for uv in views:
            uv = np.asarray(uv, dtype=float)
            if len(uv) < 2:
                continue
            rect = rectification.rectified_pixels(cam, which, uv)
            span0 = np.sqrt(np.mean(np.sum((uv - uv.mean(axis=0)) ** 2, axis=1)))
            span1 = np.sqrt(np.mean(np.sum((rect - rect.mean(axis=0)) ** 2, axis=1)))
            ratios.append(span1 / span0 if span0 > 0 else np.nan)
    return float(np.nanmedian(ratios)) if ratios else float("nan")


def disparity_report(rig: StereoRig, views_left, views_right,
                     rectification: Rectification | LatLonRectification | None = None
                     ) -> dict:
    """The vertical disparity of the rectified corners, as a calibration reports it.

    Refused (``reported`` False, ``warning`` saying why) when the rectified board spans less
    than :data:`MIN_BOARD_SCALE` of its original size: a collapsed view puts every corner
    on one pixel and its disparity says nothing.

    Parameters
    ----------
    views_left, views_right : list of array, shape (N_i, 2)
        Observed corners of each view in each camera.
    rectification : Rectification or LatLonRectification, optional
        Default :func:`chosen_rectification`; when the default choice cannot be drawn (the
        cameras share no view), refused with the reason, and an explicit choice raises.

    Returns
    -------
    dict
        ``mean_abs``, ``max_abs``, ``rms`` (px), ``board_scale``, ``model``, ``size``,
        ``reported``, ``text`` (one summary line) and, when refused, ``warning``.
    """
    if rectification is None:
        try:
            rectification = chosen_rectification(rig, maps=False)
        except InvalidInputError as exc:
            if rig.rectification_choice != RectificationChoice():
                raise
            nan = float("nan")
            return {"mean_abs": nan, "max_abs": nan, "rms": nan, "board_scale": nan,
                    "model": None, "size": None, "reported": False, "warning": str(exc),
                    "text": "rectified corners: vertical disparity not reported (no "
                            "rectification)"}
    vd = vertical_disparity(rig, np.concatenate(views_left), np.concatenate(views_right),
                            rectification)
    scale = board_scale(rig, views_left, views_right, rectification)
    w, h = rectification.image_size
    what = (f"{rectification.model} {w}x{h}, fov {rectification.fov_deg[0]:.0f}°"
            f"×{rectification.fov_deg[1]:.0f}°, board at {scale:.2f}× its size")
    out = {"mean_abs": vd.mean_abs, "max_abs": vd.max_abs, "rms": vd.rms,
           "board_scale": scale, "model": rectification.model, "size": [w, h],
           "reported": bool(scale >= MIN_BOARD_SCALE)}
    if out["reported"]:
        out["text"] = (f"rectified corners ({what}): vertical disparity mean "
                       f"{vd.mean_abs:.4f} px, rms {vd.rms:.4f}, max {vd.max_abs:.4f}")
    else:
        out["warning"] = (f"the rectification shrinks the board to {scale:.3f}× its size "
                          f"(< {MIN_BOARD_SCALE:.2f}), so the vertical disparity of its "
                          "corners is not reported; choose --rectify-fov / --rectify-size")
        out["text"] = f"rectified corners ({what}): vertical disparity not reported"
    return out


def _rectified_pixels(cam: CameraModel, R_rect: np.ndarray, P: np.ndarray,
                      uv: np.ndarray) -> np.ndarray:
    """Pixels in a rectified image of observed pixels (N, 2) of ``cam``."""
    xy = cam.undistort_normalized(uv)
    ray = np.column_stack([xy, np.ones(len(xy))]) @ (P[:, :3] @ R_rect).T
    return ray[:, :2] / ray[:, 2:3]


def _rectify_map(cam: CameraModel, R_rect: np.ndarray, P: np.ndarray,
                 size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` tables (map_x, map_y), float32 (h, w), from rectified to source pixels
    (OpenCV's for its lenses; the project's projection for a skewed or a splined one)."""
    if cam.skew != 0.0 or is_splined(cam.lens):
        return remap_tables(cam, R_rect, P, size)
    M, D = cam.to_opencv()
    if cam.lens == "fisheye":
        return cv2.fisheye.initUndistortRectifyMap(M, D, R_rect, P, size, cv2.CV_32FC1)
    return cv2.initUndistortRectifyMap(M, D, R_rect, P, size, cv2.CV_32FC1)


def remap_tables(cam: CameraModel, R_rect: np.ndarray, P: np.ndarray,
                 size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` tables (map_x, map_y), float32 (h, w), of any lens: each output pixel
    ``q`` of the pinhole ``P`` (3×3 or 3×4) seen through the rotation ``R_rect`` (the output
    frame ``R_rect`` × the camera's) is the camera's projection of the ray
    ``R_rectᵀ P⁻¹ (q, 1)``; −1 (outside the image) behind the camera."""
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    uv1 = np.stack([u, v, np.ones_like(u)], axis=-1)
    ray = uv1 @ np.linalg.inv(P[:, :3] @ R_rect).T  # rays in the camera frame
    xy = np.clip(ray[..., :2] / ray[..., 2:3], -XY_LIMIT, XY_LIMIT)
    src = cam.pixels_from_distorted(distort(xy, cam.dist, lens=cam.lens))
    src = np.where(ray[..., 2:3] > 0, src, -1.0)  # behind the camera: outside the image
    return src[..., 0].astype(np.float32), src[..., 1].astype(np.float32)


__all__ = ["MIN_BOARD_SCALE", "PINHOLE_MAX_AUTO_FOV_DEG", "RECTIFICATION_MODELS",
           "Rectification", "RectificationChoice", "VerticalDisparity", "board_scale",
           "chosen_rectification", "disparity_report", "file_rectification",
           "latlon_rectification", "lens_coverage_deg", "pinhole_rectification",
           "rectification_description", "rectified_rotations", "rectify", "rectify_points",
           "remap_tables",
           "vertical_disparity"]
