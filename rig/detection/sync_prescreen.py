"""Pre-screening of free-running streams: the pass in time on a sample of each camera's frames.

:func:`rig.detection.synchronized.detect_synchronized` detects every frame of both streams:
the offset's estimate (:func:`rig.stereo.sync.estimate_offset`) and the interpolation of
the right corners at the left instants (:func:`rig.stereo.sync.pair_at_instants`) need
consecutive frames.  :func:`detect_synchronized_sampled` gets them where they are needed,
about ``2 × budget`` frames in all instead of every frame of both streams:

1. *Coarse offset* (``--sync auto`` only): every ``stride``-th frame of each stream
   (about ``budget / 2`` of each; the right stride keeps the left's sampling period) is
   detected and the offset is estimated on the sampled streams, whose frame period is
   ``stride`` frames (the board's velocity averaged over that period, in both cameras
   alike).
2. *Windows*: around sampled left frames that hold the board, in the order of their spread
   over ROS's coverage measures of the left view (:func:`calibration.folds.farthest_point_order`),
   :data:`MIN_WINDOWS` windows of :data:`WINDOW` consecutive left frames (for the offset's
   refinement), then single left frames (each an independent view: consecutive frames are
   near-duplicates whose errors do not average out — with windows of 8 only, 34 views in 6
   windows put the baseline 4σ off), and the right frames around their instants (the
   interpolation's nodes, :data:`rig.stereo.sync.INTERPOLATION_NODES`, and :data:`MARGIN`
   more on each side for the coarse offset's error), as many as the rest of the budget
   pays for.
3. *Offset* (``auto``): estimated again on the windows' full-rate velocities, within
   :data:`REFINE_PERIODS` left frames of the coarse one; with a given offset
   (``frames:N``, ``seconds:S``) step 1 is skipped and the windows go where it says.
4. The windows' left frames are paired as in the full pass (the right corners interpolated,
   the view selection, :func:`rig.detection.synchronized._stereo_detections`); the frames
   not looked at are counted in ``n_skipped``.

Each step decodes the frames it needs (the others are only grabbed): two passes over each
video with ``auto``, one with a given offset.  Stamps in seconds on each camera's timeline.
"""

from __future__ import annotations

import numpy as np

from calibration.folds import farthest_point_order
from rig.detection.prescreen import prescreen_stride
from rig.detection.results import CameraStream, StereoDetections
from rig.detection.selection import selection_features
from rig.detection.stream_pass import detect_stream
from rig.detection.synchronized import (
    SYNC_CONVENTION,
    _board_velocities,
    _stereo_detections,
    _track,
    parse_sync,
)
from rig.io.corner_cache import cache_file
from rig.io.frames import CameraFrames
from rig.stereo.sync import (
    INTERPOLATION_NODES,
    SyncError,
    Track,
    estimate_offset,
    frame_period,
    pair_at_instants,
)
from rig.targets.boards import Board

__all__ = ["MARGIN", "MIN_WINDOWS", "REFINE_PERIODS", "WINDOW", "detect_synchronized_sampled"]

#: Consecutive left frames per window (step 2 of the module doc).
WINDOW = 8
#: Right frames detected beyond the interpolation's nodes on each side of a window.
MARGIN = 2
#: The refined offset is searched within this many left frame periods of the coarse one.
REFINE_PERIODS = 2.0
#: Fewest windows, whatever the budget: the refined offset needs 12 velocities of each
#: camera (:func:`rig.stereo.sync.estimate_offset`), a window gives ``WINDOW − 1``.
MIN_WINDOWS = 6


def _sub_stream(stream: CameraStream, keep: np.ndarray) -> CameraStream:
    """The frames ``keep`` of a stream as a stream of their own (their stamps kept)."""
    frames = CameraFrames(times=np.asarray(stream.frames.times)[keep],
                          stamp_source=stream.frames.stamp_source)
    return CameraStream(frames, [stream.detections[k] for k in keep])


def _full_track(stream: CameraStream) -> Track:
    """:func:`rig.detection.synchronized._track` of a stream with frames not looked at
    (None): those have no board."""
    return _track(CameraStream(stream.frames, [
        d if d is not None else _NOT_LOOKED for d in stream.detections]))


class _NotLooked:
    """A frame the pre-screening did not look at, as a Detection without a board."""

    found = False
    ids = np.zeros(0, np.int64)
    corners = np.zeros((0, 2))
    reason = "not looked at (pre-screening)"


_NOT_LOOKED = _NotLooked()


def _coarse_offset(left: CameraFrames, right: CameraFrames, board: Board, budget: int,
                   detect) -> tuple[float, float, CameraStream, CameraStream]:
    """Step 1: the offset on every ``stride``-th frame of each stream; returns it, its 1σ
    and the two streams with those frames detected."""
    n_l, n_r = len(left.times), len(right.times)
    p_l, p_r = frame_period(left.times), frame_period(right.times)
    s_l = prescreen_stride(n_l, max(1, budget // 2))
    s_r = max(1, int(round(s_l * p_l / p_r)))
    picks = (np.arange(0, n_l, s_l), np.arange(0, n_r, s_r))
    sl, sr = detect(left, "left", set(picks[0].tolist())), \
        detect(right, "right", set(picks[1].tolist()))
    subs = [_sub_stream(st, k) for st, k in zip((sl, sr), picks, strict=True)]
    tracks = [_track(st) for st in subs]
    t_l, v_l = _board_velocities(subs[0], tracks[0], board, "left")
    t_r, v_r = _board_velocities(subs[1], tracks[1], board, "right")
    est = estimate_offset(t_l, v_l, t_r, v_r, s_l * p_l)
    return est.offset, est.std, sl, sr


def _window_frames(sl: CameraStream, right_times: np.ndarray, board: Board, offset: float,
                   budget: int, sampled: np.ndarray) -> tuple[set, set, set]:
    """Step 2: the left and right frames of windows around sampled left frames that hold
    the board, in the order of their spread over the coverage measures: the first
    :data:`MIN_WINDOWS` of :data:`WINDOW` left frames (the offset's refinement), the rest
    of one (each a view of its own), as many as ``budget`` frames pay for.  Returns the
    left frames, the right ones and the dense windows' left frames."""
    n_l, n_r = len(sl.detections), len(right_times)
    found = [int(k) for k in sampled if sl.detections[k] is not None and sl.detections[k].found]
    if found:
        feats = np.array([selection_features(board, sl.detections[k].ids,
                                             sl.detections[k].corners, sl.image_size)
                          for k in found])
        found = [found[j] for j in farthest_point_order(feats, len(found))]
    left, right, dense = set(), set(), set()
    h = INTERPOLATION_NODES // 2 + MARGIN
    times = np.asarray(sl.frames.times)
    for w, k in enumerate(found):
        if len(left) + len(right) >= budget and w >= MIN_WINDOWS:
            break
        size = WINDOW if w < MIN_WINDOWS else 1
        ks = range(max(0, k - size // 2), min(n_l, k - size // 2 + size))
        left.update(ks)
        if size > 1:
            dense.update(ks)
        j0 = int(np.searchsorted(right_times, times[ks[0]] + offset))
        j1 = int(np.searchsorted(right_times, times[ks[-1]] + offset))
        right.update(range(max(0, j0 - h), min(n_r, j1 + h)))
    return left, right, dense


def detect_synchronized_sampled(left: CameraFrames, right: CameraFrames, board: Board,
                                sync: str = "auto", *, budget: int = 640,
                                max_views: int = 40, progress: bool = True,
                                workers: int | None = None, min_pairs: int = 3,
                                out_dir=None, cache: bool = True, cache_path=None,
                                views: str = "design", left_out=None) -> StereoDetections:
    """:func:`rig.detection.synchronized.detect_synchronized` on about ``2 × budget``
    frames of the two streams (module doc).

    Parameters
    ----------
    left, right : CameraFrames
        With their stamps.
    board : Board
    sync : str
        ``auto``, ``frames:N`` or ``seconds:S`` (``stamps`` pairs by stamp: sampled by
        :func:`rig.detection.stamp_pairing.sample_stamp_pairs` instead).
    budget : int
        About how many frames of each stream to detect.
    max_views, progress, workers, min_pairs, out_dir, cache, cache_path, views, left_out
        As :func:`~rig.detection.synchronized.detect_synchronized`.

    Returns
    -------
    StereoDetections
        As :func:`~rig.detection.synchronized.detect_synchronized`'s, with ``n_skipped`` (the
        left frames not looked at) and ``sync["prescreen"]`` (what was sampled).

    Raises
    ------
    SyncError, SequenceError, TooFewPairsError
    """
    mode, value = parse_sync(sync)
    if mode not in ("auto", "frames", "seconds"):
        raise ValueError(f"sampled pass in time: sync auto, frames:N or seconds:S, got {sync}")
    if left_out is not None and (left_out.exclude or left_out.odd_sizes):
        raise SyncError("--exclude and --skip-odd-sizes leave out frame pairs by index; "
                        "with the streams put in time (--sync) move those frames out of the "
                        "input instead")
    cache_path = cache_file(out_dir, cache, cache_path)
    p_l = frame_period(left.times)
    streams: dict[str, CameraStream] = {}

    def detect(frames, side, only):
        """Detect the frames ``only`` not yet looked at; the stream with all so far."""
        prev = streams.get(side)
        st = detect_stream(frames, board, workers=workers, progress=progress, side=side,
                           cache_path=cache_path, only=only - _looked(prev))
        if prev is not None:
            st.detections = [d if d is not None else p
                             for d, p in zip(st.detections, prev.detections, strict=True)]
            st.n_detected += prev.n_detected
        streams[side] = st
        return st

    n_l = len(left.times)
    if mode == "auto":
        coarse, coarse_std, sl, _ = _coarse_offset(left, right, board, budget, detect)
        sampled = np.arange(0, n_l, prescreen_stride(n_l, max(1, budget // 2)))
        spent = budget  # half a budget of each stream
    else:
        coarse, coarse_std = (value * p_l if mode == "frames" else value), 0.0
        sampled = np.arange(0, n_l, prescreen_stride(n_l, max(1, budget // 2)))
        sl = detect(left, "left", set(sampled.tolist()))
        spent = len(sampled)
    wl, wr, dense = _window_frames(sl, np.asarray(right.times), board, coarse,
                                   2 * budget - spent, sampled)
    sl = detect(left, "left", wl)
    sr = detect(right, "right", wr)
    tl_win = _full_track(CameraStream(sl.frames, [d if k in wl else None
                                                  for k, d in enumerate(sl.detections)]))
    tr = _full_track(sr)
    if mode == "auto":
        t_l, v_l = _window_velocities(sl, dense, board, "left")
        t_r, v_r = _window_velocities(sr, wr, board, "right")
        est = estimate_offset(t_l, v_l, t_r - coarse, v_r, p_l,
                              max_offset=REFINE_PERIODS * p_l)
        offset, std = coarse + est.offset, est.std
        how = "estimated from the board's motion"
    else:
        offset, std, how = coarse, 0.0, "given"
    pairs, dropped = pair_at_instants(tl_win, tr, offset)
    looked_l, looked_r = (sum(d is not None for d in st.detections) for st in (sl, sr))
    text = (f"pre-screened: {looked_l} of {n_l} left and {looked_r} of {len(right.times)} "
            f"right frames looked at ({len(wl)} left frames around sampled ones, "
            f"{len(dense)} of them in windows of {WINDOW}, the right ones around their "
            "instants"
            + (f"; coarse offset {coarse / p_l:+.2f} ± {coarse_std / p_l:.2f} frames on every "
               f"{prescreen_stride(n_l, max(1, budget // 2))}-th frame" if mode == "auto"
               else "") + "); --prescreen all looks at every frame")
    info = {"mode": mode, "convention": SYNC_CONVENTION, "fps_left": 1.0 / p_l,
            "fps_right": 1.0 / frame_period(right.times),
            "stamps_left": left.stamp_source, "stamps_right": right.stamp_source,
            "offset_s": offset, "std_s": std,
            "text": f"right = left {'+' if offset >= 0 else '-'} {abs(offset):.6f} s "
                    f"± {std:.6f} s ({offset / p_l:+.3f} ± {std / p_l:.3f} left frames, "
                    f"{how}); right corners interpolated at the left frames' instants; "
                    + text,
            "prescreen": text}
    info["offset_frames"] = offset / p_l
    info["std_frames"] = std / p_l
    det = _stereo_detections((sl, sr), board, pairs, dropped, [], info, max_views,
                             min_pairs, cache_path, views)
    det.n_skipped = n_l - looked_l
    return det


def _looked(stream: CameraStream | None) -> set:
    """Frames of a stream already looked at (detected, or from the cache)."""
    if stream is None:
        return set()
    return {k for k, d in enumerate(stream.detections) if d is not None}


def _window_velocities(stream: CameraStream, frames: set, board: Board, side: str):
    """The board's velocities at full rate within the windows' frames (gaps between
    windows are no intervals: :func:`rig.stereo.sync.body_velocities`)."""
    keep = np.array(sorted(frames))
    sub = _sub_stream(stream, keep)
    return _board_velocities(sub, _track(sub), board, side)
