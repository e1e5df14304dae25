"""The pass in time: each camera's stream detected alone, put in time, paired at common instants.

For free-running cameras and bags: each stream is detected alone with its stamps
(:mod:`rig.detection.stream_pass`), the time offset between them is estimated from the
board's motion or given (:mod:`rig.stereo.sync`), and the pairs are made at the left
frames' instants, the right corners interpolated there, or by nearest stamp.  The view
selection is the stereo pass's (:mod:`rig.detection.selection`).
"""

from __future__ import annotations

import numpy as np

from calibration import calibrate_camera
from rig.detection.cross_interpolation import pair_cross
from rig.detection.drops import stereo_drops
from rig.detection.offset_refine import refine_offset
from rig.detection.results import CameraStream, StereoDetections, StereoView
from rig.detection.selection import choose_views, selection_features, view_coverage
from rig.detection.stamp_pairing import nearest_stamps
from rig.detection.stream_pass import detect_stream
from rig.errors import SequenceError, TooFewPairsError, quote
from rig.io.corner_cache import cache_file
from rig.io.frames import CameraFrames
from rig.stereo.sync import (
    SyncError,
    Track,
    board_poses,
    body_velocities,
    estimate_offset,
)
from rig.targets.boards import Board
from rig.targets.pairs import Corners, shared_corners

__all__ = ["SYNC_CONVENTION", "detect_synchronized", "parse_sync"]


SYNC_CONVENTION = "right = left + offset (the right frame stamped t shows the left's t - offset)"


def parse_sync(text: str) -> tuple[str, float]:
    """``auto | none | stamps | frames:N | seconds:S`` to ``(mode, value)``.

    Raises
    ------
    SequenceError
        Anything else (the message lists the forms).
    """
    t = str(text).strip().lower()
    if t in ("auto", "none", "stamps"):
        return t, 0.0
    mode, _, val = t.partition(":")
    try:
        # within a million frames or seconds; float() also reads '1_000' and '١٢'
        if (mode in ("frames", "seconds") and "_" not in val and val.isascii()
                and abs(float(val)) <= 1e6):
            return mode, float(val)
    except ValueError:
        pass
    raise SequenceError(f"--sync {quote(text)}: use auto, none, stamps, frames:N or seconds:S "
                        "(N, S may be fractional and negative, within ±1e6, no underscores; "
                        "right = left + offset)")


def _track(stream: CameraStream) -> Track:
    found = [d.found for d in stream.detections]
    return Track(np.asarray(stream.frames.times, float),
                 [d.ids if ok else np.zeros(0, np.int64)
                  for d, ok in zip(stream.detections, found, strict=True)],
                 [d.corners if ok else np.zeros((0, 2))
                  for d, ok in zip(stream.detections, found, strict=True)])


def _board_velocities(stream: CameraStream, track: Track, board, side: str,
                      n_views: int = 20):
    """A first calibration of one camera (≤ n_views evenly spread frames), then PnP in
    every frame and the board's body-frame velocities (:func:`rig.stereo.sync.body_velocities`)."""
    obj_all = board.object_points()
    found = np.nonzero(track.found())[0]
    if len(found) < 3:
        raise SyncError(f"the board was found in only {len(found)} {side} frames; "
                        "cannot estimate the time offset")
    pick = found[np.unique(np.linspace(0, len(found) - 1, min(n_views, len(found))).astype(int))]
    first = calibrate_camera([obj_all[track.ids[k]] for k in pick],
                             [track.corners[k] for k in pick], stream.image_size)
    rv, tv = board_poses(first.camera, [obj_all[i] for i in track.ids], track.corners)
    x0, x1, y0, y1 = board.extent()
    return body_velocities(track.times, rv, tv, float(np.hypot(x1 - x0, y1 - y0)))


def _nearest_stamp_pairs(left: Track, right: Track, tolerance: float):
    """Pairs by nearest stamp within ``tolerance`` (s): ``(pairs, dropped, partner)``,
    ``partner[left frame] = right frame``."""
    pairs, dropped, used = [], [], nearest_stamps(left.times, right.times, tolerance)
    for k in range(len(left.times)):
        if k not in used:
            dropped.append((k, f"no right frame within {tolerance * 1e3:.1f} ms"))
            continue
        j = used[k]
        if not (len(left.ids[k]) and len(right.ids[j])):
            side = "left" if not len(left.ids[k]) else "right"
            dropped.append((k, f"{side}: no board"))
            continue
        ids, uv_l, uv_r = shared_corners(Corners(left.ids[k], left.corners[k]),
                                         Corners(right.ids[j], right.corners[j]))
        if len(ids) < 4:
            dropped.append((k, f"only {len(ids)} corners seen in both views"))
            continue
        pairs.append((k, ids, uv_l, uv_r))
    return pairs, dropped, used


def detect_synchronized(left: CameraFrames, right: CameraFrames, board: Board,
                        sync: str = "auto", *, tolerance: float | None = None, max_views: int = 40,
                        progress: bool = True, workers: int | None = None,
                        min_pairs: int = 3, out_dir=None, cache: bool = True,
                        cache_path=None, left_out=None, views: str = "design"
                        ) -> StereoDetections:
    """Detect each camera's stream alone, put them in time, and pair them at common instants.

    Parameters
    ----------
    left, right : CameraFrames
        Each camera's frames with their own stamps (:func:`rig.io.streams.camera_frames`,
        :func:`rig.io.streams.bag_frames`).
    board : Board
    sync : str
        ``auto`` (offset from the board's motion, :func:`rig.stereo.sync.estimate_offset`,
        refined by the stereo residuals, :func:`rig.detection.offset_refine.refine_offset`),
        ``frames:N`` (N left frame periods), ``seconds:S``, or ``stamps`` (the stamps are
        already common: nearest stamp within ``tolerance``, no interpolation).  With an
        offset, the right corners are interpolated at the left frames' instants
        (:func:`rig.detection.interpolation.pair_interpolated`: the interpolant chosen by
        its held-out error, instants too jerky or too fast for the offset's σ left out),
        then from both cameras' frames (:func:`rig.detection.cross_interpolation.pair_cross`).
    tolerance : float, optional
        ``stamps`` only: largest stamp difference (s), default half a left frame.
    max_views, progress, workers, min_pairs, out_dir, cache, cache_path
        As :func:`rig.detection.stereo_pass.detect_stereo_sequence`; the cache holds each camera's
        frames alone (as the one-camera pass's), so a second run detects nothing again.
    left_out : rig.io.sizes.LeftOut, optional
        Refused when it leaves anything out (frames of streams put in time have no index).
    views : {"design", "spread"}
        The view selection (:func:`rig.detection.selection.choose_views`).

    Returns
    -------
    StereoDetections
        ``views[i].frame`` is the left frame index; ``sync`` holds the mode, the offset
        (s and left frames) with its 1σ, the convention, the frame rates and the stamps' source
        (and with an offset the interpolant and the instants left out,
        :meth:`rig.detection.interpolation.Interpolation.to_dict`); ``offset_shifts`` how an
        error of the offset moves each view's corners.
    """
    mode, value = parse_sync(sync)
    if left_out is not None and (left_out.exclude or left_out.odd_sizes):  # frames by index only
        raise SequenceError("--exclude and --skip-odd-sizes leave out frame pairs by index; "
                            "with the streams put in time (--sync, --bag) move those frames "
                            "out of the input instead")
    if tolerance is not None and not (np.isfinite(tolerance) and tolerance > 0):
        raise SequenceError(f"the sync tolerance (--sync-tolerance) must be a finite number "
                            f"of seconds above 0, got {float(tolerance):.3g}")
    cache_path = cache_file(out_dir, cache, cache_path)
    streams = [detect_stream(frames, board, workers=workers, progress=progress, side=side,
                             cache_path=cache_path)
               for frames, side in ((left, "left"), (right, "right"))]
    tl, tr = (_track(st) for st in streams)
    period = tl.period
    info = {"mode": mode, "convention": SYNC_CONVENTION, "fps_left": 1.0 / period,
            "fps_right": 1.0 / tr.period, "stamps_left": streams[0].frames.stamp_source,
            "stamps_right": streams[1].frames.stamp_source}
    unpaired: list = []
    interp = None
    if mode == "stamps":
        tol = 0.5 * period if tolerance is None else tolerance
        pairs, dropped, used = _nearest_stamp_pairs(tl, tr, tol)
        partners = set(used.values())
        unpaired = [("right", j, streams[1].frames.names[j]) for j in range(len(tr.times))
                    if j not in partners]
        info["partner"] = {int(k): int(j) for k, j in used.items()}
        info.update(offset_s=0.0, std_s=0.0, tolerance_s=tol,
                    text=f"paired by nearest stamp within {tol * 1e3:.1f} ms")
    else:
        first = None  # a first calibration of the rig, to map each camera into the other
        if mode == "auto":
            t_l, v_l = _board_velocities(streams[0], tl, board, "left")
            t_r, v_r = _board_velocities(streams[1], tr, board, "right")
            est = estimate_offset(t_l, v_l, t_r, v_r, period)
            fine = refine_offset(tl, tr, est.offset, est.std, board.object_points(),
                                 streams[0].image_size, streams[1].image_size, max_views)
            offset, std, first = fine.offset, fine.std, fine.stereo
            how = (f"estimated from the board's motion ({est.offset_frames:+.4f} ± "
                   f"{est.std_frames:.4f}), {fine.message}")
            info["offset_motion_s"], info["std_motion_s"] = est.offset, est.std
        else:
            offset = value * period if mode == "frames" else value
            std, how = 0.0, "given"
        pairs, dropped, interp = pair_cross(tl, tr, offset, std, board.object_points(),
                                            streams[0].image_size, streams[1].image_size,
                                            stereo=first, iterations=1 if first is not None else 2,
                                            max_views=max_views)
        info.update(offset_s=offset, std_s=std, **interp.to_dict(),
                    text=f"right = left {'+' if offset >= 0 else '-'} {abs(offset):.6f} s "
                         f"± {std:.6f} s "
                         f"({offset / period:+.3f} ± {std / period:.3f} left frames, {how}); "
                         f"{interp.text()}")
    info["offset_frames"] = info["offset_s"] / period
    info["std_frames"] = info["std_s"] / period
    det = _stereo_detections(streams, board, pairs, dropped, unpaired, info, max_views,
                             min_pairs, cache_path, views)
    if interp is not None:  # the pairs' instants and how an offset error moves them
        det.offset_shifts = {v.frame: interp.velocity[v.frame] for v in det.views}
        if interp.cross is not None:  # the frames each view's corners are weighted sums of
            det.interp_weights = {v.frame: interp.cross.weights.get(v.frame) for v in det.views}
        for v in det.views:
            t = interp.instants[v.frame]
            v.names = (f"{v.names[0]} at {t:.6f} s (interpolated)" if interp.choice_left
                       else v.names[0], f"right at {t + offset:.6f} s (interpolated)")
    return det


def _stereo_detections(streams, board, pairs, dropped, unpaired, info, max_views,
                       min_pairs, cache_path=None, choice="design") -> StereoDetections:
    """Pairs into :class:`StereoDetections` (view selection as the stereo pass)."""
    sl, sr = streams
    # a detection None: a frame the pre-screening did not look at (rig.detection.sync_prescreen)
    rejected = sorted(dropped + [(k, f"left: {d.reason}") for k, d in enumerate(sl.detections)
                                 if d is not None and not d.found])
    if len(pairs) < min_pairs:
        raise TooFewPairsError(
            f"only {len(pairs)} usable pairs after synchronizing (need {min_pairs}); board in "
            f"{sum(bool(d and d.found) for d in sl.detections)} left and "
            f"{sum(bool(d and d.found) for d in sr.detections)} right frames; {info['text']}")
    obj_all = board.object_points()
    partner = info.pop("partner", None)

    def right_name(k: int) -> str:
        if partner is not None:
            return sr.frames.names[partner[k]]
        return f"right at {sl.frames.times[k] + info['offset_s']:.6f} s (interpolated)"

    views = [StereoView(k, ids, uv_l, uv_r, obj_all[ids], (sl.frames.names[k], right_name(k)))
             for k, ids, uv_l, uv_r in pairs]
    feats = np.array([np.concatenate([selection_features(board, v.ids, v.left, sl.image_size),
                                      selection_features(board, v.ids, v.right, sr.image_size)])
                      for v in views])
    keep, how = choose_views(board, views, feats, max_views, choice,
                             (sl.image_size, sr.image_size))
    kept = [views[k] for k in keep]
    # the right detection of a pair by stamp is its partner's; an interpolated one has none
    dets = {v.frame: (sl.detections[v.frame],
                      None if partner is None else sr.detections[partner[v.frame]])
            for v in kept}
    drops = stereo_drops(board.n_points, kept, dets, rejected, lambda k: sl.frames.names[k])
    return StereoDetections(
        board=board, views=kept, usable=[v.frame for v in views],
        rejected=rejected, unpaired=unpaired, coverage=view_coverage(feats[keep]),
        image_size_left=sl.image_size, image_size_right=sr.image_size,
        n_pairs=len(sl.detections), n_detected=sl.n_detected + sr.n_detected,
        cache_path=cache_path, sync=info, drops=drops, selection=how)
