"""The time offset of free-running cameras refined by the stereo calibration itself.

The board's motion fixes the offset to a few thousandths of a frame on smooth motion, a
hundredth or worse on jerky hand-held motion (:func:`rig.stereo.sync.estimate_offset`);
but cameras several frames apart turn a hundredth of a frame into ~0.1° of rotation
between them (the corners' shifts ``v δ`` look like a rotation of the rig).  So the
disparities are asked in turn: pair at the offset (:func:`rig.detection.interpolation.
pair_interpolated`), calibrate the rig on up to ``max_views`` pairs spread over the
recording, read the offset's Gauss–Newton step off the residuals
(:func:`rig.stereo.offset_covariance.offset_from_stereo`), and repeat until the step is
below a tenth of its σ (at most ``iterations`` times).  From the second pass on, the pairs
are made from both cameras' frames through the previous pass's rig
(:func:`rig.detection.cross_interpolation.cross_pairs`): the own tracks' interpolation bias
(a hand's tremor) would otherwise pull the offset by a few ten-thousandths of a frame
(jerky bench seed 1: 0.0004 → 0.00003 frame).  Measured on the hand-held bench
(tests/bench/bench_freerun.py, OpenCV renders): a jerky path's offset 0.017 frame off
(3σ of the motion's estimate) comes to 0.0005 frame in two steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration import CalibrationError, calibrate_stereo
from rig.detection.cross_interpolation import cross_pairs, spread_views
from rig.detection.interpolation import pair_interpolated
from rig.stereo.offset_covariance import offset_from_stereo

__all__ = ["RefinedOffset", "refine_offset"]


@dataclass
class RefinedOffset:
    """Result of :func:`refine_offset`.

    Attributes
    ----------
    offset, std : float
        The offset (s, right = left + δ) and its 1σ (s).
    steps : list of float
        The steps taken (s).
    message : str
        What was done, for the summary (or why not).
    stereo : StereoCalibrationResult or None
        The last pass's calibration (a first rig for
        :func:`rig.detection.cross_interpolation.pair_cross`).
    """

    offset: float
    std: float
    steps: list
    message: str
    stereo: object = None


def refine_offset(left, right, offset: float, std: float, object_points, image_size,
                  right_image_size=None, max_views: int = 40,
                  iterations: int = 3) -> RefinedOffset:
    """Refine ``offset`` (s, ±``std``) by the stereo calibration's residuals (module doc).

    Parameters
    ----------
    left, right : rig.stereo.sync.Track
    offset, std : float
        The board's motion's estimate and its 1σ (s).
    object_points : array, shape (N, 3)
        The board's points by id.
    image_size, right_image_size : (int, int)
    max_views : int
    iterations : int

    Returns
    -------
    RefinedOffset
        The motion's estimate unchanged (and why) when the pairs cannot be calibrated.
    """
    X = np.asarray(object_points, float)
    steps: list = []
    cur_std = std
    stereo = None
    for _ in range(iterations):
        pairs, _, info = pair_interpolated(left, right, offset, cur_std,
                                           object_points=X)
        velocity, crossed = info.velocity, stereo is not None
        if crossed:
            cp = cross_pairs(left, right, offset, pairs, info.instants, velocity, stereo, X)
            pairs, velocity = cp.pairs, cp.velocity
        sel = spread_views(pairs, max_views)
        if len(sel) < 6:
            return RefinedOffset(offset, cur_std, steps, f"not refined by the stereo "
                                 f"residuals (only {len(sel)} pairs)", stereo)
        views = ([X[p[1]] for p in sel], [p[2] for p in sel], [p[3] for p in sel])
        try:
            res = calibrate_stereo(*views, image_size, right_image_size=right_image_size)
        except CalibrationError as exc:
            return RefinedOffset(offset, cur_std, steps,
                                 f"not refined by the stereo residuals ({exc})", stereo)
        stereo = res
        got = offset_from_stereo(res, *views, [velocity[p[0]][1] for p in sel],
                                 [velocity[p[0]][0] for p in sel])
        if not np.isfinite(got.std):
            break
        offset += got.step
        cur_std = got.std
        steps.append(got.step)
        # the first pass's pairs are the own tracks' alone: at least one pass from both
        if crossed and abs(got.step) < 0.1 * got.std:
            break
    period = left.period
    text = (f"refined by the stereo residuals in {len(steps)} steps "
            f"({sum(steps) / period:+.4f} frames)" if steps else
            "not refined by the stereo residuals")
    return RefinedOffset(offset, cur_std, steps, text, stereo)
