"""Grey images for the detectors: conversion, sharpness, the orientation of two directions.

:func:`sharpness` is the variance of the Laplacian (``cv2.Laplacian``, 3×3 aperture, on the
uint8 grey image) over the bounding box of the board's corners (padded by a tenth of its
size, at least 4 px) when the board was found, else over the whole image: the blur check of
:func:`rig.targets.detection.with_blur_check`.
"""

from __future__ import annotations

import cv2
import numpy as np

from rig.targets.scratch import scratch

__all__ = ["as_gray", "cross_z", "sharpness"]


def as_gray(image: np.ndarray) -> np.ndarray:
    """``image`` as a contiguous uint8 grey (H, W) array (colour BGR/BGRA converted, floats
    in [0, 1] scaled to 255, others clipped to [0, 255])."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    elif img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim != 2:
        raise ValueError(f"image must be a grey (H, W) or colour (H, W, 3) array, got {img.shape}")
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and img.max(initial=0) <= 1.0:
            img = img * 255.0
        img = np.clip(img, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def sharpness(image_gray: np.ndarray, corners: np.ndarray | None = None) -> float:
    """Variance of the Laplacian, over the bounding box of ``corners`` (padded) if given.

    Parameters
    ----------
    image_gray : array, shape (H, W)
    corners : array, shape (N, 2), optional

    Returns
    -------
    float
    """
    img = as_gray(image_gray)
    if corners is not None and len(corners) >= 2:
        lo = np.floor(corners.min(axis=0)).astype(int)
        hi = np.ceil(corners.max(axis=0)).astype(int)
        pad = max(4, int(0.1 * max(hi - lo)))
        x0, y0 = np.maximum(lo - pad, 0)
        x1, y1 = np.minimum(hi + pad + 1, (img.shape[1], img.shape[0]))
        img = img[y0:y1, x0:x1]
    # In a work array reused across frames (rig.targets.scratch: no fresh pages each frame),
    # in int16 (exact: the 3×3 Laplacian of uint8 lies within ±1020), the variance in one
    # pass of cv2.meanStdDev (np.var's three passes cost as much as the Laplacian).
    lap = cv2.Laplacian(img, cv2.CV_16S, dst=scratch("image.laplacian", img.shape, np.int16))
    return float(cv2.meanStdDev(lap)[1][0, 0] ** 2)


def cross_z(a: np.ndarray, b: np.ndarray) -> float:
    """z of the cross product of two image directions (2,): > 0 when ``b`` turns clockwise
    from ``a`` on screen (v down), i.e. the pair is not mirrored."""
    return float(a[0] * b[1] - a[1] * b[0])
