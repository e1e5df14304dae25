"""The board's image motion at each kept view of one camera: its corners' velocities from the
frames around it (eq. (3) of :mod:`calibration.rolling_shutter`), which a rolling shutter's
line delay needs (``rig calibrate --images … --rolling-shutter``).

The frames: k − 3 … k + 3 when all are usable (the seven-point derivative, exact for motion
of degree 6), else k − 2 … k + 2 (the five-point derivative, exact for quartic motion), else
k ± 1 (the central difference), else the view and its usable neighbours on one side
(one-sided, exact for quadratic motion with two of them).  On the project's smooth path (a
quintic spline at 10 px per frame, 768 × 576, exact corners) the five-point velocities were
0.37 % off (RMS of each view's scale) and the line delay 0.55 % high for it, the seven-point
ones 0.07 % and 0.04 %.  The weights are the velocity
row of the local polynomial through them (:func:`rig.detection.interpolation.poly_weights`).

Whether the frames are close enough in time for the board's motion: where five frames or
more are there, the central difference of the middle three is compared with the velocity.
Their difference is about the central difference's own error (its neglected term,
``h² u⃛ / 6``, is sixteen times the five-point one's for a smooth motion): relative to the
board's speed it is the :attr:`ViewMotion.disagreement` of a view.  The line delay is as
far off as the velocities are, so a median disagreement above :data:`MAX_DISAGREEMENT`
means the motion is too jerky between frames to time the rows by (a hand-held board at
30 fps and 10 px per frame on 576 rows: 4–8 %, the five-point estimate ~1 %; the project's
smooth path at 10 px per frame on 240 rows: 10–30 %, and the line delay 10 % high).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.rolling_shutter import ImageVelocities, view_velocities, view_velocity_noise
from rig.detection.interpolation import poly_weights
from rig.detection.results import CameraDetections
from rig.errors import SequenceError

__all__ = ["MAX_DISAGREEMENT", "NEIGHBOURS", "ViewMotion", "moving_frames", "rolling_warning",
           "velocity_frames", "view_image_velocities", "views_motion"]

#: The names of the symmetric derivatives wider than the central difference, by frames.
WIDE = {7: "seven-point", 5: "five-point"}
#: Frames on each side of a view that its velocity may use (the widest derivative's): the
#: detection passes keep the corners of that many (``neighbours=True``).
NEIGHBOURS = max(WIDE) // 2
#: The largest median disagreement (module doc) of a recording whose velocities are trusted.
MAX_DISAGREEMENT = 0.10


@dataclass
class ViewMotion:
    """The board's image motion at the kept views.

    Attributes
    ----------
    velocities : ImageVelocities
        Each view's corner velocities (px/s; (N_i, 2) arrays, in the order of ``det.views``)
        with their noise maps (:mod:`calibration.rolling_shutter`, eq. (5)).
    frames : list of list of int
        The frames each view's velocity came from.
    kinds : list of str
        ``"seven-point"``, ``"five-point"``, ``"central"`` or ``"one-sided"``: how.
    disagreement : array, shape (V,)
        The central difference's distance from the five-point derivative over the speed
        (median over the corners; NaN where five frames were not there).
    """

    velocities: list
    frames: list
    kinds: list
    disagreement: np.ndarray

    @property
    def median_disagreement(self) -> float:
        d = self.disagreement[np.isfinite(self.disagreement)]
        return float(np.median(d)) if len(d) else float("nan")

    def to_dict(self) -> dict:
        return {"velocity_frames": {k: self.kinds.count(k)
                                    for k in (*WIDE.values(), "central", "one-sided")},
                "velocity_disagreement_median": self.median_disagreement}

    def warning(self) -> str | None:
        """A line for the user when the motion is too jerky between frames (else None)."""
        d = self.median_disagreement
        if not d > MAX_DISAGREEMENT:
            return None
        return (f"the board moves too jerkily between frames to time its rows: the 3- and "
                f"5-frame velocities differ by {100 * d:.0f} % (median), and the line delay "
                "may be off by a good part of that; record slower or smoother motion, or at a "
                "higher frame rate")


def rolling_warning(motion: ViewMotion, stamp_source: str, fps) -> str | None:
    """The rolling shutter's warning line: jerky motion between frames, or frame times that
    were assumed (the line delay scales with the frame rate; ``fps`` the rate given, or
    None), or None."""
    said = [w for w in [motion.warning()] if w]
    if fps is None and stamp_source.startswith("index /"):
        said.append(f"the frame times are assumed ({stamp_source.split(' (')[0]}): the "
                    "line delay scales with the true frame rate; give --fps")
    return "rolling shutter: " + "; ".join(said) if said else None


def moving_frames(frames, seen, min_views: int) -> list[int]:
    """The ``frames`` whose board motion every camera measures, its ``seen`` (a set of the
    frames where it saw the board, one per camera): by the five-point derivative (frames
    k ± 1, k ± 2 seen) where at least ``min_views`` and half of those with a neighbour are
    (the central and the one-sided differences carry the board's jerk: on a 768 × 576 render
    the first and last two views' velocities were 1.8 and 2.8 % off, and ``d`` 0.06 % high
    for them), else with a neighbour at least."""
    one = [f for f in frames if all(f - 1 in s or f + 1 in s for s in seen)]
    five = [f for f in one if all(f + o in s for s in seen for o in (-2, -1, 1, 2))]
    return five if len(five) >= max(min_views, len(one) // 2) else one


def velocity_frames(k: int, usable) -> list[int]:
    """The frames (sorted) whose corners give frame ``k``'s velocity (module doc), from the
    ``usable`` frame indices around it (k itself among them)."""
    have = set(usable) | {k}
    for offsets in ((-3, -2, -1, 0, 1, 2, 3), (-2, -1, 0, 1, 2), (-1, 0, 1)):
        if all(k + o in have for o in offsets):
            return [k + o for o in offsets]
    side = [f for f in (k - 2, k - 1) if f in have] if k - 1 in have else \
        [f for f in (k + 1, k + 2) if f in have] if k + 1 in have else []
    return sorted(side + [k]) if k + 1 in have or k - 1 in have else [k]


def view_image_velocities(det: CameraDetections, times: np.ndarray) -> ViewMotion:
    """Each kept view's corner velocities (px/s) and how far they can be trusted.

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
    return views_motion(det.views, det.neighbours, times)


def views_motion(views: list, neighbours: dict, times: np.ndarray) -> ViewMotion:
    """:func:`view_image_velocities` of one camera's ``views`` (each with ``frame``, ``ids``,
    ``corners``, ``name``: :class:`rig.detection.results.CameraView`) and the usable
    frames around each, ``neighbours`` (``{frame: [CameraView, …]}``); ``velocities`` with
    their noise (an :class:`calibration.rolling_shutter.ImageVelocities`)."""
    times = np.asarray(times, float)
    out, noise, acc, used, kinds, disagreement = [], [], [], [], [], []
    for v in views:
        around = {w.frame: w for w in neighbours[v.frame]}
        around[v.frame] = v
        nodes = velocity_frames(v.frame, around)
        t = times[nodes]
        if np.any(np.diff(t) <= 0):
            raise SequenceError(f"frame {v.name} and its neighbours' stamps do not increase "
                                f"({', '.join(f'{s:.6f}' for s in t)} s): the board's motion "
                                "cannot be measured; give the frame rate (--fps) or stamps")
        vel, A, a = _velocities(v, around, nodes, times)
        out.append(vel)
        noise.append(A)
        acc.append(a)
        used.append(nodes)
        kinds.append(WIDE.get(len(nodes), "central")
                     if nodes == list(range(v.frame - len(nodes) // 2,
                                            v.frame + len(nodes) // 2 + 1)) else "one-sided")
        disagreement.append(np.nan)
        if len(nodes) >= 5:
            mid = nodes.index(v.frame)
            central = _velocities(v, around, nodes[mid - 1:mid + 2], times)[0]
            speed = float(np.median(np.linalg.norm(vel, axis=1)))
            disagreement[-1] = float(np.median(np.linalg.norm(central - vel, axis=1))
                                     ) / max(speed, 1e-9)
    return ViewMotion(ImageVelocities(out, noise, acc), used, kinds, np.array(disagreement))


def acceleration_weights(t: np.ndarray, tq: float) -> np.ndarray:
    """The second-derivative row (1/s², summing to 0) at ``tq`` of the polynomial through
    the nodes ``t`` (n,) (zeros with fewer than 3): ``(−1, 16, −30, 16, −1) / 12 h²`` for
    five frames h apart, ``(1, −2, 1) / h²`` for three."""
    t = np.asarray(t, float)
    if len(t) < 3:
        return np.zeros(len(t))
    h = float(np.median(np.diff(t)))
    s = (t - tq) / h
    return 2.0 * np.linalg.inv(np.vander(s, increasing=True))[2] / h**2


def _velocities(v, around: dict, nodes: list, times: np.ndarray):
    """View ``v``'s corner velocities (N, 2) from the frames ``nodes`` (eq. (3)), their
    noise map (N, N), eq. (5) of :mod:`calibration.rolling_shutter`, and their accelerations
    (N, 2), px/s², eq. (6), as smooth a field."""
    t = times[nodes]
    h = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    _, dw, _ = poly_weights(t, float(times[v.frame]), len(t) - 1, h)
    frames = [(around[f].ids, around[f].corners) for f in nodes]
    return (view_velocities(v.ids, v.corners, frames, dw),
            view_velocity_noise(v.ids, v.corners, frames, dw),
            view_velocities(v.ids, v.corners, frames,
                            acceleration_weights(t, float(times[v.frame]))))
