"""Stereo sequences: loading, a parallel detection pass, caching and view selection.

Inputs (:func:`open_stereo`)
----------------------------
- two image folders or globs (``left/``, ``"cap/left*.png"``) or lists of paths: the names
  are sorted naturally (``left2`` < ``left10``) and paired by index;
- two video files (anything ``cv2.VideoCapture`` reads: mp4, avi, mkv, ...), paired by
  frame index;
- one side-by-side video (``side_by_side=True``): the left half of each frame is the left
  camera.

Frames beyond the shorter sequence are *unpaired*: reported in
:attr:`StereoDetections.unpaired`, never silently dropped.

Detection pass (:func:`detect_stereo_sequence`)
------------------------------------------------
Every pair goes through :func:`rig.targets.detect.detect` on worker processes (forked on
Linux, threads elsewhere; one per core; OpenCV's own threading is set to 1 during the pass)
behind a tqdm bar.  A pair
is rejected, with its reason, when either view is blurred (variance of the Laplacian below
``settings.blur_threshold``, default :data:`rig.targets.detect.DEFAULT_BLUR_THRESHOLD`) or lacks the
board, or when the two views share too few corners.  Results are cached in
``<out_dir>/detections_cache.json`` keyed by the SHA-1 of each frame's file content (for
videos: of the video file, plus the frame index), the board spec and the detector settings,
so a second run on the same sequence detects nothing again.

Before detection, a truncated video's partial last frame (:mod:`rig.io.video`) is dropped
with a reason naming the file and the frame, and the image sizes are compared from the
files' headers (:mod:`rig.io.imageheader`; from the decoded image for other formats), so that
one frame of another size is refused before it is searched for the board.

View selection
--------------
Of the usable pairs at most ``max_views`` (default 40) are kept, chosen by greedy
farthest-point sampling in the 8-D space of the X, Y, size and skew of the board in both
images, the four measures of ROS ``camera_calibration`` (X, Y: centroid of the board's
outer corners over the image size; size: √(board area / image area); skew:
``min(1, 2 |π/2 − angle at the top-right corner|)``), each scaled by ROS's target range
(0.7, 0.7, 0.4, 0.5).  :attr:`StereoDetections.coverage` reports, per camera and measure,
the min, max and ``progress = min(1, (max − min) / range)`` over the kept views, as ROS's
bars.

Errors are :class:`SequenceError` (a ``ValueError``) subclasses.
"""

from __future__ import annotations

import fcntl
import glob as globmod
import hashlib
import json
import multiprocessing
import os
import re
import sys
from concurrent.futures import (
    FIRST_COMPLETED,
    Executor,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from calibration.folds import farthest_point_order
from rig.errors import (
    BoardNotFoundError,
    ImageSizeError,
    MissingFileError,
    SequenceError,
    TooFewPairsError,
    VideoDecodeError,
)
from rig.io import jsontext
from rig.io.atomic import atomic_write_text
from rig.io.imageheader import image_size_from_header
from rig.io.prescreen import Prescreen, StillGate, prescreen_stride
from rig.io.video import truncated_frames
from rig.stereo.view_design import a_optimal_order, scale_weights, stereo_view_information
from rig.targets.boards import Board, ChessBoard, parse_board
from rig.targets.detect import (
    MAX_MOVE,
    MAX_SYMMETRY_RADIUS,
    MIN_CHESSBOARD_CORNERS,
    Detection,
    DetectorSettings,
    detect,
    neighbour_spacing,
    rough_detection,
)

__all__ = [
    "BoardNotFoundError",
    "ImageSizeError",
    "MissingFileError",
    "SequenceError",
    "StereoDetections",
    "StereoSource",
    "StereoView",
    "TooFewPairsError",
    "VideoDecodeError",
    "CameraDetections",
    "CACHE_NAME",
    "cache_file",
    "cached_frames",
    "camera_frame_keys",
    "store_frames",
    "CameraView",
    "detect_camera_sequence",
    "detect_stereo_sequence",
    "natural_key",
    "open_stereo",
    "select_views",
    "view_coverage",
    "view_features",
]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")
#: ROS camera_calibration's target ranges of X, Y, size and skew.
ROS_RANGES = {"X": 0.7, "Y": 0.7, "size": 0.4, "skew": 0.5}
CACHE_NAME = "detections_cache.json"


# --------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------
# Sources
# --------------------------------------------------------------------------------------


def natural_key(name: str):
    """Sort key splitting digit runs, so that ``left2`` < ``left10``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", str(name))]


def _sha1_file(path: Path) -> str:
    h = hashlib.sha1()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except OSError as e:
        raise MissingFileError(f"cannot read {path}: {e.strerror}") from None
    return h.hexdigest()


@dataclass
class _Camera:
    """One camera's frames: a sorted list of image files or a video (or half of one)."""

    kind: str  # "images" or "video"
    paths: list[Path] = field(default_factory=list)
    video: Path | None = None
    half: str | None = None  # "left"/"right" for side-by-side videos
    _hash: str | None = None

    def name(self, i: int) -> str:
        if self.kind == "images":
            return str(self.paths[i])
        return f"{self.video}#{i}" + (f" ({self.half} half)" if self.half else "")

    def frame_keys(self, n: int) -> list[str]:
        if self.kind == "images":
            return [_sha1_file(p) for p in self.paths[:n]]
        if self._hash is None:
            self._hash = _sha1_file(self.video)
        suffix = f":{self.half}" if self.half else ""
        return [f"{self._hash}:{i}{suffix}" for i in range(n)]


def _resolve_camera(spec, side: str) -> _Camera:
    if isinstance(spec, list | tuple):
        paths = [Path(p) for p in spec]
        for p in paths:
            if not p.is_file():
                raise MissingFileError(f"{side} image {p} does not exist")
        return _Camera("images", sorted(paths, key=lambda p: natural_key(p.name)))
    text = str(spec)
    p = Path(text)
    if any(ch in text for ch in "*?["):
        paths = [Path(q) for q in globmod.glob(text) if Path(q).is_file()]
        if not paths:
            raise MissingFileError(f"the {side} pattern {text!r} matches no file")
        return _Camera("images", sorted(paths, key=lambda q: natural_key(q.name)))
    if p.is_dir():
        paths = [q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_EXTENSIONS]
        if not paths and (p / "data.csv").is_file() and (p / "data").is_dir():
            return _resolve_camera(p / "data", side)  # an EuRoC/ASL camera folder (cam0/)
        if not paths:
            raise MissingFileError(
                f"the {side} folder {p} holds no image ({', '.join(IMAGE_EXTENSIONS)})"
            )
        return _Camera("images", sorted(paths, key=lambda q: natural_key(q.name)))
    if not p.exists():
        raise MissingFileError(f"the {side} input {p} does not exist")
    if p.suffix.lower() in IMAGE_EXTENSIONS:
        return _Camera("images", [p])
    return _Camera("video", video=p)


@dataclass
class StereoSource:
    """A pair of frame sequences (see :func:`open_stereo`).

    Attributes
    ----------
    left, right : _Camera
    side_by_side : bool
    """

    left: _Camera
    right: _Camera
    side_by_side: bool = False

    def counts(self) -> tuple[int, int]:
        """Frame counts of the left and right sequences (decodes videos once)."""
        nl = len(self.left.paths) if self.left.kind == "images" else _video_length(self.left)
        if self.side_by_side:
            return nl, nl
        nr = len(self.right.paths) if self.right.kind == "images" else _video_length(self.right)
        return nl, nr


def open_stereo(left, right=None, *, side_by_side: bool = False) -> StereoSource:
    """Resolve the inputs of a stereo sequence.

    Parameters
    ----------
    left : str, Path or list of paths
        Folder of images, glob pattern, list of image files, or video file.
    right : same, optional
        The right camera's; omitted with ``side_by_side``.
    side_by_side : bool
        ``left`` is one video holding both views side by side (left view in the left half).

    Returns
    -------
    StereoSource

    Raises
    ------
    MissingFileError
    """
    if side_by_side:
        if right is not None:
            raise SequenceError("give one side-by-side video, or a left and a right input")
        cam = _resolve_camera(left, "side-by-side")
        if cam.kind != "video":
            raise SequenceError(f"side_by_side needs a video file, got images at {left}")
        return StereoSource(_Camera("video", video=cam.video, half="left"),
                            _Camera("video", video=cam.video, half="right"), True)
    if right is None:
        raise SequenceError(
            "give the right camera's images or video too, or side_by_side=True for one "
            "video holding both views"
        )
    return StereoSource(_resolve_camera(left, "left"), _resolve_camera(right, "right"))


def _open_capture(cam: _Camera) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(str(cam.video))
    if not cap.isOpened():
        raise MissingFileError(
            f"cannot open the video {cam.video} (not a video cv2.VideoCapture can read?)"
        )
    return cap


def _read_video_frame(cap, cam: _Camera, i: int, declared: int):
    ok, frame = cap.read()
    if ok and frame is not None:
        return frame
    # End of stream, or a broken frame in the middle?
    for _ in range(3):
        ok2, f2 = cap.read()
        if ok2 and f2 is not None:
            raise VideoDecodeError(f"{cam.video}: frame {i} cannot be decoded")
    if i == 0:
        raise VideoDecodeError(f"{cam.video}: frame 0 cannot be decoded (no decodable frame)")
    return None


def _video_length(cam: _Camera) -> int:
    """Frames in a video, counted by reading it to its end.

    The container's declared count is not trusted (:mod:`rig.io.video`).  Where the backend
    can hand out the encoded packets (``CAP_PROP_FORMAT = -1``, FFmpeg) they are counted
    without being decoded: 0.003 ms a frame instead of 1.2 ms at 1024×768 (mp4v), which
    was a whole extra decoding pass over a long recording.  Otherwise every frame is decoded.
    """
    cap = _open_capture(cam)
    n = 0
    if cap.set(cv2.CAP_PROP_FORMAT, -1):
        while cap.grab():
            n += 1
        cap.release()
        if n:
            return n
        cap = _open_capture(cam)  # no packet: count what decodes (and fail below)
    while cap.grab():
        n += 1
    cap.release()
    if n == 0:
        raise VideoDecodeError(f"{cam.video}: frame 0 cannot be decoded (no decodable frame)")
    return n


def _truncation(cam: _Camera, n: int):
    """:func:`rig.io.video.truncated_frames` of a video camera that decoded ``n`` frames,
    against the frame count its container declares."""
    cap = _open_capture(cam)
    declared = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    return truncated_frames(cam.video, n, declared)


def _truncated_pairs(src: StereoSource, counts: list[int], n_pairs: int) -> dict[int, str]:
    """``{frame: reason}`` of the pairs with a partial (truncated) video frame, to drop.

    See :func:`rig.io.video.truncated_frames`; a side-by-side video is looked at once.
    """
    out: dict[int, str] = {}
    seen = set()
    for side, cam, n in (("left", src.left, counts[0]), ("right", src.right, counts[1])):
        if cam.kind != "video" or cam.video in seen:
            continue
        seen.add(cam.video)
        trunc = _truncation(cam, n)
        if trunc is None:
            continue
        who = "both" if src.side_by_side else side
        out.setdefault(trunc.first, f"{who}: {trunc.reason}; dropped")
        for i in range(trunc.first + 1, n_pairs):
            out.setdefault(i, f"{who}: frame {i} of {cam.video} follows the partial frame "
                           f"{trunc.first}; dropped")
    return out


def _split(frame: np.ndarray, half: str | None, cam: _Camera) -> np.ndarray:
    if frame.ndim == 3:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if half is None:
        return frame
    w = frame.shape[1]
    if w % 2:
        raise SequenceError(f"side-by-side video {cam.video} has an odd width {w}")
    return frame[:, : w // 2] if half == "left" else frame[:, w // 2:]


def read_image(path: Path) -> np.ndarray:
    """A grey image file (uint8 (H, W)); a one-line error names a missing or unreadable one."""
    if not path.is_file():
        raise MissingFileError(f"image {path} does not exist")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise MissingFileError(f"cannot read the image {path} (corrupt or not an image): "
                               "remove it from the input, or export it again")
    return img


# --------------------------------------------------------------------------------------
# Worker side
# --------------------------------------------------------------------------------------


#: The start method of the detection pass's worker processes: ``fork`` where the platform
#: has it (Linux), else None (worker threads, :func:`_pool`).
_FORK = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else None


def _pool(n_workers: int) -> Executor:
    """Workers for the detection pass: forked processes on Linux, else threads.

    Our grid finder and refinement are numpy code that holds the GIL most of the time, so
    threads ran a pass at about 1.5 of 2 cores; processes use both.  They are forked (no
    ``__main__`` guard is needed in the caller's script, nothing is imported again), all of
    them here, before the caller opens a video, with OpenCV set to one thread by the caller
    (:func:`_run_pass`): the children inherit no decoder and no OpenCV thread pool, the
    two things a fork could leave half copied.  The tasks and results are pickled (the
    images, about a millisecond each).  Elsewhere, threads: OpenCV releases the GIL in
    ``imread``, the decoders and its own detectors.
    """
    if _FORK is None or multiprocessing.current_process().daemon:  # a daemon has no children
        return ThreadPoolExecutor(max_workers=n_workers, thread_name_prefix="rig-detect")
    ex = ProcessPoolExecutor(max_workers=n_workers, mp_context=_FORK)
    ex.submit(int).result()  # forks every worker now (the fork start method starts them all)
    return ex


def _header_sizes(cam: _Camera, side: str, frames) -> tuple[tuple[int, int], int] | None:
    """The size the image files of ``cam`` declare in their headers, and how many declare
    one (:func:`check_one_size`: every odd file named, before anything is decoded); frames
    of a format whose header is not read are checked after decoding (:func:`_detect_pair`).
    """
    if cam.kind != "images":
        return None
    sizes = [image_size_from_header(cam.paths[i]) for i in frames]
    size = check_one_size([str(cam.paths[i]) for i in frames], sizes, f"{side} images")
    n = sum(s is not None for s in sizes)
    return (size, n) if n else None


def _task_images(left, right, expect):
    """The grey images of a pair task (read when paths), each of the size expected (or an
    :class:`ImageSizeError` naming the file, before the costly detection)."""
    gl = read_image(left) if isinstance(left, Path) else left
    gr = read_image(right) if isinstance(right, Path) else right
    for side, img, path, ref in (("left", gl, left, expect[0]), ("right", gr, right, expect[1])):
        size = (img.shape[1], img.shape[0])
        if ref is not None and isinstance(path, Path) and size != ref[0]:
            raise _odd_sizes_error([(str(path), size)], ref[1] + 1, ref[0], f"{side} images")
    return gl, gr


def _detect_pair(task):
    """Worker: (index, left image or path, right image or path, board spec, settings,
    expected (size, name) of the left and right images or None)."""
    i, left, right, spec, settings, expect = task
    board = parse_board(spec)
    gl, gr = _task_images(left, right, expect)
    return i, detect(gl, board, settings), detect(gr, board, settings)


def _scan_pair(task):
    """Worker: the rough detections (:func:`rough_detection`) of a pair; the task is
    :func:`_detect_pair`'s."""
    i, left, right, spec, settings, expect = task
    board = parse_board(spec)
    gl, gr = _task_images(left, right, expect)
    return i, rough_detection(gl, board, settings), rough_detection(gr, board, settings)


def _verify_pair(task):
    """Worker: (index, left image, right image, board spec, settings, (left, right) rough
    corners): the pair's detections from its rough corners (:func:`detect`'s ``start``)."""
    i, gl, gr, spec, settings, (start_l, start_r) = task
    board = parse_board(spec)
    return (i, detect(gl, board, settings, start=start_l),
            detect(gr, board, settings, start=start_r))


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


@dataclass
class StereoView:
    """One kept view: the corners seen in both images.

    Attributes
    ----------
    frame : int
        Index of the pair in the sequence.
    ids : array, shape (M,)
        Corner ids (into ``board.object_points()``) seen in both views.
    left, right : array, shape (M, 2)
        Their pixels in the left and right images.
    object_points : array, shape (M, 3)
    names : (str, str)
        Left and right frame names (file or ``video#index``).
    """

    frame: int
    ids: np.ndarray
    left: np.ndarray
    right: np.ndarray
    object_points: np.ndarray
    names: tuple[str, str] = ("", "")


@dataclass
class StereoDetections:
    """Result of :func:`detect_stereo_sequence`.

    Attributes
    ----------
    board : Board
    views : list of StereoView
        The kept (selected) views, in frame order.
    usable : list of int
        Every frame whose pair was usable (before selection).
    rejected : list of (int, str)
        ``(frame, reason)`` of the rejected pairs.
    unpaired : list of (str, int, str)
        ``(side, index, name)`` of frames without a partner in the other sequence.
    coverage : dict
        ``{"left": {"X": {...}, "Y": ..., "size": ..., "skew": ...}, "right": ...,
        "n_views": int}``, each measure ``{"min", "max", "progress"}``.
    image_size_left, image_size_right : (int, int)
    n_pairs : int
    cache_path : Path or None
    n_detected : int
        Pairs actually detected in this run.
    n_skipped : int
        Pairs the pre-screening left undetected (:mod:`rig.io.prescreen`).
    n_unverified : int
        Pairs the pre-screening scanned, where the board's rough corners were found in both
        views, but that the view selection did not need: not verified (neither usable nor
        rejected; :func:`rig.targets.detect.rough_detection`).
    n_cached : int
        Pairs whose detections came from the cache.
    """

    board: Board
    views: list[StereoView]
    usable: list[int]
    rejected: list[tuple[int, str]]
    unpaired: list[tuple[str, int, str]]
    coverage: dict
    image_size_left: tuple[int, int]
    image_size_right: tuple[int, int]
    n_pairs: int
    cache_path: Path | None = None
    n_detected: int = 0
    n_skipped: int = 0
    n_unverified: int = 0
    n_cached: int = 0
    #: How the streams were put in time (:func:`rig.pipeline.detect_synchronized`), or None.
    sync: dict | None = None

    @property
    def frames(self) -> list[int]:
        return [v.frame for v in self.views]

    def summary(self) -> str:
        lines = [
            f"{self.n_pairs} pairs, {len(self.usable)} usable, {len(self.views)} kept, "
            f"{len(self.rejected)} rejected, {len(self.unpaired)} unpaired "
            f"({self.n_detected} detected"
            + (f", {self.n_cached} from the cache" if self.n_cached else "")
            + (f", {self.n_skipped} skipped by the pre-screening" if self.n_skipped else "")
            + (f", {self.n_unverified} with the board scanned but not needed by the view "
               "selection" if self.n_unverified else "") + ")"
        ]
        for cam in ("left", "right"):
            c = self.coverage.get(cam, {})
            lines.append(f"  {cam}: " + "  ".join(
                f"{k} {v['min']:.2f}–{v['max']:.2f} ({100 * v['progress']:.0f}%)"
                for k, v in c.items()))
        for f, r in self.rejected[:10]:
            lines.append(f"  rejected frame {f}: {r}")
        if len(self.rejected) > 10:
            lines.append(f"  ... and {len(self.rejected) - 10} more rejected")
        for side, i, name in self.unpaired[:10]:
            lines.append(f"  unpaired {side} frame {i}: {name}")
        if self.sync:
            lines.append("  sync: " + self.sync["text"])
        return "\n".join(lines)


# --------------------------------------------------------------------------------------
# View measures and selection
# --------------------------------------------------------------------------------------


def view_features(board: Board, ids: np.ndarray, uv: np.ndarray,
                  image_size: tuple[int, int]) -> np.ndarray:
    """ROS-style measures ``(X, Y, size, skew)`` of a board in one image.

    The board's outer corners (of :meth:`Board.pattern_extent`) are mapped into the image
    by the homography of the detected corners.

    Parameters
    ----------
    board : Board
    ids : array, shape (M,)
    uv : array, shape (M, 2)
    image_size : (int, int)

    Returns
    -------
    features : array, shape (4,)
    """
    obj = board.object_points()[ids][:, :2]
    H, _ = cv2.findHomography(obj.astype(np.float64), uv.astype(np.float64), 0)
    if isinstance(board, ChessBoard):
        x0, x1, y0, y1 = 0.0, (board.cols - 1) * board.square, 0.0, (board.rows - 1) * board.square
    else:
        x0, x1, y0, y1 = board.pattern_extent()
    outer = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
    if H is None:
        quad = np.array([uv.min(0), [uv[:, 0].max(), uv[:, 1].min()], uv.max(0),
                         [uv[:, 0].min(), uv[:, 1].max()]])
    else:
        quad = cv2.perspectiveTransform(outer.reshape(-1, 1, 2), H).reshape(4, 2)
    w, h = image_size
    cx, cy = quad.mean(axis=0)
    area = abs(cv2.contourArea(quad.astype(np.float32)))
    size = np.sqrt(area / (w * h))
    a = quad[0] - quad[1]
    b = quad[2] - quad[1]
    ang = np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12), -1, 1))
    skew = min(1.0, 2.0 * abs(np.pi / 2 - ang))
    return np.array([cx / w, cy / h, size, skew])


def selection_features(board: Board, ids: np.ndarray, uv: np.ndarray,
                       image_size: tuple[int, int]) -> np.ndarray:
    """:func:`view_features` over their ROS ranges (``ROS_RANGES``), shape (4,): the
    measures :func:`select_views` spreads the kept views over (a stereo view: the left
    camera's then the right one's)."""
    scale = np.array([ROS_RANGES[k] for k in ("X", "Y", "size", "skew")])
    return view_features(board, ids, uv, image_size) / scale


def select_views(features: np.ndarray, max_views: int) -> np.ndarray:
    """Greedy farthest-point subset of views.

    Parameters
    ----------
    features : array, shape (V, F)
        Already scaled (e.g. by ROS's ranges).
    max_views : int

    Returns
    -------
    indices : array, shape (min(V, max_views),)
        Sorted indices of the chosen views.
    """
    V = len(features)
    if V <= max_views:
        return np.arange(V)
    return np.sort(farthest_point_order(features, max_views))


def view_coverage(feats: np.ndarray, cameras: tuple[str, ...] = ("left", "right")) -> dict:
    """Per camera and ROS measure ``{min, max, progress}`` of the kept views.

    ``feats`` (V, 4 × len(cameras)) are :func:`selection_features` (the measures over their
    ROS ranges); ``min`` and ``max`` are the measures themselves (X, Y in image widths and
    heights, size and skew as :func:`view_features`), ``progress = min(1, (max − min) /
    range)`` as ROS's bars.
    """
    out = {}
    for cam, off in zip(cameras, range(0, 4 * len(cameras), 4), strict=True):
        c = {}
        for j, name in enumerate(("X", "Y", "size", "skew")):
            col = feats[:, off + j] if len(feats) else np.zeros(1)
            lo, hi = float(col.min()), float(col.max())
            r = ROS_RANGES[name]
            c[name] = {"min": lo * r, "max": hi * r, "progress": min(1.0, hi - lo)}
        out[cam] = c
    out["n_views"] = int(len(feats))
    return out


# --------------------------------------------------------------------------------------
# Diagnostics when the board is never found
# --------------------------------------------------------------------------------------


def _what_is_seen(img: np.ndarray, board: Board) -> list[str]:
    seen = []
    if isinstance(board, ChessBoard):
        c, r = board.cols, board.rows
        tried = set()
        for cc, rr in ((c - 1, r - 1), (c + 1, r + 1), (c - 1, r), (c, r - 1), (c + 1, r),
                       (c, r + 1), (c - 2, r - 2)):
            if cc < 3 or rr < 3 or (cc, rr) in tried:
                continue
            tried.add((cc, rr))
            ok, _ = cv2.findChessboardCorners(
                img, (cc, rr), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_FAST_CHECK)
            if ok:
                seen.append(f"a {cc}×{rr} chessboard (inner corners): try "
                            f"chessboard:{cc}x{rr}:{board.square:g}")
                break
    for name in ("DICT_4X4_50", "DICT_5X5_100", "DICT_6X6_250", "DICT_ARUCO_ORIGINAL"):
        det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)))
        _, ids, _ = det.detectMarkers(img)
        if ids is not None and len(ids) >= 2:
            seen.append(f"{len(ids)} ArUco markers of {name} (a ChArUco board? try "
                        f"charuco:COLSxROWS:SQUARE:MARKER:{name})")
            break
    _, mask = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    n_quads = 0
    for ct in contours:
        if cv2.contourArea(ct) < 30:
            continue
        poly = cv2.approxPolyDP(ct, 0.06 * cv2.arcLength(ct, True), True)
        n_quads += len(poly) == 4 and cv2.isContourConvex(poly)
    seen.append(f"{n_quads} dark quadrilaterals")
    seen.append(f"mean grey {img.mean():.0f}, variance of Laplacian "
                f"{cv2.Laplacian(img, cv2.CV_64F).var():.0f}")
    return seen


# --------------------------------------------------------------------------------------
# The pass
# --------------------------------------------------------------------------------------


def _empty_cache() -> dict:
    return {"version": 1, "pairs": {}, "videos": {}, "frames": {}}


def _cache_warning(path: Path, why: str) -> None:
    """One line on stderr: a bad cache costs a detection pass, it is not an error."""
    print(f"warning: {path}: {why}", file=sys.stderr)


def _load_cache(path: Path | None, warn: bool = True) -> dict:
    """The detection cache at ``path``; empty (with a warning naming the file) when it is
    missing, unreadable or malformed, so that it is rebuilt rather than trusted."""
    if path is None or not path.is_file():
        return _empty_cache()
    try:
        data = jsontext.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # UnicodeDecodeError and JSONDecodeError included
        if warn:
            _cache_warning(path, f"unreadable detection cache ignored ({exc}); it is rebuilt")
        return _empty_cache()
    if not (isinstance(data, dict) and data.get("version") == 1
            and isinstance(data.setdefault("pairs", {}), dict)
            and isinstance(data.setdefault("videos", {}), dict)
            and isinstance(data.setdefault("frames", {}), dict)):
        if warn:
            _cache_warning(path, "not a detection cache of this version; ignored and rebuilt")
        return _empty_cache()
    bad = [k for k, v in data["videos"].items()
           if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0)]
    for k in bad:
        del data["videos"][k]
    return data


def _cached_detection(entry, n_points: int) -> Detection | None:
    """The detection of a cache entry, or None when it is malformed (ids outside the board,
    corners and ids of different lengths, ...): such an entry is detected again."""
    try:
        d = Detection.from_dict(entry)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError):
        return None
    if (len(d.corners) != len(d.ids) or not np.all(np.isfinite(d.corners))
            or (len(d.ids) and (d.ids.min() < 0 or d.ids.max() >= n_points))
            or len(np.unique(d.ids)) != len(d.ids) or len(d.image_size) != 2):
        return None
    return d


def _cached_pair(entry, n_points: int) -> tuple[Detection, Detection] | None:
    """The two detections of a stereo cache entry, or None when either is malformed."""
    try:
        dl, dr = (_cached_detection(entry[side], n_points) for side in ("left", "right"))
    except (KeyError, TypeError):
        return None
    return None if dl is None or dr is None else (dl, dr)


def _merge_into_cache(path: Path, pairs: dict, videos: dict, frames: dict | None = None
                      ) -> None:
    """Add entries to the cache file, keeping those that other runs wrote meanwhile.

    Two runs into one folder would otherwise lose entries (the last writer wins): the file
    is re-read and rewritten under an exclusive ``flock`` on ``.<name>.lock`` beside it.  A
    cache that cannot be written costs only a warning.
    """
    lock_path = path.with_name(f".{path.name}.lock")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(lock_path, "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file is closed
            store = _load_cache(path, warn=False)
            store["pairs"].update(pairs)
            store["videos"].update(videos)
            store["frames"].update(frames or {})
            atomic_write_text(path, json.dumps(store))
    except OSError as exc:
        _cache_warning(path, f"the detection cache could not be written ({exc})")


def _pair_key(kl: str, kr: str, board: Board, settings: DetectorSettings) -> str:
    return hashlib.sha1(f"{kl}|{kr}|{board.spec}|{settings.key()}".encode()).hexdigest()


def cache_file(out_dir=None, cache: bool = True, cache_path=None) -> Path | None:
    """The detection cache file: ``cache_path``, else ``<out_dir>/detections_cache.json``;
    None with ``cache`` false or neither given."""
    if cache_path is None and out_dir is not None:
        cache_path = Path(out_dir) / CACHE_NAME
    return Path(cache_path) if (cache and cache_path is not None) else None


def camera_frame_keys(paths=(), video=None, n_frames: int = 0) -> list[str]:
    """Content keys of one camera's frames, as the detection cache names them.

    Parameters
    ----------
    paths : list of Path
        Image files (keys: the SHA-1 of each file), or
    video : Path, optional
        A video (keys: its SHA-1 and the frame index, for ``n_frames`` frames).

    Returns
    -------
    list of str
    """
    cam = _Camera("video", video=Path(video)) if video is not None else \
        _Camera("images", [Path(p) for p in paths])
    return cam.frame_keys(n_frames if video is not None else len(cam.paths))


def cached_frames(cache_path: Path | None, frame_keys: list[str], board: Board,
                  settings: DetectorSettings, skip=()) -> tuple[dict[int, Detection], list[str]]:
    """One camera's detections that the cache holds (the table ``"frames"``).

    Parameters
    ----------
    cache_path : Path or None
        No cache: nothing is looked up.
    frame_keys : list of str
        Content key of each frame (:func:`camera_frame_keys`, or a bag message's hash).
    board, settings
        Part of the entry key: another board or detector setting detects again.
    skip : container of int
        Frames not to take from the cache (partial frames).

    Returns
    -------
    results : dict
        ``{frame: Detection}`` of the well-formed cached entries (malformed ones are
        counted in one warning and detected again).
    entry_keys : list of str
        The cache key of every frame, for :func:`store_frames` (empty without a cache).
    """
    if cache_path is None:
        return {}, []
    store = _load_cache(cache_path)
    keys = [_pair_key(k, "", board, settings) for k in frame_keys]
    n_points = len(board.object_points())
    return _lookup(cache_path, store["frames"], keys,
                   lambda e: _cached_detection(e, n_points), skip), keys


def _lookup(cache_path: Path, table: dict, keys: list[str], parse, skip=()) -> dict:
    """``{index: parse(entry)}`` of the keys ``table`` holds (but the ``skip`` indices); an
    entry ``parse`` finds malformed (None) is counted in one warning, to be detected again."""
    results, n_bad = {}, 0
    for i, k in enumerate(keys):
        e = table.get(k)
        if e is None or i in skip:
            continue
        d = parse(e)
        if d is None:
            n_bad += 1
        else:
            results[i] = d
    if n_bad:
        _cache_warning(cache_path, f"{n_bad} malformed entries ignored (detected again)")
    return results


def store_frames(cache_path: Path | None, entry_keys: list[str],
                 detections: dict[int, Detection]) -> None:
    """Merge one camera's new detections ``{frame: Detection}`` into the cache (under its
    lock, :func:`_merge_into_cache`); nothing without a cache or new detections."""
    if cache_path is not None and detections:
        _merge_into_cache(cache_path, {}, {}, {entry_keys[i]: d.to_dict()
                                               for i, d in detections.items()})


def _iter_video_pairs(src: StereoSource, start_counts, wanted=None):
    """Yield (i, left_gray, right_gray) of a video source; returns the frame counts.

    ``wanted(i) -> bool`` (optional): pairs it refuses are not decoded (videos only
    ``grab()`` them, images are not read) and not yielded.
    """
    cl = _open_capture(src.left) if src.left.kind == "video" else None
    declared_l = int(cl.get(cv2.CAP_PROP_FRAME_COUNT)) if cl is not None else 0
    if src.side_by_side:
        cr, declared_r = None, declared_l
    elif src.right.kind == "video":
        cr = _open_capture(src.right)
        declared_r = int(cr.get(cv2.CAP_PROP_FRAME_COUNT))
    else:
        cr = None
        declared_r = 0
    i = 0
    try:
        while True:
            if wanted is not None and not wanted(i):
                if not _skip_pair(src, cl, cr, i):
                    break
                i += 1
                continue
            if src.left.kind == "video":
                fl = _read_video_frame(cl, src.left, i, declared_l)
            else:
                fl = read_image(src.left.paths[i]) if i < len(src.left.paths) else None
            if src.side_by_side:
                if fl is None:
                    break
                yield i, _split(fl, "left", src.left), _split(fl, "right", src.left)
            else:
                if src.right.kind == "video":
                    fr = _read_video_frame(cr, src.right, i, declared_r)
                else:
                    fr = read_image(src.right.paths[i]) if i < len(src.right.paths) else None
                if fl is None or fr is None:
                    break
                yield i, _split(fl, None, src.left), _split(fr, None, src.right)
            i += 1
    finally:
        if cl is not None:
            cl.release()
        if cr is not None:
            cr.release()


def _skip_pair(src: StereoSource, cap_left, cap_right, i: int) -> bool:
    """Step past pair ``i`` without decoding it to an image; False at the end of a stream."""
    ok = cap_left.grab() if src.left.kind == "video" else i < len(src.left.paths)
    if src.side_by_side:
        return ok
    if src.right.kind == "video":
        ok = cap_right.grab() and ok
    else:
        ok = ok and i < len(src.right.paths)
    return ok


def _run_pass(worker, tasks, n_workers: int):
    """Yield ``worker(task)`` for every task, on ``n_workers`` workers (:func:`_pool`; in
    completion order).

    At most 4 tasks per worker are in flight (decoded video frames wait in memory), and
    OpenCV runs one thread per worker during the pass, not one per worker × cores.
    """
    if n_workers <= 1:
        yield from map(worker, tasks)
        return
    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # before the workers start: no OpenCV thread pool to copy (_pool)
    pending = set()
    try:
        ex = _pool(n_workers)
    except BaseException:
        cv2.setNumThreads(cv_threads)
        raise
    try:
        for t in tasks:
            pending.add(ex.submit(worker, t))
            if len(pending) >= 4 * n_workers:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        for f in pending:
            yield f.result()
    finally:
        for f in pending:
            f.cancel()
        ex.shutdown(wait=True)
        cv2.setNumThreads(cv_threads)


def detect_stereo_sequence(left, right=None, board: Board | str = "chessboard:9x6:0.025", *,
                           side_by_side: bool = False, out_dir=None, cache: bool = True,
                           cache_path=None, max_views: int = 40,
                           settings: DetectorSettings | None = None,
                           blur_threshold: float | None | str = "default",
                           workers: int | None = None, progress: bool = True,
                           min_pairs: int = 3,
                           prescreen: Prescreen | None = None) -> StereoDetections:
    """Detect a board in every frame pair of a stereo sequence and select diverse views.

    Parameters
    ----------
    left, right
        See :func:`open_stereo`.
    board : Board or str
        A board or a spec (:func:`rig.targets.boards.parse_board`).
    side_by_side : bool
        ``left`` is one video with both views side by side.
    out_dir : path, optional
        Where the cache file (``detections_cache.json``) lives; no cache without it (unless
        ``cache_path`` is given).
    cache : bool
        Read and write the cache.
    cache_path : path, optional
        Explicit cache file.
    max_views : int
        Cap on the kept views (default 40).
    settings : DetectorSettings, optional
        Detector options; default ``DetectorSettings()`` (blur threshold
        :data:`rig.targets.detect.DEFAULT_BLUR_THRESHOLD`).
    blur_threshold : float or None, optional
        Overrides ``settings.blur_threshold`` (``None`` disables the blur check).
    workers : int, optional
        Worker processes (default: the number of cores; 1 runs in this process).
    progress : bool
        Show a tqdm bar.
    min_pairs : int
        Fewest usable pairs (default 3).
    prescreen : Prescreen, optional
        Detect only a sample of the pairs, skipping those where nothing moved
        (:mod:`rig.io.prescreen`); the others are counted in ``n_skipped``, neither usable
        nor rejected.  Default: every pair.

    Returns
    -------
    StereoDetections

    Raises
    ------
    MissingFileError, VideoDecodeError, ImageSizeError, BoardNotFoundError, TooFewPairsError
    """
    from dataclasses import replace

    board = parse_board(board)
    settings = settings or DetectorSettings()
    if blur_threshold != "default":
        settings = replace(settings, blur_threshold=blur_threshold)
    # a long recording: the grid at half size first on large frames (about 2× faster), and
    # for a chessboard the rough corners of every sampled pair, verified only where the
    # view selection wants them (:func:`_verified_selection`)
    scan_first = prescreen is not None and isinstance(board, ChessBoard) \
        and settings.chessboard_method in ("auto", "grid")
    if prescreen is not None:
        settings = replace(settings, coarse_first=True)
    if max_views < 1:
        raise SequenceError(f"max_views must be ≥ 1, got {max_views}")
    src = open_stereo(left, right, side_by_side=side_by_side)
    cache_path = cache_file(out_dir, cache, cache_path)
    store = _load_cache(cache_path)

    counts = _frame_counts(src, store["videos"])
    n_left, n_right = counts
    n_pairs = min(n_left, n_right)
    unpaired = [("left", i, src.left.name(i)) for i in range(n_pairs, n_left)]
    unpaired += [("right", i, src.right.name(i)) for i in range(n_pairs, n_right)]
    partial = _truncated_pairs(src, counts, n_pairs)
    results, pair_keys = _cached_pairs(store, cache_path, src, n_pairs, board, settings)
    for i in partial:
        results.pop(i, None)  # a partial frame is never used, even from an older cache
    cached = dict(results)
    stride = prescreen_stride(n_pairs, prescreen.budget) if prescreen else 1
    # a scan is made again whatever the cache holds (it is cheap): the views are chosen on
    # the same rough corners in every run, the cache spares their verification
    todo = [i for i in range(0, n_pairs, stride)
            if i not in partial and (scan_first or i not in results)]
    still, chosen, n_unverified, n_detected = [], None, 0, 0
    if todo:
        still, chosen, n_unverified, new, n_detected = _detect_todo(
            src, counts, todo, partial, results, board, settings, prescreen, stride, workers,
            progress, max_views, scan_first)
        if cache_path is not None:
            _merge_into_cache(cache_path, {pair_keys[i]: {"left": results[i][0].to_dict(),
                                                          "right": results[i][1].to_dict()}
                                           for i in new}, store["videos"])

    sizes = {side: _camera_size(side, cam, results, n_pairs, partial, k)
             for k, (side, cam) in enumerate((("left", src.left), ("right", src.right)))}
    usable_views, rejected, n_l, n_r = _usable_views(src, results, n_pairs, partial, board,
                                                     settings)
    if n_pairs and n_l == 0 and n_r == 0:
        raise _board_not_found(src, counts, n_pairs, board)
    if len(usable_views) < min_pairs:
        raise _too_few_pairs(usable_views, rejected, unpaired, n_pairs, n_l, n_r, min_pairs)

    feats = np.array([
        np.concatenate([selection_features(board, v.ids, v.left, sizes["left"]),
                        selection_features(board, v.ids, v.right, sizes["right"])])
        for v in usable_views
    ])
    if chosen is None:
        keep = select_views(feats, max_views)
    else:
        chosen_set = set(chosen)
        keep = np.array([k for k, v in enumerate(usable_views) if v.frame in chosen_set],
                        dtype=int)
    views = [usable_views[k] for k in keep]
    return StereoDetections(
        board=board, views=views, usable=[v.frame for v in usable_views], rejected=rejected,
        unpaired=unpaired, coverage=view_coverage(feats[keep]), image_size_left=sizes["left"],
        image_size_right=sizes["right"], n_pairs=n_pairs, cache_path=cache_path,
        n_detected=n_detected,
        n_skipped=n_pairs - len(partial) - len(results) - n_unverified,
        n_unverified=n_unverified,
        n_cached=sum(results.get(i) is pair for i, pair in cached.items()),
    )


def _detect_todo(src: StereoSource, counts, todo: list[int], partial: dict, results: dict,
                 board: Board, settings: DetectorSettings, prescreen, stride: int,
                 workers: int | None, progress: bool, max_views: int, scan_first: bool):
    """Detect the pairs ``todo`` into ``results``: all of them (:func:`_detect_pairs`), or
    with ``scan_first`` a scan of all and a verification of the views the selection picks
    (:func:`_verified_selection`).

    Returns ``(still, chosen, n_unverified, new, n_detected)``: the sampled pairs the
    pre-screening found unchanged; the chosen views' frames (None: choose among the usable
    pairs); the pairs scanned with the board in both views but not verified; the pairs to
    cache (full detections, and the scanned pairs where the finder found no board at all);
    the pairs whose detection this run made (not the cache's).
    """
    if not scan_first:
        still = _detect_pairs(src, counts, todo, partial, results, board, settings,
                              prescreen, stride, workers, progress)
        new = [i for i in todo if i in results]
        return still, None, 0, new, len(new)
    rough: dict[int, tuple[Detection, Detection]] = {}
    crops: dict[int, tuple] = {}
    still = _detect_pairs(src, counts, todo, partial, rough, board, settings, prescreen,
                          stride, workers, progress, worker=_scan_pair, crops=crops)
    chosen, verified = _verified_selection(src, counts, rough, crops, results, board,
                                           settings, max_views, workers, progress)
    no_board = [i for i, pair in rough.items() if not any(map(_board_seen, pair))]
    n_half = sum(not (dl.found and dr.found) for dl, dr in rough.values())
    return (still, chosen, sum(i not in results for i in rough), verified + no_board,
            len(verified) + n_half)


def _frame_counts(src: StereoSource, videos: dict) -> list[int]:
    """Frames of the left and right streams; video lengths come from (and go to) the
    cache's ``videos`` table, counted in parallel when unknown."""
    hashes = [cam.frame_keys(1)[0].split(":")[0] if cam.kind == "video" else None
              for cam in (src.left, src.right)]
    uncounted = {h: cam for h, cam in zip(hashes, (src.left, src.right), strict=True)
                 if h is not None and h not in videos}
    if uncounted:  # counting reads each video to its end (grab() releases the GIL): both at once
        with ThreadPoolExecutor(max_workers=len(uncounted)) as ex:
            for h, n in zip(uncounted, ex.map(_video_length, uncounted.values()), strict=True):
                videos[h] = n
    return [len(cam.paths) if h is None else int(videos[h])
            for h, cam in zip(hashes, (src.left, src.right), strict=True)]


def _cached_pairs(store: dict, cache_path, src: StereoSource, n_pairs: int, board: Board,
                  settings: DetectorSettings):
    """``({pair index: (left, right) Detection}, pair keys)`` of the pairs the cache holds;
    no keys (and no content hashing) without a cache."""
    results: dict[int, tuple[Detection, Detection]] = {}
    if cache_path is None:  # content hashes only serve the cache
        return results, []
    keys_l = src.left.frame_keys(n_pairs)
    keys_r = src.right.frame_keys(n_pairs)
    pair_keys = [_pair_key(a, b, board, settings) for a, b in zip(keys_l, keys_r, strict=True)]
    n_points = len(board.object_points())
    return _lookup(cache_path, store["pairs"], pair_keys,
                   lambda e: _cached_pair(e, n_points)), pair_keys


def _detect_pairs(src: StereoSource, counts, todo: list[int], partial: dict, results: dict,
                  board: Board, settings: DetectorSettings, prescreen, stride: int,
                  workers: int | None, progress: bool, worker=_detect_pair,
                  crops: dict | None = None) -> list[int]:
    """Detect the pairs ``todo`` into ``results`` on worker processes, behind a progress bar;
    returns the sampled pairs the pre-screening skipped as unchanged.  ``worker``:
    :func:`_detect_pair`, or :func:`_scan_pair` for the rough detections, whose boards'
    surroundings (:func:`_board_crop`) then go to ``crops`` (``{i: (left, right)}``) up to
    :data:`SCAN_CROP_BYTES` in all."""
    still: list[int] = []
    in_flight: dict[int, tuple] = {}  # the decoded frames whose detection is under way
    kept_bytes = 0
    n_workers = workers or os.cpu_count() or 1
    # with pre-screening each detected pair stands for `stride` frames of the recording
    bar = tqdm(total=len(todo) * stride,
               desc="scanning" if worker is _scan_pair else "detecting",
               unit="frame" if prescreen else "pair", disable=not progress)
    all_images = src.left.kind == "images" and src.right.kind == "images" \
        and prescreen is None
    frames = [i for i in range(min(counts)) if i not in partial]
    expect = (_header_sizes(src.left, "left", frames),
              _header_sizes(src.right, "right", frames))
    if all_images:
        tasks = ((i, src.left.paths[i], src.right.paths[i], board.spec, settings, expect)
                 for i in todo)
    else:
        todo_set = set(todo)
        gate = StillGate(prescreen.still_threshold, prescreen.thumbnail_scale) \
            if prescreen else None

        def tasks_of_moved():
            for i, gl, gr in _iter_video_pairs(src, counts, todo_set.__contains__):
                if gate is None or gate.moved(gl, gr):
                    if crops is not None:
                        in_flight[i] = (gl, gr)
                    yield i, gl, gr, board.spec, settings, expect
                else:
                    still.append(i)
                    bar.update(stride)

        tasks = tasks_of_moved()
    try:
        for i, dl, dr in _run_pass(worker, tasks, n_workers if len(todo) > 1 else 1):
            results[i] = (dl, dr)
            frames = in_flight.pop(i, None)
            # only a pair with the board in both views can be chosen, and so verified
            if frames is not None and dl.found and dr.found and kept_bytes < SCAN_CROP_BYTES:
                crops[i] = (_board_crop(frames[0], dl, board), _board_crop(frames[1], dr, board))
                kept_bytes += sum(c[2].nbytes for c in crops[i])
            bar.update(stride)
    finally:
        bar.close()
    skipped_still = set(still)
    missing = [i for i in todo if i not in results and i not in skipped_still]
    if missing:
        raise VideoDecodeError(
            f"frames {missing[:5]} of the sequence could not be read back "
            "(the videos ended early)"
        )
    return still


#: Most bytes of frame crops kept from the scan of a pre-screened recording for the
#: verification (:func:`_board_crop`); the chosen pairs beyond are decoded again.
SCAN_CROP_BYTES = 512 * 2**20


def _board_crop(img: np.ndarray, rough: Detection, board: ChessBoard):
    """``(x0, y0, pixels)``: the part of a frame that verifying ``rough``'s corners (a board
    found) reads (:func:`detect` from them).

    Its bounding box, widened by what the verification can reach: the symmetry windows
    (at most :data:`~rig.targets.detect.MAX_SYMMETRY_RADIUS`, sized again where a corner
    moved, by at most :data:`~rig.targets.detect.MAX_MOVE` of its spacing), their gradients'
    3 px and the sharpness's tenth of the board (:func:`~rig.targets.detect.sharpness`),
    with room to spare; ``tests/rig/io/test_prescreen.py`` checks the verified corners from
    a crop against those from the whole frame, bit for bit.
    """
    uv = rough.corners
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    step = float(neighbour_spacing(uv.reshape(board.rows, board.cols, 2)).max())
    pad = int(np.ceil(0.1 * np.max(hi - lo) + MAX_MOVE * step + MAX_SYMMETRY_RADIUS + 16))
    h, w = img.shape[:2]
    x0, y0 = (max(int(v) - pad, 0) for v in lo)
    x1, y1 = min(int(hi[0]) + pad + 1, w), min(int(hi[1]) + pad + 1, h)
    return x0, y0, np.ascontiguousarray(img[y0:y1, x0:x1])


def _uncropped(crop, size: tuple[int, int]) -> np.ndarray:
    """A frame of ``size`` (w, h) holding a :func:`_board_crop` (black elsewhere)."""
    x0, y0, pixels = crop
    img = np.zeros((size[1], size[0]), np.uint8)
    img[y0:y0 + pixels.shape[0], x0:x0 + pixels.shape[1]] = pixels
    return img


#: Views verified beyond ``max_views`` in each pass of :func:`_verified_selection` (a
#: fraction of ``max_views``): the next ones of the selection's order, should some fail.
SPARE_VIEWS = 0.25


def _board_seen(d: Detection) -> bool:
    """The board was found, sharp or blurred."""
    return d.found or d.reason.startswith("blurred")


def _min_common(board: Board, settings: DetectorSettings) -> int:
    """Fewest corners a pair's two views must share to be usable (:func:`_usable_views`)."""
    return MIN_CHESSBOARD_CORNERS if isinstance(board, ChessBoard) else \
        max(4, settings.min_charuco_corners)


def _shared_corners(dl: Detection, dr: Detection):
    """``(ids, left indices, right indices)`` of the corners both views of a pair found."""
    return np.intersect1d(dl.ids, dr.ids, assume_unique=True, return_indices=True)


def _usable_pair(dl: Detection, dr: Detection, min_common: int) -> bool:
    """Both views found the board and share ``min_common`` corners (:func:`_usable_views`)."""
    return dl.found and dr.found and len(_shared_corners(dl, dr)[0]) >= min_common


def _pair_features(board: Board, dl: Detection, dr: Detection) -> np.ndarray:
    """The selection features of a usable pair (left's, then right's)."""
    ids, il, ir = _shared_corners(dl, dr)
    return np.concatenate([selection_features(board, ids, dl.corners[il], dl.image_size),
                           selection_features(board, ids, dr.corners[ir], dr.image_size)])


def _verified_selection(src: StereoSource, counts, rough: dict, crops: dict, results: dict,
                        board: Board, settings: DetectorSettings, max_views: int,
                        workers: int | None, progress: bool) -> tuple[list[int], list[int]]:
    """The views chosen among scanned pairs, verified: their detections go to ``results``.

    ``rough`` holds :func:`rough_detection` pairs.  Pairs without the board (where the grid
    finder, the first step of :func:`detect`, found none) go to ``results`` as they are.
    The rest, with the usable pairs already in ``results`` (from the cache), are ordered for
    the calibration's precision (:func:`_precision_order`, on the rough corners; where no
    rig can be estimated from them, spread by :func:`farthest_point_order` of their
    coverage features); the first ``max_views`` and :data:`SPARE_VIEWS` more not yet verified are
    verified on their ``crops`` from the scan, or decoded again (:func:`detect` from their
    rough corners, the same corners as a full detection's); those that fail drop out and
    the selection is made again, until every chosen view is verified.  Returns the chosen
    frames and the verified ones.
    """
    min_common = _min_common(board, settings)
    alive = set()  # the candidates
    for i, (dl, dr) in rough.items():
        if dl.found and dr.found:
            alive.add(i)
        else:  # what detect() says too: the finder found no board, or a blurred one
            results[i] = (dl, dr)
    alive |= {i for i, pair in results.items()
              if i not in rough and _usable_pair(*pair, min_common)}
    n_workers = workers or os.cpu_count() or 1
    spare = max(1, int(np.ceil(SPARE_VIEWS * max_views)))
    verified: list[int] = []
    while alive:
        pairs = {i: rough.get(i) or results[i] for i in sorted(alive)}
        order = _precision_order(board, pairs, max_views + spare)
        if order is None:  # no intrinsics to weigh the views by: spread them
            frames = list(pairs)
            order = [frames[k] for k in farthest_point_order(
                np.array([_pair_features(board, *pairs[i]) for i in frames]),
                max_views + spare)]
        if all(i in results for i in order[:max_views]):
            return sorted(order[:max_views]), verified
        need = [i for i in order if i not in results]
        verified += need
        bar = tqdm(total=len(need), desc="verifying", unit="pair", disable=not progress)
        tasks = ((i, gl, gr, board.spec, settings, (rough[i][0].corners, rough[i][1].corners))
                 for i, gl, gr in _frames_to_verify(src, counts, need, crops, rough))
        try:
            for i, dl, dr in _run_pass(_verify_pair, tasks, n_workers if len(need) > 1 else 1):
                results[i] = (dl, dr)
                bar.update(1)
        finally:
            bar.close()
        if missing := [i for i in need if i not in results]:
            raise VideoDecodeError(f"frames {missing[:5]} of the sequence could not be read "
                                   "back a second time (the videos ended early)")
        alive -= {i for i in need if not _usable_pair(*results[i], min_common)}
    return [], verified


#: Views of each camera that the intrinsics of :func:`_precision_order` are estimated from.
DESIGN_VIEWS = 24


def _precision_order(board: Board, pairs: dict, n: int) -> list[int] | None:
    """The first ``n`` of ``pairs`` (``{frame: (left, right) Detection}``) in the order of
    :func:`rig.stereo.view_design.a_optimal_order`: the views that most sharpen the
    focal lengths and the baseline (:func:`~rig.stereo.view_design.scale_weights`), weighed
    with a rig estimated
    (``cv2.calibrateCamera``, ``cv2.stereoCalibrate``) from :data:`DESIGN_VIEWS` of them
    spread over the recording; None where that fails."""
    frames = sorted(pairs)
    obj_all = board.object_points().astype(np.float64)
    pick = [frames[k] for k in
            np.unique(np.linspace(0, len(frames) - 1, DESIGN_VIEWS).round().astype(int))]
    common = {i: np.intersect1d(pairs[i][0].ids, pairs[i][1].ids, return_indices=True)
              for i in pick}
    obj = [obj_all[common[i][0]].astype(np.float32) for i in pick]
    uv = [[pairs[i][c].corners[common[i][1 + c]].astype(np.float32) for i in pick]
          for c in range(2)]
    size = tuple(pairs[frames[0]][0].image_size)
    try:
        cams = [cv2.calibrateCamera(obj, uv[c], size, None, None)[1:3] for c in range(2)]
        rms, *_, R, T, _, _ = cv2.stereoCalibrate(obj, uv[0], uv[1], *cams[0], *cams[1],
                                                  size, flags=cv2.CALIB_FIX_INTRINSIC)
    except cv2.error:
        return None
    if not np.isfinite(rms) or rms > 5.0:
        return None
    cams = [(K, dist.reshape(-1)[:5]) for K, dist in cams]
    rvec = cv2.Rodrigues(R)[0].reshape(3)
    infos = np.stack([stereo_view_information(
        (obj_all[pairs[i][0].ids], obj_all[pairs[i][1].ids]),
        pairs[i][0].corners, cams, rvec, T.reshape(3))
        for i in frames])
    return [frames[k] for k in a_optimal_order(infos, n, scale_weights(*(K for K, _ in cams),
                                                                       T.reshape(3)))]


def _frames_to_verify(src: StereoSource, counts, frames: list[int], crops: dict,
                      rough: dict):
    """Yield (i, left_gray, right_gray) of the pairs ``frames``: from their crops where the
    scan kept them (:func:`_uncropped`), the others decoded again (:func:`_pairs_of`)."""
    again = []
    for i in frames:
        if i in crops:
            yield (i, *(_uncropped(c, d.image_size)
                        for c, d in zip(crops[i], rough[i], strict=True)))
        else:
            again.append(i)
    if again:
        yield from _pairs_of(src, counts, sorted(again))


def _pairs_of(src: StereoSource, counts, frames: list[int]):
    """Yield (i, left_gray, right_gray) of the given pairs, in order, decoding no further
    than the last of them."""
    left = set(frames)
    pairs = _iter_video_pairs(src, counts, left.__contains__)
    try:
        for i, gl, gr in pairs:
            yield i, gl, gr
            left.discard(i)
            if not left:
                return
    finally:
        pairs.close()


def _camera_size(side: str, cam, results: dict, n_pairs: int, partial: dict, idx: int
                 ) -> tuple[int, int]:
    """The one image size of a camera's detected frames ((0, 0) when none was detected),
    by :func:`check_one_size` (every odd frame named)."""
    used = [i for i in range(n_pairs) if i not in partial and i in results]
    return check_one_size([cam.name(i) for i in used],
                          [tuple(results[i][idx].image_size) for i in used], f"{side} frames")


def _usable_views(src: StereoSource, results: dict, n_pairs: int, partial: dict,
                  board: Board, settings: DetectorSettings):
    """``(usable views, rejected (frame, reason), frames with the board left, right)``."""
    rejected: list[tuple[int, str]] = []
    usable_views: list[StereoView] = []
    # as many common corners as one view of the board needs to count as found: a pair that
    # shares only a handful (4 of 54 in a 3600-pair recording, both views otherwise fine)
    # barely fixes its pose, and the view selection, which seeks extremes, picks it: the
    # stereo refinement then did not converge
    min_common = _min_common(board, settings)
    obj_all = board.object_points()
    n_l = n_r = 0
    for i in range(n_pairs):
        if i in partial:
            rejected.append((i, partial[i]))
            continue
        if i not in results:  # skipped by the pre-screening
            continue
        dl, dr = results[i]
        n_l += _board_seen(dl)
        n_r += _board_seen(dr)
        if not (dl.found and dr.found):
            why = []
            if not dl.found:
                why.append(f"left: {dl.reason}")
            if not dr.found:
                why.append(f"right: {dr.reason}")
            rejected.append((i, "; ".join(why)))
            continue
        ids, il, ir = _shared_corners(dl, dr)
        if len(ids) < min_common:
            rejected.append((i, f"only {len(ids)} corners seen in both views"))
            continue
        usable_views.append(StereoView(i, ids, dl.corners[il], dr.corners[ir], obj_all[ids],
                                       (src.left.name(i), src.right.name(i))))
    return usable_views, rejected, n_l, n_r


def _board_not_found(src: StereoSource, counts, n_pairs: int, board: Board
                     ) -> BoardNotFoundError:
    """The error when no frame had the board: says what the first left frame shows."""
    seen = []
    try:
        first = read_image(src.left.paths[0]) if src.left.kind == "images" else \
            next(iter(_iter_video_pairs(src, counts)))[1]
        seen = _what_is_seen(first, board)
    except (SequenceError, StopIteration):
        pass
    return BoardNotFoundError(
        f"no frame had a {board.size_text} {board.kind} ({board.spec}) in either camera "
        f"({n_pairs} pairs looked at); in the first left frame ({src.left.name(0)}) "
        f"there is: {'; '.join(seen) or 'nothing recognizable'}"
    )


def _too_few_pairs(usable_views, rejected, unpaired, n_pairs: int, n_l: int, n_r: int,
                   min_pairs: int) -> TooFewPairsError:
    """The error when fewer than ``min_pairs`` pairs are usable, with the rejections counted
    by reason."""
    reasons: dict[str, int] = {}
    for _, r in rejected:
        for part in r.split("; "):
            key = re.sub(r"\(.*?\)", "(…)", part)
            reasons[key] = reasons.get(key, 0) + 1
    summary = ", ".join(f"{n}× {r}" for r, n in sorted(reasons.items(), key=lambda x: -x[1])
                        ) or "none (record more views of the board)"
    return TooFewPairsError(
        f"only {len(usable_views)} usable pairs of {n_pairs} (need {min_pairs}): "
        f"board found in {n_l} left and {n_r} right frames; rejections: {summary}"
        + (f"; {len(unpaired)} unpaired frames" if unpaired else "")
    )


# --------------------------------------------------------------------------------------
# One camera
# --------------------------------------------------------------------------------------


@dataclass
class CameraView:
    """One kept view of a single camera.

    Attributes
    ----------
    frame : int
        Index of the frame in the sequence.
    ids : array, shape (M,)
        Corner ids (into ``board.object_points()``), sorted.
    corners : array, shape (M, 2)
        Their pixels.
    object_points : array, shape (M, 3)
    name : str
        The frame's file (or ``video#index``).
    """

    frame: int
    ids: np.ndarray
    corners: np.ndarray
    object_points: np.ndarray
    name: str = ""


@dataclass
class CameraDetections:
    """Result of :func:`detect_camera_sequence` (one camera's :class:`StereoDetections`).

    Attributes
    ----------
    board : Board
    views : list of CameraView
        The kept (selected) views, in frame order.
    usable : list of int
    rejected : list of (int, str)
        ``(frame, reason)``.
    coverage : dict
        ``{"camera": {"X": {...}, ...}, "n_views": int}``.
    image_size : (int, int)
    n_frames, n_detected : int
    cache_path : Path or None
    names : list of str
        Every frame's name.
    """

    board: Board
    views: list[CameraView]
    usable: list[int]
    rejected: list[tuple[int, str]]
    coverage: dict
    image_size: tuple[int, int]
    n_frames: int
    cache_path: Path | None = None
    n_detected: int = 0
    names: list = field(default_factory=list)

    @property
    def frames(self) -> list[int]:
        return [v.frame for v in self.views]

    def summary(self) -> str:
        c = self.coverage.get("camera", {})
        lines = [f"{self.n_frames} frames, {len(self.usable)} usable, {len(self.views)} kept, "
                 f"{len(self.rejected)} rejected ({self.n_detected} detected, the rest from "
                 "the cache)",
                 "  camera: " + "  ".join(f"{k} {v['min']:.2f}–{v['max']:.2f} "
                                          f"({100 * v['progress']:.0f}%)" for k, v in c.items())]
        lines += [f"  rejected frame {f} ({self.names[f]}): {r}" for f, r in self.rejected[:10]]
        if len(self.rejected) > 10:
            lines.append(f"  ... and {len(self.rejected) - 10} more rejected")
        return "\n".join(lines)


def check_one_size(names, sizes, what: str = "images") -> tuple[int, int]:
    """The one image size of a camera's frames, or an error naming every odd frame.

    Parameters
    ----------
    names : list of str
    sizes : list of (int, int) or None
        ``(width, height)`` per frame; None (unknown) is skipped.

    Returns
    -------
    (int, int)
        The size most frames have.

    Raises
    ------
    ImageSizeError
        Listing the frames of another size than the most common one, by name.
    """
    known = [(n, tuple(sz)) for n, sz in zip(names, sizes, strict=True) if sz is not None]
    if not known:
        return (0, 0)
    counts: dict[tuple[int, int], int] = {}
    for _, sz in known:
        counts[sz] = counts.get(sz, 0) + 1
    common = max(counts, key=lambda sz: (counts[sz], -list(counts).index(sz)))
    odd = [(n, sz) for n, sz in known if sz != common]
    if odd:
        raise _odd_sizes_error(odd, len(known), common, what)
    return common


def _odd_sizes_error(odd, n: int, common: tuple[int, int], what: str) -> ImageSizeError:
    """The one message of :func:`check_one_size`: ``odd`` is ``[(name, (w, h))]`` among ``n``
    frames of size ``common``."""
    listed = ", ".join(f"{name} ({w}×{h})" for name, (w, h) in odd[:20])
    more = f" and {len(odd) - 20} more" if len(odd) > 20 else ""
    return ImageSizeError(
        f"{len(odd)} of {n} {what} differ in size from the other {common[0]}×{common[1]} "
        f"ones: {listed}{more}; one camera's images must all have the same size: move these "
        "files out of the input (or resize them) and run again")


def _detect_frame(task):
    """Worker: (index, grey image or path, board spec, settings) → (index, Detection)."""
    i, image, spec, settings = task
    img = read_image(image) if isinstance(image, Path) else image
    return i, detect(img, parse_board(spec), settings)


def _iter_video_frames(cam: _Camera, n: int):
    """Yield ``(i, grey frame)`` of the first ``n`` frames of a video camera."""
    cap = _open_capture(cam)
    declared = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    try:
        for i in range(n):
            f = _read_video_frame(cap, cam, i, declared)
            if f is None:
                return
            yield i, _split(f, None, cam)
    finally:
        cap.release()


def detect_camera_sequence(images, board: Board | str = "chessboard:9x6:0.025", *,
                           out_dir=None, cache: bool = True, cache_path=None,
                           max_views: int = 40, settings: DetectorSettings | None = None,
                           workers: int | None = None, progress: bool = True,
                           min_views: int = 3) -> CameraDetections:
    """Detect a board in every frame of one camera and select diverse views.

    The one-camera variant of :func:`detect_stereo_sequence`: the same threads
    (:func:`_run_pass`), detector, cache file (entries under ``"frames"``, keyed by the
    frame's content hash, board and settings) and view selection (ROS's X, Y, size, skew).

    Parameters
    ----------
    images : str, Path or list of paths
        Image folder, glob, list of image files, or a video file.
    board, out_dir, cache, cache_path, max_views, settings, workers, progress
        As :func:`detect_stereo_sequence`.
    min_views : int
        Fewest usable frames (default 3).

    Returns
    -------
    CameraDetections

    Raises
    ------
    MissingFileError, VideoDecodeError, BoardNotFoundError, TooFewPairsError
    ImageSizeError
        Images of more than one size, every odd file named (from the headers, before any
        detection).
    """
    board = parse_board(board)
    settings = settings or DetectorSettings()
    if max_views < 1:
        raise SequenceError(f"max_views must be ≥ 1, got {max_views}")
    cam = _resolve_camera(images, "--images")
    n = len(cam.paths) if cam.kind == "images" else _video_length(cam)
    names = [cam.name(i) for i in range(n)]
    partial: dict[int, str] = {}
    if cam.kind == "images":
        check_one_size(names, [image_size_from_header(p) for p in cam.paths])
    else:
        trunc = _truncation(cam, n)
        if trunc is not None:
            partial = {i: f"{trunc.reason}; dropped" for i in range(trunc.first, n)}
    cache_path = cache_file(out_dir, cache, cache_path)
    results, keys = cached_frames(cache_path, cam.frame_keys(n) if cache_path else [],
                                  board, settings, skip=partial)
    todo = [i for i in range(n) if i not in results and i not in partial]
    if todo:
        todo_set = set(todo)
        if cam.kind == "images":  # read in the workers
            tasks = ((i, cam.paths[i], board.spec, settings) for i in todo)
        else:
            tasks = ((i, img, board.spec, settings) for i, img in _iter_video_frames(cam, n)
                     if i in todo_set)
        n_workers = (workers or os.cpu_count() or 1) if len(todo) > 1 else 1
        with tqdm(total=len(todo), desc="detecting", unit="frame", disable=not progress) as bar:
            for i, d in _run_pass(_detect_frame, tasks, n_workers):
                results[i] = d
                bar.update(1)
        missing = [i for i in todo if i not in results]
        if missing:
            raise VideoDecodeError(f"{cam.video}: frames {missing[:5]} could not be read back "
                                   "(the video ended early)")
        store_frames(cache_path, keys, {i: results[i] for i in todo})
    return _camera_detections(board, results, partial, names, cam, settings, max_views,
                              min_views, cache_path, len(todo))


def _camera_detections(board, results, partial, names, cam, settings, max_views, min_views,
                       cache_path, n_detected) -> CameraDetections:
    """Usable views, the size check of decoded frames, and the view selection."""
    n = len(names)
    size = check_one_size(names, [tuple(results[i].image_size) if i in results else None
                                  for i in range(n)])
    min_corners = 4 if isinstance(board, ChessBoard) else max(4, settings.min_charuco_corners)
    obj_all = board.object_points()
    rejected, usable = [], []
    for i in range(n):
        d = results.get(i)
        if d is None:
            rejected.append((i, partial[i]))
        elif not d.found:
            rejected.append((i, d.reason))
        elif len(d.ids) < min_corners:
            rejected.append((i, f"only {len(d.ids)} corners"))
        else:
            order = np.argsort(d.ids)
            usable.append(CameraView(i, d.ids[order], d.corners[order], obj_all[d.ids[order]],
                                     names[i]))
    if n and not any(d.found or d.reason.startswith("blurred") for d in results.values()):
        first = read_image(cam.paths[0]) if cam.kind == "images" else \
            next(_iter_video_frames(cam, 1))[1]
        raise BoardNotFoundError(
            f"no frame had a {board.size_text} {board.kind} ({board.spec}) ({n} frames "
            f"looked at); in the first frame ({names[0]}) there is: "
            f"{'; '.join(_what_is_seen(first, board)) or 'nothing recognizable'}")
    if len(usable) < min_views:
        raise TooFewPairsError(
            f"only {len(usable)} usable frames of {n} (need {min_views}); "
            + ("rejected: " + "; ".join(f"{names[f]}: {r}" for f, r in rejected[:5])
               if rejected else "none was rejected: record more views of the board"))
    feats = np.array([selection_features(board, v.ids, v.corners, size) for v in usable])
    keep = select_views(feats, max_views)
    return CameraDetections(
        board=board, views=[usable[k] for k in keep], usable=[v.frame for v in usable],
        rejected=rejected, coverage=view_coverage(feats[keep], cameras=("camera",)),
        image_size=size, n_frames=n, cache_path=cache_path, n_detected=n_detected,
        names=names)
