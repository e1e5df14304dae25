"""The board's image motion at each kept view of one camera: its corners' velocities from the
frames around it (eq. (3) of :mod:`calibration.rolling_shutter`), which a rolling shutter's
line delay needs (``rig calibrate --images … --rolling-shutter``).

The frames: k − 2 … k + 2 when all are usable (the five-point derivative, exact for quartic
motion), else k ± 1 (the central difference), else the view and its usable neighbours on one
side (one-sided, exact for quadratic motion with two of them).  The weights are the velocity
row of the local polynomial through them (:func:`rig.detection.interpolation.poly_weights`).
"""

from __future__ import annotations

import numpy as np

from calibration.rolling_shutter import view_velocities
from rig.detection.interpolation import poly_weights
from rig.detection.results import CameraDetections
from rig.errors import SequenceError

__all__ = ["velocity_frames", "view_image_velocities"]


def velocity_frames(k: int, usable) -> list[int]:
    """The frames (sorted) whose corners give frame ``k``'s velocity (module doc), from the
    ``usable`` frame indices around it (k itself among them)."""
    have = set(usable) | {k}
    for offsets in ((-2, -1, 0, 1, 2), (-1, 0, 1)):
        if all(k + o in have for o in offsets):
            return [k + o for o in offsets]
    side = [f for f in (k - 2, k - 1) if f in have] if k - 1 in have else \
        [f for f in (k + 1, k + 2) if f in have] if k + 1 in have else []
    return sorted(side + [k]) if k + 1 in have or k - 1 in have else [k]


def view_image_velocities(det: CameraDetections, times: np.ndarray) -> list[np.ndarray]:
    """Each kept view's corner velocities (N_i, 2), px/s, in the order of ``det.views``.

    Parameters
    ----------
    det : CameraDetections
        Detected with ``neighbours=True``
        (:func:`rig.detection.camera_pass.detect_camera_sequence`).
    times : array, shape (F,)
        Every frame's time (s): the first row's instant (the stamps).
    """
    if det.neighbours is None:
        raise ValueError("the detections carry no neighbouring frames: detect with "
                         "neighbours=True")
    times = np.asarray(times, float)
    out = []
    for v in det.views:
        around = {w.frame: w for w in det.neighbours[v.frame]}
        around[v.frame] = v
        nodes = velocity_frames(v.frame, around)
        t = times[nodes]
        if np.any(np.diff(t) <= 0):
            raise SequenceError(f"frame {v.name} and its neighbours' stamps do not increase "
                                f"({', '.join(f'{s:.6f}' for s in t)} s): the board's motion "
                                "cannot be measured; give the frame rate (--fps) or stamps")
        h = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        _, dw, _ = poly_weights(t, float(times[v.frame]), len(t) - 1, h)
        out.append(view_velocities(v.ids, v.corners,
                                   [(around[f].ids, around[f].corners) for f in nodes], dw))
    return out
