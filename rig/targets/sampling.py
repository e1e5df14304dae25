"""Bilinear sampling of images at sub-pixel points, for numpy callers (the board's corner
colours, Zhang's edge profiles; the compiled loops of :mod:`rig.targets.kernels` sample the
same way in their own code).  Pixel ``(0, 0)`` is the centre of the top-left pixel (OpenCV)."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["bilinear_samples"]


def bilinear_samples(img: np.ndarray, pts: np.ndarray, dtype=np.float64) -> np.ndarray:
    """Bilinear samples of ``img`` (H, W) or (H, W, C) at pixels ``pts`` (..., 2).

    Border replicated; the result has shape ``pts.shape[:-1]`` (+ ``(C,)``), in ``dtype``.
    """
    flat = pts.reshape(-1, 2)
    n = flat.shape[0]
    chans = img.shape[2:]
    if n == 0:
        return np.zeros(pts.shape[:-1] + chans, dtype)
    # cv2.remap takes maps of fewer than 32767 columns: fold into rows of ``width``; one
    # interleaved (x, y) float map, as cv2 would make of two.
    width = max(1, min(n, 4096))
    xy = np.empty((-(-n // width) * width, 2), np.float32)
    xy[:n] = flat
    xy[n:] = 0.0
    out = cv2.remap(img, xy.reshape(-1, width, 2), None, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape((-1,) + chans)[:n].reshape(pts.shape[:-1] + chans).astype(dtype, copy=False)
