"""Frames of recorded sequences: one camera's frames, a stereo pair of them, read in order.

Inputs (:func:`open_camera`, :func:`open_stereo`)
-------------------------------------------------
- image folders or globs (``left/``, ``"cap/left*.png"``) or lists of paths: the names
  are sorted naturally (``left2`` < ``left10``); a stereo pair's are paired by index;
- video files (anything ``cv2.VideoCapture`` reads: mp4, avi, mkv, ...), paired by
  frame index;
- one side-by-side video (``side_by_side=True``): the left half of each frame is the left
  camera;
- an image topic of a ROS bag (:func:`rig.io.streams.bag_frames`).

One model of a camera's frames, :class:`CameraFrames`, serves every pass: by index (the
stereo and one-camera passes) and in time (its stamps read by :mod:`rig.io.streams`).

Frames beyond the shorter sequence of a pair are *unpaired*; a truncated video's partial
last frame (:mod:`rig.io.video`) is dropped with a reason naming the file and the frame
(:func:`truncated_pairs`).  Images are read grey (uint8 (H, W)).
"""

from __future__ import annotations

import glob as globmod
import hashlib
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from rig.errors import MissingFileError, SequenceError, VideoDecodeError
from rig.io.bags import BagTopic, iter_topic_images
from rig.io.video import (
    SEEK_AHEAD,
    open_grey,
    read_video_frame,
    seek_frame,
    video_length,
    video_truncation,
)

__all__ = ["IMAGE_EXTENSIONS", "VIDEO_EXTENSIONS", "CameraFrames", "StereoSource",
           "frames_of", "iter_pairs", "iter_video_frames", "natural_key", "open_camera",
           "open_stereo", "pairs_of", "read_image", "split_frame", "truncated_pairs"]


IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")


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
class CameraFrames:
    """One camera's frames: image files, a video (or one half of a side-by-side video) or a
    ROS bag's image topic, with their stamps once read (:func:`rig.io.streams.camera_frames`).

    Attributes
    ----------
    paths : list of Path
        Image files in frame order (empty for a video or a bag).
    video : Path or None
    half : str or None
        ``"left"``/``"right"``: the half of a side-by-side video.
    bag : BagTopic or None
    times : array, shape (F,), or None
        Stamps (s) on this camera's timeline; None until read.
    stamp_source : str
        ``"data.csv"``, ``"file names, <unit>"`` (the unit
        :func:`rig.io.streams.name_stamps` read: ``"file names, ms since the epoch"``,
        ``"file names, ns since boot"`` …), ``"container"``, ``"header stamps"`` or
        ``"index / N fps"``; empty until the stamps are read.
    source : str
        The bag as given (the frame names of a bag topic start with it).
    """

    paths: list = field(default_factory=list)
    video: Path | None = None
    half: str | None = None
    bag: BagTopic | None = None
    times: np.ndarray | None = None
    stamp_source: str = ""
    source: str = ""
    # computed once, on first use (a video's content hash reads the whole file)
    _hash: str | None = field(default=None, init=False, repr=False, compare=False)
    _names: list | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def kind(self) -> str:
        """``"images"``, ``"video"`` or ``"bag"``."""
        return "bag" if self.bag is not None else "images" if self.video is None else "video"

    def name(self, i: int) -> str:
        """Frame ``i``'s name: its file, ``video#i`` or ``bag:topic@stamp_ns``."""
        if self.bag is not None:
            return f"{self.source}:{self.bag.topic}@{self.bag.stamps_ns[i]}"
        if self.video is None:
            return str(self.paths[i])
        return f"{self.video}#{i}" + (f" ({self.half} half)" if self.half else "")

    @property
    def names(self) -> list[str]:
        """Every frame's name (of a video or a bag: of its stamped frames)."""
        if self._names is None:
            n = len(self.paths) if self.kind == "images" else len(self.times)
            self._names = [self.name(i) for i in range(n)]
        return self._names

    def frame_keys(self, n: int | None = None) -> list[str]:
        """The detection cache's content key of the first ``n`` frames (default: all of
        an image list, a bag or a video's stamped frames): the SHA-1 of an image file, of a
        video file plus the frame index (and the half), or of a bag message
        (:attr:`BagTopic.keys`)."""
        if self.bag is not None:
            return list(self.bag.keys)
        if self.video is None:
            return [_sha1_file(p) for p in self.paths[:n]]
        if self._hash is None:
            self._hash = _sha1_file(self.video)
        suffix = f":{self.half}" if self.half else ""
        n = len(self.times) if n is None else n
        return [f"{self._hash}:{i}{suffix}" for i in range(n)]


def open_camera(spec, side: str) -> CameraFrames:
    """Resolve one camera's input (module doc) to its frames, sorted naturally.

    Parameters
    ----------
    spec : str, Path or list of paths
        Image folder (an EuRoC/ASL ``cam0/`` reads as its ``data/``), glob, list of image
        files, or video file.
    side : str
        The input's name in messages (``"left"``, ``"--images"``).

    Raises
    ------
    MissingFileError
        Naming the input that does not exist or holds no image.
    """
    if isinstance(spec, list | tuple):
        paths = [Path(p) for p in spec]
        for p in paths:
            if not p.is_file():
                raise MissingFileError(f"{side} image {p} does not exist")
        return CameraFrames(paths=sorted(paths, key=lambda p: natural_key(p.name)))
    text = str(spec)
    p = Path(text)
    if any(ch in text for ch in "*?["):
        paths = [Path(q) for q in globmod.glob(text) if Path(q).is_file()]
        if not paths:
            raise MissingFileError(f"the {side} pattern {text!r} matches no file")
        return CameraFrames(paths=sorted(paths, key=lambda q: natural_key(q.name)))
    if p.is_dir():
        paths = [q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_EXTENSIONS]
        if not paths and (p / "data.csv").is_file() and (p / "data").is_dir():
            return open_camera(p / "data", side)  # an EuRoC/ASL camera folder (cam0/)
        if not paths:
            raise MissingFileError(
                f"the {side} folder {p} holds no image ({', '.join(IMAGE_EXTENSIONS)})"
            )
        return CameraFrames(paths=sorted(paths, key=lambda q: natural_key(q.name)))
    if not p.exists():
        raise MissingFileError(f"the {side} input {p} does not exist")
    if p.suffix.lower() in IMAGE_EXTENSIONS:
        return CameraFrames(paths=[p])
    return CameraFrames(video=p)


@dataclass
class StereoSource:
    """A pair of frame sequences (see :func:`open_stereo`).

    Attributes
    ----------
    left, right : CameraFrames
    side_by_side : bool
    """

    left: CameraFrames
    right: CameraFrames
    side_by_side: bool = False

    def counts(self) -> tuple[int, int]:
        """Frame counts of the left and right sequences (decodes videos once)."""
        nl = len(self.left.paths) if self.left.kind == "images" else video_length(self.left.video)
        if self.side_by_side:
            return nl, nl
        nr = len(self.right.paths) if self.right.kind == "images" else \
            video_length(self.right.video)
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
        cam = open_camera(left, "side-by-side")
        if cam.kind != "video":
            raise SequenceError(f"side_by_side needs a video file, got images at {left}")
        return StereoSource(CameraFrames(video=cam.video, half="left"),
                            CameraFrames(video=cam.video, half="right"), True)
    if right is None:
        raise SequenceError(
            "give the right camera's images or video too, or side_by_side=True for one "
            "video holding both views"
        )
    return StereoSource(open_camera(left, "left"), open_camera(right, "right"))


def truncated_pairs(src: StereoSource, counts: list[int], n_pairs: int) -> dict[int, str]:
    """``{frame: reason}`` of the pairs with a partial (truncated) video frame, to drop.

    See :func:`rig.io.video.truncated_frames`; a side-by-side video is looked at once.
    """
    out: dict[int, str] = {}
    seen = set()
    for side, cam, n in (("left", src.left, counts[0]), ("right", src.right, counts[1])):
        if cam.kind != "video" or cam.video in seen:
            continue
        seen.add(cam.video)
        trunc = video_truncation(cam.video, n)
        if trunc is None:
            continue
        who = "both" if src.side_by_side else side
        out.setdefault(trunc.first, f"{who}: {trunc.reason}; dropped")
        for i in range(trunc.first + 1, n_pairs):
            out.setdefault(i, f"{who}: frame {i} of {cam.video} follows the partial frame "
                           f"{trunc.first}; dropped")
    return out


def split_frame(frame: np.ndarray, half: str | None, cam: CameraFrames) -> np.ndarray:
    """A decoded frame in grey, or the ``half`` of a side-by-side one."""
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


def iter_pairs(src: StereoSource, wanted=None):
    """Yield (i, left_gray, right_gray) of a stereo source's pairs, in order.

    ``wanted(i) -> bool`` (optional): pairs it refuses are not decoded (videos only
    ``grab()`` them, images are not read) and not yielded.  Two videos are decoded side by
    side, the right one on a thread of its own (OpenCV releases the GIL while it decodes):
    on a pre-screened recording the decoding of every frame, sampled or not, is most of
    the pass.
    """
    # one decoder thread each: both videos are decoded at once, beside the detection's workers
    cl = open_grey(src.left.video, threads=1) if src.left.kind == "video" else None
    cr = open_grey(src.right.video, threads=1) if src.right.kind == "video" \
        and not src.side_by_side else None
    pool = ThreadPoolExecutor(max_workers=1) if cl is not None and cr is not None else None
    i = 0
    try:
        while True:
            if wanted is not None and not wanted(i):
                if not _skip_pair(src, cl, cr, i, pool):
                    break
                i += 1
                continue
            right = None if pool is None else pool.submit(read_video_frame, cr,
                                                          src.right.video, i)
            if src.left.kind == "video":
                fl = read_video_frame(cl, src.left.video, i)
            else:
                fl = read_image(src.left.paths[i]) if i < len(src.left.paths) else None
            if src.side_by_side:
                if fl is None:
                    break
                yield i, split_frame(fl, "left", src.left), split_frame(fl, "right", src.left)
            else:
                if right is not None:
                    fr = right.result()
                elif src.right.kind == "video":
                    fr = read_video_frame(cr, src.right.video, i)
                else:
                    fr = read_image(src.right.paths[i]) if i < len(src.right.paths) else None
                if fl is None or fr is None:
                    break
                yield i, split_frame(fl, None, src.left), split_frame(fr, None, src.right)
            i += 1
    finally:
        if pool is not None:  # the right capture is released once its thread is done
            pool.shutdown(wait=True)
        if cl is not None:
            cl.release()
        if cr is not None:
            cr.release()


def _skip_pair(src: StereoSource, cap_left, cap_right, i: int, pool=None) -> bool:
    """Step past pair ``i`` without decoding it to an image; False at the end of a stream.
    With ``pool``, the right video's ``grab()`` runs on its thread beside the left one's."""
    right = None if pool is None else pool.submit(cap_right.grab)
    ok = cap_left.grab() if src.left.kind == "video" else i < len(src.left.paths)
    if src.side_by_side:
        return ok
    if right is not None:
        ok = right.result() and ok
    elif src.right.kind == "video":
        ok = cap_right.grab() and ok
    else:
        ok = ok and i < len(src.right.paths)
    return ok


def pairs_of(src: StereoSource, frames: list[int]):
    """Yield (i, left_gray, right_gray) of the given pairs, in order, decoding no further
    than the last of them."""
    left = set(frames)
    pairs = iter_pairs(src, left.__contains__)
    try:
        for i, gl, gr in pairs:
            yield i, gl, gr
            left.discard(i)
            if not left:
                return
    finally:
        pairs.close()


def iter_video_frames(cam: CameraFrames, n: int):
    """Yield ``(i, grey frame)`` of the first ``n`` frames of a video camera."""
    cap = open_grey(cam.video)
    try:
        for i in range(n):
            f = read_video_frame(cap, cam.video, i)
            if f is None:
                return
            yield i, split_frame(f, None, cam)
    finally:
        cap.release()


def frames_of(frames: CameraFrames, wanted):
    """Yield ``(frame, grey image)`` of the frames in ``wanted`` in order (decoding a video or
    a bag once, in its own order; a video's frames up to the next wanted one are only
    ``grab()``-ed, or sought past when more than :data:`rig.io.video.SEEK_AHEAD` of them
    (:func:`rig.io.video.seek_frame`: the report's preview of frame 1800 of a 2-minute
    recording decodes about 20 frames instead of 1800; where the backend cannot seek, or
    lands elsewhere, the video is decoded from its start); a bag's other messages are not
    deserialized, other image files not read)."""
    if not wanted:
        return
    if frames.bag is not None:
        yield from iter_topic_images(frames.bag, wanted)
        return
    if frames.video is None:
        for i, p in enumerate(frames.paths):
            if i not in wanted:
                continue
            yield i, read_image(p)
        return
    cap, pos, seekable = open_grey(frames.video), 0, True  # pos: the next frame's index
    try:
        for i in sorted(wanted):
            if seekable and i - pos > SEEK_AHEAD:
                if seek_frame(cap, i):
                    pos = i
                else:  # a backend without frame-exact seeking: decode from the start
                    cap.release()
                    cap, pos, seekable = open_grey(frames.video), 0, False
            while pos < i:
                if not cap.grab():
                    raise VideoDecodeError(f"{frames.video}: frame {pos} cannot be decoded")
                pos += 1
            ok, img = cap.read()
            pos += 1
            if not ok or img is None:
                raise VideoDecodeError(f"{frames.video}: frame {i} cannot be decoded")
            yield i, cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    finally:
        cap.release()
