"""Whether two streams' stamps pair them: frame i with frame i, by nearest stamp, or not at all.

Where the pass is chosen (:func:`rig.pipeline.calibrate_rig`), the inputs' own stamps can
say that index pairing is wrong (a dropped frame: :func:`index_pairing_breaks`) or that the
cameras run free of each other (:func:`free_running_stamps`); ``--prescreen`` samples stamp
pairs (:func:`sample_stamp_pairs`).  Stamps are seconds on the streams' clock.
"""

from __future__ import annotations

import cv2
import numpy as np

from rig.detection.prescreen import prescreen_stride
from rig.io.frames import CameraFrames, StereoSource
from rig.io.streams import NAME_STAMP_SOURCE, camera_frames, stamp_kind, subset_frames
from rig.stereo.sync import frame_period

__all__ = ["MAX_STAMP_SKEW_PERIODS", "free_running_stamps", "index_pairing_breaks",
           "nearest_stamps", "sample_stamp_pairs"]


#: Pairs by nearest stamp are of one instant when their stamps differ by at most this many
#: left frame periods (median over the pairs); beyond, the cameras run free of each other.
MAX_STAMP_SKEW_PERIODS = 0.1


def nearest_stamps(t_left: np.ndarray, t_right: np.ndarray, tolerance: float) -> dict:
    """``{left frame: right frame}`` of the nearest right stamp within ``tolerance``.

    Parameters
    ----------
    t_left : array, shape (N,)
    t_right : array, shape (M,), M ≥ 1
        Stamps (s) on a common clock.
    tolerance : float
        Largest stamp difference (s).
    """
    t_right = np.asarray(t_right, float)
    partner = {}
    for k, t in enumerate(np.asarray(t_left, float)):
        j = int(np.argmin(np.abs(t_right - t)))
        if abs(t_right[j] - t) <= tolerance:
            partner[k] = j
    return partner


def free_running_stamps(t_left, t_right) -> str | None:
    """Why two streams' stamps are no common instants (None when they are).

    Each left frame is paired with the nearest right stamp within half a left period
    (:func:`nearest_stamps`); a hardware trigger, or one driver stamping both images, gives
    the pairs one stamp (a few ms of jitter at most), two free-running cameras (25 and
    30 fps, or one rate at another phase) stamps a fraction of a period apart: beyond
    ``MAX_STAMP_SKEW_PERIODS`` (median), nearest-stamp pairs are two instants of a moving
    board.

    Returns
    -------
    str or None
        E.g. ``"paired by nearest stamp, the left and right stamps differ by a median of
        6.7 ms (0.20 left frames; 30 and 25 fps)"``.
    """
    tl, tr = np.asarray(t_left, float), np.asarray(t_right, float)
    if len(tl) < 2 or len(tr) < 2:
        return None
    period = frame_period(tl)
    pairs = nearest_stamps(tl, tr, 0.5 * period)
    if not pairs:
        return None
    skew = float(np.median([abs(tr[j] - tl[k]) for k, j in pairs.items()]))
    if skew <= MAX_STAMP_SKEW_PERIODS * period:
        return None
    return (f"paired by nearest stamp, the left and right stamps differ by a median of "
            f"{skew * 1e3:.1f} ms ({skew / period:.2f} left frames; "
            f"{1 / period:.3g} and {1 / frame_period(tr):.3g} fps)")


def sample_stamp_pairs(left: CameraFrames, right: CameraFrames, budget: int, timing: dict):
    """``--prescreen`` for streams paired by stamp (a bag, stamped image folders): every
    ``stride``-th of the nearest-stamp pairs (:func:`rig.detection.prescreen.prescreen_stride`),
    each stream cut to those frames before anything is decoded.

    Returns
    -------
    (CameraFrames, CameraFrames, dict, str)
        The two streams' sampled frames, ``timing`` with the full streams' tolerance (half
        a left period, unless given), and what was sampled.
    """
    period = frame_period(left.times)
    tol = timing.get("tolerance")
    tol = 0.5 * period if tol is None else tol
    pairs = nearest_stamps(left.times, right.times, tol)
    ks = sorted(pairs)
    stride = prescreen_stride(len(ks), budget)
    pick = ks[::stride]
    text = (f"--prescreen: {len(pick)} of the {len(ks)} stamp pairs sampled (one in "
            f"{stride}), frame numbers count the sampled frames")
    return (subset_frames(left, pick), subset_frames(right, sorted({pairs[k] for k in pick})),
            {**timing, "tolerance": tol}, text)


def index_pairing_breaks(src: StereoSource):
    """Why frame i of the left input is not frame i of the right one by their own stamps,
    when both carry stamps on one clock, with the frames read (None when they agree, or
    without such stamps).

    Image folders' stamps (an EuRoC ``data.csv`` or stamps in the file names) are read always;
    videos' container stamps only when their declared frame counts differ (reading them
    decodes the whole video).  The stamps count as one clock when nearest-stamp pairing
    within half a frame pairs at least half the frames: a dropped or an extra frame in one
    stream then breaks index pairing from there on (every later pair would be two instants);
    extra frames at the end of one stream do not (the index pass reports them unpaired).
    Frame i of each within half a frame of each other, but a median fraction of a frame
    apart (:func:`free_running_stamps`: free-running cameras at one rate), break it too.

    Parameters
    ----------
    src : StereoSource
        The two inputs, resolved (:func:`rig.io.frames.open_stereo`).

    Returns
    -------
    (str, (CameraFrames, CameraFrames)) or None
        Why, e.g. ``"both inputs carry stamps (data.csv) and left frame 5 (…) is +50.0 ms
        from right frame 5 (…): 20 left and 19 right frames, paired by stamp"``, and the
        two cameras' frames and stamps (:func:`rig.io.streams.camera_frames`), so that the
        pass in time does not read a video's stamps again.
    """
    cams = (src.left, src.right)
    if all(c.kind == "video" for c in cams):
        counts = []
        for c in cams:
            cap = cv2.VideoCapture(str(c.video))
            counts.append(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
            cap.release()
        if counts[0] == counts[1] and counts[0] > 0:
            return None
    elif not all(c.kind == "images" for c in cams):
        return None
    frames = [camera_frames(cam, side) for cam, side in zip(cams, ("left", "right"), strict=True)]
    kinds = {stamp_kind(f.stamp_source) for f in frames}
    if not kinds <= {"data.csv", NAME_STAMP_SOURCE, "container"} or len(kinds) != 1:
        return None
    # the unit read from file names, once when both sides' are one
    source = "; ".join(dict.fromkeys(f.stamp_source for f in frames))
    tl, tr = (np.asarray(f.times, float) for f in frames)
    if len(tl) < 2 or len(tr) < 1:
        return None
    tol = 0.5 * frame_period(tl)
    n = min(len(tl), len(tr))
    off = np.nonzero(np.abs(tl[:n] - tr[:n]) > tol)[0]
    if not len(off):  # the longer stream's last frames are reported unpaired by index
        skew = free_running_stamps(tl, tr)  # one rate at another phase: refused by the caller
        return None if skew is None else (
            f"both inputs carry stamps ({source}); {skew}", tuple(frames))
    if len(nearest_stamps(tl, tr, tol)) < 0.5 * n:
        return None  # not one clock: index pairing stays (free-running: --sync auto)
    k = int(off[0])
    return (f"both inputs carry stamps ({source}) and left frame {k} "
            f"({frames[0].names[k]}) is {1e3 * (tr[k] - tl[k]):+.1f} ms from right frame {k} "
            f"({frames[1].names[k]}): {len(tl)} left and {len(tr)} right frames, "
            "paired by stamp"), tuple(frames)
