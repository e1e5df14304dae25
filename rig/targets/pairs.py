"""The corners both views of a stereo pair found: one rule for every pass that pairs views.

A board's corners are identified by their ids (into ``Board.object_points()``); a pair of
views is usable on the ids both found, and only on those.  The stereo pass, its view design,
the passes in time (nearest stamp, interpolated instants) all pair views by this function.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Corners", "shared_corners"]


class Corners(NamedTuple):
    """Corner ids and their pixels, as a :class:`rig.targets.detect.Detection` holds them.

    Attributes
    ----------
    ids : array of int, shape (M,)
        Distinct corner ids.
    corners : array, shape (M, 2)
        Their pixels.
    """

    ids: np.ndarray
    corners: np.ndarray


def shared_corners(det_left, det_right) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The corners both views of a pair found: their ids and their pixels in each view.

    Parameters
    ----------
    det_left, det_right : Detection or Corners
        Anything with ``ids`` (M,), distinct, and ``corners`` (M, 2) in the same order.

    Returns
    -------
    ids : array of int, shape (K,)
        The shared ids, sorted.
    uv_left, uv_right : array, shape (K, 2)
        Their pixels in the left and the right view, in the order of ``ids``.
    """
    ids, il, ir = np.intersect1d(det_left.ids, det_right.ids, assume_unique=True,
                                 return_indices=True)
    return ids, det_left.corners[il], det_right.corners[ir]
