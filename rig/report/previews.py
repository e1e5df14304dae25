"""The previews: one kept image undistorted (cv2, pinhole at the original focal length;
``cv2.fisheye`` for a fisheye lens) and, for a rig, one kept pair rectified with the rig's
chosen rectification (:meth:`rig.stereo.rig.StereoRig.chosen_rectification`) and its
epipolar lines drawn.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from calibration.splined import is_splined
from rig.stereo.rectify import remap_tables

__all__ = ["preview_view", "rectified_preview", "undistorted_preview", "view_images"]

_GREEN = (60, 220, 60)


def preview_view(corners: list) -> int:
    """The kept view whose corners span the largest area of the image (its distortion and
    its rectification show best)."""
    areas = [cv2.contourArea(cv2.convexHull(np.asarray(c, np.float32))) if len(c) >= 3
             else 0.0 for c in corners]
    return int(np.argmax(areas))


def _read(name: str, cam, frame: int) -> np.ndarray | None:
    """A view's image in colour from its file, else decoded (grey) from its video or bag."""
    if Path(name).is_file():
        img = cv2.imread(name, cv2.IMREAD_COLOR)
        if img is not None:
            return img
    if cam is None:
        return None
    from rig.io.frames import frames_of

    for _, img in frames_of(cam, {frame}):
        return img
    return None


def view_images(calibration, view: int) -> list | None:
    """The images (BGR or grey) of kept view ``view`` of a rig or one-camera calibration, one
    per camera; None when they cannot be read (a bag, cameras put in time)."""
    from rig.io.frames import open_camera, open_stereo

    if hasattr(calibration, "stereo"):
        v, det = calibration.detections.views[view], calibration.detections
        inputs = calibration.rig.meta["inputs"]
        if "bag" in inputs or det.sync:
            cams = (None, None)  # frame numbers of streams put in time are not the files'
        else:
            src = open_stereo(inputs["left"], inputs["right"],
                              side_by_side=inputs["side_by_side"])
            cams = (src.left, src.right)
        imgs = [_read(v.names[k], cams[k], v.frame) for k in range(2)]
    else:
        v = calibration.detections.views[view]
        imgs = [_read(v.name, open_camera(calibration.meta["inputs"]["images"], "--images"),
                      v.frame)]
    return None if any(i is None for i in imgs) else imgs


def _colour(img: np.ndarray) -> np.ndarray:
    return img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)


def _fit(img: np.ndarray, width: int) -> np.ndarray:
    """At most ``width`` px wide (the report's pictures stay small)."""
    if img.shape[1] <= width:
        return img
    f = width / img.shape[1]
    return cv2.resize(img, (width, round(img.shape[0] * f)), interpolation=cv2.INTER_AREA)


def _titled(img: np.ndarray, text: str) -> np.ndarray:
    """``img`` under a white band holding ``text`` (drawn at the final size: sharp)."""
    band = np.full((34, img.shape[1], 3), 255, np.uint8)
    cv2.putText(band, text, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([band, img])


def undistorted_preview(image: np.ndarray, camera, label: str) -> np.ndarray:
    """``image`` and beside it the same image undistorted to a pinhole of the same K
    (``cv2.fisheye.initUndistortRectifyMap`` for a fisheye lens), labelled."""
    size = (image.shape[1], image.shape[0])
    if is_splined(camera.lens):  # no OpenCV lens: the project's own tables
        K = camera.K
        maps = remap_tables(camera, np.eye(3), K, size)
        return _side_by_side(image, cv2.remap(image, *maps, cv2.INTER_LINEAR), camera, K,
                             label)
    K, D = camera.to_opencv()
    if camera.lens == "fisheye":
        maps = cv2.fisheye.initUndistortRectifyMap(K, D, np.eye(3), K, size, cv2.CV_16SC2)
    else:
        maps = cv2.initUndistortRectifyMap(K, D, None, K, size, cv2.CV_16SC2)
    return _side_by_side(image, cv2.remap(image, *maps, cv2.INTER_LINEAR), camera, K, label)


def _side_by_side(image, und, camera, K, label: str) -> np.ndarray:
    return np.hstack([
        _titled(_fit(_colour(image), 700), f"{label} as recorded"),
        _titled(_fit(_colour(und), 700), f"undistorted ({camera.lens} lens; pinhole, "
                f"fx {K[0, 0]:.0f} px)")])


def rectified_preview(rig, left: np.ndarray, right: np.ndarray, label: str) -> np.ndarray:
    """The pair rectified (the rig's chosen rectification) side by side (stacked for a
    vertical rig), with epipolar lines every 1/16 of the image (rows; columns when
    vertical): a feature must lie on the same line in both."""
    rect = rig.chosen_rectification(maps=True)
    rl, rr = rect.remap(left, right)
    vertical = bool(getattr(rect, "vertical", False))
    rl, rr = (_fit(_colour(i), 1400 if vertical else 700) for i in (rl, rr))
    pair = np.vstack([rl, rr]) if vertical else np.hstack([rl, rr])
    h, w = pair.shape[:2]
    step = (rl.shape[1] if vertical else rl.shape[0]) / 16
    for k in range(1, 16):
        t = round(k * step)
        if vertical:
            cv2.line(pair, (t, 0), (t, h - 1), _GREEN, 1, cv2.LINE_AA)
        else:
            cv2.line(pair, (0, t), (w - 1, t), _GREEN, 1, cv2.LINE_AA)
    model = getattr(rect, "model", "pinhole")
    return _titled(pair, f"{label} rectified ({model}, {rect.image_size[0]}x"
                         f"{rect.image_size[1]} px each), epipolar lines in green")
