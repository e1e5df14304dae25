"""What a video container says about its own frames: complete, truncated or missing.

A video cut short (a copy interrupted, a recorder killed) still opens, and
``cv2.VideoCapture`` decodes its last, partial frame without a word: half an image whose
board is "found" 176 px from where it is.  :func:`truncated_frames` finds such frames before
detection, from the container itself where it can (AVI: the RIFF chunk of every frame says
how long it is, so a chunk that runs past the end of the file is a partial frame) and from
the declared frame count otherwise (a container that announces more frames than it holds
is cut short; its last decoded frame is not to be trusted).
"""

from __future__ import annotations

import struct
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rig.errors import MissingFileError, VideoDecodeError

__all__ = ["SEEK_AHEAD", "GreyCapture", "Truncation", "avi_complete_frames", "grey_mapping",
           "open_capture", "open_grey", "read_video_frame", "seek_frame", "truncated_frames",
           "video_length", "video_stamps", "video_truncation"]

_LISTS = (b"RIFF", b"LIST")


@dataclass(frozen=True)
class Truncation:
    """Frames of one video that are not entirely in its file.

    Attributes
    ----------
    first : int
        0-based index of the first partial (or missing) frame; every later frame is too.
    reason : str
        Why, naming the file and the frame.
    """

    first: int
    reason: str


def avi_complete_frames(path: str | Path) -> tuple[int, int | None] | None:
    """Frames of an AVI's first video stream that are wholly in the file.

    Walks the RIFF chunks (``RIFF AVI``/``AVIX``, ``LIST movi`` and their ``NNdc``/``NNdb``
    frame chunks); every other list is skipped by its size.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    (complete, short) or None
        ``complete``: the number of whole frame chunks before the first one that runs past
        the end of the file; ``short``: bytes missing from that one, None when none is
        cut.  None when the file is not a RIFF AVI.
    """
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"AVI ":
            return None
        pos, complete, stream = 12, 0, None
        while pos + 8 <= size:
            f.seek(pos)
            fourcc, length = struct.unpack("<4sI", f.read(8))
            if fourcc in _LISTS:
                f.seek(pos + 8)
                kind = f.read(4)
                if kind in (b"movi", b"AVIX"):
                    pos += 12  # descend: the frames are its children
                    continue
            elif fourcc[2:] in (b"dc", b"db") and fourcc[:2].isdigit():
                stream = stream or fourcc[:2]
                if fourcc[:2] == stream and length > 0:
                    if pos + 8 + length > size:
                        return complete, pos + 8 + length - size
                    complete += 1
            pos += 8 + length + (length & 1)  # chunks are padded to even sizes
        return complete, None


def truncated_frames(path: str | Path, decoded: int, declared: int) -> Truncation | None:
    """The frames of a video that cannot be trusted, if any.

    Parameters
    ----------
    path : str or Path
        The video file.
    decoded : int
        Frames ``cv2.VideoCapture`` decoded from it.
    declared : int
        Its ``CAP_PROP_FRAME_COUNT`` (from the container's header; ≤ 0 when unknown).

    Returns
    -------
    Truncation or None
        None when every decoded frame is whole.
    """
    avi = avi_complete_frames(path)
    if avi is not None:
        complete, short = avi
        if short is not None and complete < decoded:
            return Truncation(complete, (
                f"{path}: frame {complete} is cut short ({short} bytes of it are missing "
                "from the file: a truncated recording), so it was only partly decoded"))
        return None
    if 0 < decoded < declared:
        return Truncation(decoded - 1, (
            f"{path}: the video ends after {decoded} of the {declared} frames its header "
            f"declares (a truncated recording), so its last frame {decoded - 1} may be only "
            "partly decoded"))
    return None


def open_capture(video: Path, threads: int | None = None) -> cv2.VideoCapture:
    """``cv2.VideoCapture`` of a video file, or a one-line error naming it.

    ``threads``: the FFmpeg decoder's threads (default: FFmpeg's choice, one per core).  One
    where the caller keeps the cores busy itself (the stereo pass decodes both videos side by
    side while the workers detect): FFmpeg's frame threads then cost about 17 % more CPU per
    frame (mp4v, 1024×768: 0.72 against 0.87 ms) and save no time.  Where the FFmpeg backend
    does not open the file, it is opened as without ``threads``.
    """
    cap = None
    if threads is not None:
        cap = cv2.VideoCapture(str(video), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, threads])
    if cap is None or not cap.isOpened():
        cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise MissingFileError(
            f"cannot open the video {video} (not a video cv2.VideoCapture can read?)"
        )
    return cap


#: Most grey levels by which a video's luma, mapped by :func:`grey_mapping`, may differ
#: from its decoded BGR frame's grey (``cv2.cvtColor``) …
GREY_TOLERANCE = 2
#: … at this share of the first frame's pixels, or the video is read through BGR.
GREY_SHARE = 0.99

_GREY_MAPPINGS: dict = {}
_QUIET_LOCK = threading.Lock()
_quiet_state = [0, None]  # sections open, the log level before the first


@contextmanager
def _quiet():
    """OpenCV's warnings held back (thread-safe, nestable).  Without the BGR conversion the
    FFmpeg backend warns that it returns the decoder's own format (here its first plane,
    the luma, is what is wanted): at opening, and once at a retrieve whose warning is
    not held back."""
    with _QUIET_LOCK:
        if _quiet_state[0] == 0:
            _quiet_state[1] = cv2.utils.logging.getLogLevel()
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        _quiet_state[0] += 1
    try:
        yield
    finally:
        with _QUIET_LOCK:
            _quiet_state[0] -= 1
            if _quiet_state[0] == 0:
                cv2.utils.logging.setLogLevel(_quiet_state[1])


def _luma_capture(video: Path, threads: int):
    """``cv2.VideoCapture`` of the decoder's output without the BGR conversion."""
    with _quiet():
        return cv2.VideoCapture(str(video), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, threads,
                                                             cv2.CAP_PROP_CONVERT_RGB, 0])


def grey_mapping(video: Path) -> np.ndarray | None:
    """The grey levels (256,) uint8 of the luma values of a video's decoder output, or None
    where its frames are to be read through BGR.

    ``cv2.VideoCapture`` converts each decoded frame to BGR (FFmpeg's swscale, bicubic) and
    the detection converts that to grey: 0.9 ms of a 1.1 ms read of a 1024×768 mp4v frame.
    The decoder's first plane (a YUV video's luma, limited to 16–235 or full range) holds
    that grey already but for its range: the table maps it, learnt from the first frame
    read both ways (each luma level present its mean grey; the others from the line fitted
    through them).  Used where it gives the BGR path's grey within :data:`GREY_TOLERANCE`
    levels at :data:`GREY_SHARE` of the pixels (a grey-scale scene exactly; a colour one
    whose grey is not its luma, a packed RGB or palette format, fails and is read through
    BGR).  Learnt once per file and process.
    """
    key = str(video)
    try:
        st = Path(video).stat()
        key = (key, st.st_size, st.st_mtime_ns)
    except OSError:
        return None
    if key in _GREY_MAPPINGS:
        return _GREY_MAPPINGS[key]
    lut = None
    ref = open_capture(video, threads=1)
    raw = _luma_capture(video, 1)
    try:
        ok_r, bgr = ref.read()
        with _quiet():
            ok_y, y = raw.read() if raw.isOpened() else (False, None)
        if ok_r and ok_y and bgr is not None and y is not None and bgr.ndim == 3 \
                and y.ndim == 2 and y.dtype == np.uint8 and y.shape == bgr.shape[:2]:
            lut = _fitted_mapping(y, cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY))
    finally:
        ref.release()
        raw.release()
    _GREY_MAPPINGS[key] = lut
    return lut


def _fitted_mapping(y: np.ndarray, grey: np.ndarray) -> np.ndarray | None:
    """:func:`grey_mapping`'s table from one frame's luma and grey, or None (no fit)."""
    count = np.bincount(y.ravel(), minlength=256).astype(float)
    total = np.bincount(y.ravel(), weights=grey.ravel().astype(float), minlength=256)
    seen = count > 0
    if seen.sum() < 2:
        return None
    levels = np.arange(256.0)
    a, b = np.polyfit(levels[seen], total[seen] / count[seen], 1, w=np.sqrt(count[seen]))
    lut = np.where(seen, total / np.maximum(count, 1), a * levels + b)
    lut = np.clip(np.round(lut), 0, 255).astype(np.uint8)
    close = np.abs(lut[y].astype(np.int16) - grey) <= GREY_TOLERANCE
    return lut if close.mean() >= GREY_SHARE else None


class GreyCapture:
    """An open video read in grey (uint8 (H, W)) from its decoder's luma
    (:func:`grey_mapping`); ``grab``, ``set``, ``get`` and ``release`` are the
    ``cv2.VideoCapture``'s."""

    def __init__(self, cap, lut: np.ndarray):
        self._cap, self._lut = cap, lut

    def __getattr__(self, name):
        return getattr(self._cap, name)

    def retrieve(self):
        with _quiet():
            ok, y = self._cap.retrieve()
        return (ok, cv2.LUT(y, self._lut)) if ok and y is not None else (ok, y)

    def read(self):
        return self.retrieve() if self._cap.grab() else (False, None)


def open_grey(video: Path, threads: int | None = None):
    """An open video whose ``read()`` gives grey frames: a :class:`GreyCapture` where the
    decoder's luma maps to the BGR path's grey (:func:`grey_mapping`), else the
    ``cv2.VideoCapture`` of :func:`open_capture` (BGR frames, made grey by the caller).
    ``threads``: as :func:`open_capture`'s."""
    lut = grey_mapping(video)
    if lut is not None:
        cap = _luma_capture(video, threads or 0)
        if cap.isOpened():
            return GreyCapture(cap, lut)
        cap.release()
    return open_capture(video, threads)


#: Frames ahead beyond which an open capture is sought to the next wanted frame
#: (:func:`seek_frame`) rather than decoded frame by frame up to it: OpenCV's FFmpeg seek
#: lands on a key frame at least 16 frames before the target and decodes forward from it
#: (a mp4v key frame every 12 frames: about 20 frames decoded per seek).
SEEK_AHEAD = 64


def seek_frame(cap, frame: int) -> bool:
    """Put an open capture at ``frame`` (its next ``read()``) by ``CAP_PROP_POS_FRAMES``.

    Returns
    -------
    bool
        True when the backend says it is there; False when it cannot seek or lands
        elsewhere (the capture's position is then unknown: open it again).
    """
    return bool(cap.set(cv2.CAP_PROP_POS_FRAMES, frame)) \
        and int(round(cap.get(cv2.CAP_PROP_POS_FRAMES))) == frame


def read_video_frame(cap, video: Path, i: int):
    """Frame ``i`` of an open capture (the next one); None at the end of the stream.

    Raises
    ------
    VideoDecodeError
        A frame that does not decode in the middle of the video (frames decode after it),
        or no decodable frame at all.
    """
    ok, frame = cap.read()
    if ok and frame is not None:
        return frame
    # End of stream, or a broken frame in the middle?
    for _ in range(3):
        ok2, f2 = cap.read()
        if ok2 and f2 is not None:
            raise VideoDecodeError(f"{video}: frame {i} cannot be decoded")
    if i == 0:
        raise VideoDecodeError(f"{video}: frame 0 cannot be decoded (no decodable frame)")
    return None


def _packet_stamps(video: Path) -> list[float] | None:
    """The stamps (ms) of a video's encoded packets, in decoding order, read without
    decoding them (``CAP_PROP_FORMAT = -1``, FFmpeg); None where the backend cannot hand out
    packets or hands out none."""
    cap = open_capture(video)
    try:
        if not cap.set(cv2.CAP_PROP_FORMAT, -1):
            return None
        stamps = []
        while cap.grab():
            stamps.append(cap.get(cv2.CAP_PROP_POS_MSEC))
        return stamps or None
    finally:
        cap.release()


def video_length(video: Path) -> int:
    """Frames in a video, counted by reading it to its end.

    The container's declared count is not trusted (:func:`truncated_frames`).  Where the backend
    can hand out the encoded packets (``CAP_PROP_FORMAT = -1``, FFmpeg) they are counted
    without being decoded: 0.003 ms a frame instead of 1.2 ms at 1024×768 (mp4v), which
    was a whole extra decoding pass over a long recording.  Otherwise every frame is decoded.
    """
    packets = _packet_stamps(video)
    if packets:
        return len(packets)
    cap = open_capture(video)  # no packet: count what decodes (and fail below)
    n = 0
    while cap.grab():
        n += 1
    cap.release()
    if n == 0:
        raise VideoDecodeError(f"{video}: frame 0 cannot be decoded (no decodable frame)")
    return n


def video_stamps(video: Path) -> list[float]:
    """Each frame's stamp (s, ``CAP_PROP_POS_MSEC``), in presentation order.

    Read from the encoded packets without decoding them where the backend can
    (:func:`video_length`: 0.3 s instead of 23 s for 3600 frames of 1024×768 mp4v, on a
    loaded machine; the detection then decodes each frame once), sorted, since a video with
    B-frames stores them in decoding order; decoded (``grab()``) otherwise, or where the
    packets' stamps repeat (no usable presentation stamps in the packets).

    Raises
    ------
    VideoDecodeError
        No decodable frame.
    """
    packets = _packet_stamps(video)
    if packets and np.all(np.diff(np.sort(packets)) > 0):
        return [1e-3 * t for t in sorted(packets)]
    cap = open_capture(video)
    times = []
    while cap.grab():
        times.append(cap.get(cv2.CAP_PROP_POS_MSEC) * 1e-3)
    cap.release()
    if not times:
        raise VideoDecodeError(f"{video}: frame 0 cannot be decoded (no decodable frame)")
    return times


def video_truncation(video: Path, n: int) -> Truncation | None:
    """:func:`truncated_frames` of a video that decoded ``n`` frames, against the frame
    count its container declares."""
    cap = open_capture(video)
    declared = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    return truncated_frames(video, n, declared)
