"""Target sheets triangulated by a stereo rig.

:func:`triangulate_targets` takes the saddles of the sheets each camera saw
(:func:`rig.targets.detect_targets`, by marker id) and triangulates those both saw
(:meth:`rig.stereo.rig.StereoRig.triangulate`): a sheet's point is the centroid of its
triangulated saddles, in the left camera's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TriangulatedTarget", "triangulate_targets"]


@dataclass
class TriangulatedTarget:
    """A target point triangulated by a stereo rig (left camera frame, metres).

    Attributes
    ----------
    marker_id : int
    X_left : array, shape (3,)
        Centroid of the triangulated saddles (the sheet's centre).
    saddles : array, shape (S, 3)
    covariance : array, shape (3, 3)
        Of ``X_left``, propagated from ``pixel_sigma`` (saddles independent: mean / S).
    reprojection_error : float
        RMS over the saddles and both images (px).
    uv_left, uv_right : arrays, shape (S, 2)
    """

    marker_id: int
    X_left: np.ndarray
    saddles: np.ndarray
    covariance: np.ndarray
    reprojection_error: float
    uv_left: np.ndarray
    uv_right: np.ndarray


def triangulate_targets(rig, found_left: dict, found_right: dict, ids=None,
                        pixel_sigma: float = 0.3) -> dict[int, TriangulatedTarget]:
    """Triangulate the targets seen in both images (all common ids, or ``ids``)."""
    common = sorted(set(found_left) & set(found_right))
    if ids is not None:
        wanted = {int(v) for v in ids}
        common = [i for i in common if i in wanted]
    if not common:
        return {}
    uv_l = np.concatenate([found_left[i] for i in common])
    uv_r = np.concatenate([found_right[i] for i in common])
    tri = rig.triangulate(uv_l, uv_r, pixel_sigma=pixel_sigma)
    out = {}
    n = len(found_left[common[0]])
    for k, mid in enumerate(common):
        s = slice(n * k, n * k + n)
        err = float(np.sqrt(np.mean(np.concatenate([tri.error_left[s], tri.error_right[s]])
                                    ** 2)))
        out[mid] = TriangulatedTarget(mid, tri.X_left[s].mean(axis=0), tri.X_left[s],
                                      tri.cov_left[s].mean(axis=0) / n, err, uv_l[s],
                                      uv_r[s])
    return out
