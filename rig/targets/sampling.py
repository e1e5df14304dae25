"""Bilinear sampling of images at sub-pixel points (the grid finder's and the corner
refinement's one sampler).  Pixel ``(0, 0)`` is the centre of the top-left pixel (OpenCV)."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["bilinear_samples"]


def bilinear_samples(img: np.ndarray, pts: np.ndarray, dtype=np.float64) -> np.ndarray:
    """Bilinear samples of ``img`` (H, W) or (H, W, C) at pixels ``pts`` (..., 2).

    Border replicated; the result has shape ``pts.shape[:-1]`` (+ ``(C,)``), in ``dtype``.
    """
    flat = pts.reshape(-1, 2).astype(np.float32)
    n = flat.shape[0]
    width = 4096  # cv2.remap takes maps of fewer than 32767 columns: fold into rows
    padded = np.zeros((-(-n // width) * width, 2), np.float32)
    padded[:n] = flat
    padded = padded.reshape(-1, width, 2)
    out = cv2.remap(img, padded[..., 0], padded[..., 1], cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    chans = img.shape[2:]
    return out.reshape((-1,) + chans)[:n].reshape(pts.shape[:-1] + chans).astype(dtype, copy=False)
