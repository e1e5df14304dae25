"""The board's image motion at each kept view of a stereo rig paired by index: each camera's
corner velocities from its own frames around the view, as :mod:`rig.detection.view_motion`
measures them for one camera (``rig calibrate --left … --right … --rolling-shutter``).

A camera's neighbouring frames are those where *it* found the board (the other camera need
not have): the left velocities of pair k come from the left frames k − 2 … k + 2, the right
ones from the right frames, each timed by its own stamps.  The pairs are one instant in
both cameras (frames starting together), which the rig's joint solve assumes
(:class:`calibration.stereo.StereoProblem`).
"""

from __future__ import annotations

import numpy as np

from rig.detection.results import CameraView, StereoView
from rig.detection.view_motion import NEIGHBOURS, ViewMotion, moving_frames, views_motion
from rig.errors import TooFewPairsError
from rig.io.frames import StereoSource
from rig.io.streams import camera_frames

__all__ = ["moving_pairs", "pair_neighbours", "rig_motion", "source_times"]

SIDES = ("left", "right")


def _seen(results: dict, f: int, side: int) -> bool:
    d = results.get(f)
    return d is not None and d[side].found and len(d[side].ids) >= 4


def moving_pairs(usable: list[StereoView], results: dict, min_pairs: int) -> list[StereoView]:
    """The usable pairs whose previous or next frame shows the board in each camera (its
    motion is measured there; those with two on each side where enough are,
    :func:`rig.detection.view_motion.moving_frames`), at least ``min_pairs`` of them.

    Parameters
    ----------
    usable : list of StereoView
    results : dict
        ``{frame: (left Detection, right Detection)}`` of the pass.
    """
    seen = [{f for f in results if _seen(results, f, s)} for s in (0, 1)]
    moving = set(moving_frames([v.frame for v in usable], seen, min_pairs))
    out = [v for v in usable if v.frame in moving]
    if len(out) < min_pairs:
        raise TooFewPairsError(f"only {len(out)} usable pairs of {len(usable)} have a "
                               f"neighbouring frame with the board in both cameras (need "
                               f"{min_pairs}) to measure its motion for --rolling-shutter: "
                               "record the board moving through consecutive frames")
    return out


def pair_neighbours(views: list[StereoView], results: dict, board, names) -> dict:
    """``{frame: (left views, right views)}``: each camera's frames up to :data:`NEIGHBOURS`
    on each side of a kept pair where it saw the board, as
    :class:`rig.detection.results.CameraView` (the pair's own frame among them);
    ``names(side, frame)`` names a frame."""
    obj_all = board.object_points()
    out = {}
    for v in views:
        per_side = []
        for s, side in enumerate(SIDES):
            around = []
            for f in range(v.frame - NEIGHBOURS, v.frame + NEIGHBOURS + 1):
                if _seen(results, f, s):
                    around.append(CameraView.of(f, results[f][s], obj_all, names(side, f)))
            per_side.append(around)
        out[v.frame] = tuple(per_side)
    return out


def source_times(src: StereoSource, fps=None) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Each camera's frame times (s) by frame index (its stamps: ``data.csv``, names, a
    video's container; else the index over the frame rate, ``fps`` (left, right) or 30)
    and where they came from."""
    out, sources = [], []
    for cam, side, rate in zip((src.left, src.right), SIDES, fps or (None, None),
                               strict=True):
        timed = camera_frames(cam, side, rate)
        if cam.kind == "images":  # stamp order may not be the pass's file order
            at = {str(p): t for p, t in zip(timed.paths, timed.times, strict=True)}
            out.append(np.array([at[str(p)] for p in cam.paths], float))
        else:
            out.append(np.asarray(timed.times, float))
        sources.append(timed.stamp_source)
    return out[0], out[1], sources


def rig_motion(views: list[StereoView], neighbours: dict, times) -> tuple[ViewMotion, ...]:
    """Each camera's :class:`rig.detection.view_motion.ViewMotion` of the kept pairs, from
    :func:`pair_neighbours` and each camera's frame ``times`` (left, right)."""
    out = []
    for s, side in enumerate(SIDES):
        mine = [CameraView(v.frame, v.ids, getattr(v, side), v.object_points, v.names[s])
                for v in views]
        out.append(views_motion(mine, {f: n[s] for f, n in neighbours.items()}, times[s]))
    return tuple(out)
