"""Target sheets triangulated by a stereo rig.

:func:`triangulate_targets` takes the saddles of the sheets each camera saw
(:func:`rig.targets.detect_targets`, by marker id) and triangulates those both saw
(:meth:`rig.stereo.rig.StereoRig.triangulate`): a sheet's point is the centroid of its
triangulated saddles, in the left camera's frame, with the covariance of its pixels' noise
and that of the rig's calibration error (:mod:`rig.stereo.calibration_error`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rig.stereo.calibration_error import point_calibration_covariance, rig_parameter_covariance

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
    calibration_covariance : array, shape (3, 3)
        Of ``X_left``, from the rig's calibration covariance (``rig.uncertainty``; zeros
        when it carries none), eq. (1) of :mod:`rig.stereo.calibration_error`.
    calibration_jacobian : array, shape (3, p)
        ``∂X_left/∂θ`` over the calibration's parameters (p = 0 without a covariance): the
        error common to every point the rig triangulates.
    """

    marker_id: int
    X_left: np.ndarray
    saddles: np.ndarray
    covariance: np.ndarray
    reprojection_error: float
    uv_left: np.ndarray
    uv_right: np.ndarray
    calibration_covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    calibration_jacobian: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))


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
    _, G = point_calibration_covariance(rig, uv_l, uv_r)
    cal = rig_parameter_covariance(rig)
    out = {}
    n = len(found_left[common[0]])
    for k, mid in enumerate(common):
        s = slice(n * k, n * k + n)
        err = float(np.sqrt(np.mean(np.concatenate([tri.error_left[s], tri.error_right[s]])
                                    ** 2)))
        G_c = G[s].mean(axis=0)  # the centroid's: the mean of its saddles'
        out[mid] = TriangulatedTarget(mid, tri.X_left[s].mean(axis=0), tri.X_left[s],
                                      tri.cov_left[s].mean(axis=0) / n, err, uv_l[s],
                                      uv_r[s], G_c @ cal[1] @ G_c.T if cal else np.zeros((3, 3)),
                                      G_c)
    return out
