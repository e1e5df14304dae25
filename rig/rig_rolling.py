"""A rig's rolling shutters (``rig calibrate --left … --right … --rolling-shutter``): each
camera's board motion at the kept pairs (:mod:`rig.detection.pair_motion`), which the joint
solve estimates both line delays from (:func:`calibration.calibrate_stereo`'s
``image_velocities``), and what ``rig.json`` and the summary say of them.

Pairs by index only: with free-running cameras (``--sync auto``, ``frames:N``,
``seconds:S``) the offset estimated from the board's motion, or given, times the right
frames' first rows, while the joint solve takes both cameras' frames as starting together;
the difference of their readouts would go into the offset unmodelled.  With ``--sync
stamps`` and bags the pairs are nearest stamps, not one instant.  Both are refused
(:func:`refusal`).
"""

from __future__ import annotations

from rig.detection.pair_motion import rig_motion, source_times
from rig.detection.synchronized import parse_sync
from rig.detection.view_motion import rolling_warning
from rig.errors import SequenceError
from rig.io.frames import open_stereo

__all__ = ["refusal", "rolling_meta", "rolling_motion", "rolling_prescreen"]


def refusal(sync, bag, prescreen) -> None:
    """Raise a one-line :class:`rig.errors.SequenceError` where a rig's rolling shutter
    cannot be estimated right (the module doc), else nothing."""
    mode = None if sync is None else parse_sync(sync)[0]
    if bag is not None or mode == "stamps":
        raise SequenceError("--rolling-shutter needs frame pairs by index (both cameras' "
                            "frames starting together), not pairs by stamp (--bag, --sync "
                            "stamps): record the cameras synchronized, or calibrate each "
                            "with --images VIDEO --rolling-shutter")
    if mode not in (None, "none"):
        raise SequenceError(f"--rolling-shutter cannot be combined with --sync {sync}: the "
                            "offset of free-running cameras would absorb the difference of "
                            "their readouts, which the rig's solve does not model; calibrate "
                            "each camera with --images VIDEO --rolling-shutter")
    if prescreen not in (None, "auto", "all"):
        raise SequenceError("--rolling-shutter measures the board's motion in the frames "
                            "around each view, which --prescreen PAIRS does not detect: give "
                            "--prescreen all (or leave --prescreen out)")


def rolling_prescreen(prescreen, sync, bag) -> str:
    """``calibrate_rig``'s ``prescreen`` with a rolling shutter: every pair detected (the
    frames around each view are), after :func:`refusal`."""
    refusal(sync, bag, prescreen)
    return "all"


def rolling_motion(det, left, right, side_by_side: bool, fps) -> tuple:
    """``(image_velocities (left, right), motions, stamp sources)`` of the kept pairs of an
    index pass detected with ``neighbours=True``."""
    src = open_stereo(left, right, side_by_side=side_by_side)
    *times, sources = source_times(src, fps)
    motions = rig_motion(det.views, det.neighbours, times)
    return tuple(m.velocities for m in motions), motions, sources


def rolling_meta(meta: dict, warnings: list, stereo, motion: tuple, fps) -> None:
    """Put ``meta["rolling_shutter"]`` of ``rig.json`` (``left``, ``right``: the line delay
    and its σ, how the velocities were measured, where the frame times came from, a
    warning) into ``meta``, and its warnings into ``warnings`` (and ``meta["warnings"]``);
    ``motion`` is :func:`rolling_motion`'s."""
    _, motions, sources = motion
    out = meta["rolling_shutter"] = {}
    for s, side in enumerate(("left", "right")):
        est = getattr(stereo, f"rolling_shutter_{side}")
        given = None if fps is None else fps[s]
        warning = rolling_warning(motions[s], sources[s], given)
        out[side] = {**est.to_dict(), **motions[s].to_dict(), "frame_times": sources[s],
                     "warning": warning}
        if warning:
            warnings.append(f"{side} camera's {warning}")
    if warnings:
        meta["warnings"] = warnings
