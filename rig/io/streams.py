"""Each camera's frames with their timestamps, and a detection pass over each stream alone.

For free-running cameras (:mod:`rig.stereo.sync`) the two cameras are read separately: each
frame keeps its own stamp and the pairs are made later, at common instants.

Timestamps (:func:`camera_frames`), on each camera's own timeline, in seconds:

- image folders with an EuRoC/ASL ``data.csv`` (``#timestamp [ns],filename``, the layout
  Kalibr's bagcreater reads) in the folder, or in its parent when the folder is ``data/``
  (an EuRoC camera folder ``cam0/``, holding ``data.csv`` and ``data/``, reads as its
  ``data/``);
  the listed files, in stamp order;
- image files named by their stamp: an integer in nanoseconds (``1403636579763555584.png``,
  EuRoC), microseconds (``image_1700000000033333.png``) or milliseconds
  (``1700000000033.png``), the unit read from the stamps' values and steps, or seconds with
  a decimal fraction (``1305031102.175304.png``, TUM RGB-D), alone or at the end of the name
  (``left_000123_1403636579.763555.png``) (:func:`name_stamps`);
- videos: the container's stamps (``cv2.CAP_PROP_POS_MSEC``);
- ROS bag topics (:mod:`rig.io.bags`): the messages' header stamps;
- otherwise the frame index divided by ``fps`` (given, or 30 assumed and said so).
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from rig.errors import MissingFileError, SequenceError, VideoDecodeError
from rig.io.bags import BagTopic, bag_topic, iter_topic_images
from rig.io.sequences import (
    _detect_frame,
    _run_pass,
    cached_frames,
    camera_frame_keys,
    natural_key,
    open_stereo,
    read_image,
    store_frames,
)
from rig.targets.boards import Board, parse_board
from rig.targets.detect import Detection, DetectorSettings

__all__ = ["CameraFrames", "CameraStream", "bag_frames", "camera_frames", "detect_stream",
           "frame_keys", "name_stamps", "read_euroc_csv", "stamp_kind",
           "subset_frames"]

#: Frame rate assumed for image folders without stamps when none is given.
DEFAULT_FPS = 30.0
#: The fastest frame rate given (fps): an infinite one stamped every frame at 0 s.
MAX_FPS = 1e5


@dataclass
class CameraFrames:
    """One camera's frames in time order.

    Attributes
    ----------
    names : list of str
        File paths, or ``video#index``.
    times : array, shape (F,)
        Stamps (s) on this camera's timeline.
    stamp_source : str
        ``"data.csv"``, ``"file names, <unit>"`` (the unit :func:`name_stamps` read:
        ``"file names, ms since the epoch"``, ``"file names, ns since boot"`` …),
        ``"container"``, ``"header stamps"`` or ``"index / N fps"``.
    paths : list of Path
        Image files (empty for a video).
    video : Path or None
    bag : BagTopic or None
    """

    names: list
    times: np.ndarray
    stamp_source: str
    paths: list = field(default_factory=list)
    video: Path | None = None
    bag: BagTopic | None = None


@dataclass
class CameraStream:
    """:class:`CameraFrames` with the board detected in every frame.

    ``n_detected``: frames detected in this run (the others came from the cache).
    """

    frames: CameraFrames
    detections: list
    n_detected: int = 0

    @property
    def image_size(self) -> tuple[int, int]:
        return tuple(self.detections[0].image_size) if self.detections else (0, 0)


_CSV_STAMP = re.compile(r"^-?[0-9]{1,19}$")


def _shortened(text: str) -> str:
    return text if len(text) <= 60 else f"{text[:40]}…{text[-12:]} ({len(text)} characters)"


def read_euroc_csv(path: Path) -> list[tuple[int, str]]:
    """Rows ``(stamp ns, file name)`` of an EuRoC/ASL ``data.csv``, in stamp order.

    Raises
    ------
    SequenceError
        A row that is not ``integer,filename`` (file and line named), or repeated stamps.
    """
    rows = []
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # a spreadsheet's BOM too
            for k, row in enumerate(csv.reader(f), start=1):
                if not row or row[0].lstrip().startswith("#"):
                    continue
                # ns in int64 (19 digits), ASCII digits only: int() also reads '1_000' and
                # other scripts' digits, and a 400-digit stamp overflowed later
                stamp = row[0].strip()
                if len(row) < 2 or not _CSV_STAMP.match(stamp) or abs(int(stamp)) >= 2**63:
                    raise SequenceError(
                        f"{path}:{k}: expected 'timestamp_ns,filename' (EuRoC data.csv, the "
                        f"stamp an integer of at most 19 digits), got "
                        f"{_shortened(','.join(row))!r}")
                rows.append((int(stamp), row[1].strip()))
    except UnicodeDecodeError as exc:
        raise SequenceError(f"{path} is not UTF-8 text (byte 0x{exc.object[exc.start]:02x}); "
                            "save it as UTF-8 ('#timestamp [ns],filename', EuRoC)") from None
    except csv.Error as exc:  # a field over csv's size limit, a NUL byte
        raise SequenceError(f"{path} is no CSV file ({exc}); write it as "
                            "'#timestamp [ns],filename' lines (EuRoC)") from None
    rows.sort()
    stamps = [s for s, _ in rows]
    if len(set(stamps)) != len(stamps):
        raise SequenceError(f"{path}: repeated timestamps; each frame needs its own stamp")
    return rows


#: A file name's trailing stamp: seconds with a decimal fraction (``1305031102.175304``,
#: TUM RGB-D's names) or an integer of at least nine digits (``1403636579763555584``,
#: EuRoC's ns; ``1700000000033``, ms), alone or after a prefix that ends in ``_``, ``-``
#: or a letter (``left_000123_1403636579.763555``).
_NAME_STAMP = re.compile(r"(?:^|[_\-a-zA-Z])(\d{9,}|\d+\.\d+)$")
#: Stamps in file names are believed when consecutive frames are at least this far apart
#: (s): a zero-padded frame number of nine digits (``000000123``) is not a stamp in ns.
MIN_NAME_STAMP_STEP = 1e-4
#: The slowest frame step (s) read as a camera's frame period: a still a minute.
MAX_NAME_STAMP_STEP = 60.0
#: An integer stamp is a date in a unit when it lies in 2000–2100 (s since the epoch):
#: 10 digits in s, 13 in ms, 16 in µs, 19 in ns.
EPOCH_DATES_S = (946_684_800, 4_102_444_800)
#: The units of integer stamps in names, with their length (ns).
NAME_STAMP_UNITS = (("s", 10**9), ("ms", 10**6), ("µs", 10**3), ("ns", 1))
#: Where the names read both as a date in a coarser unit and as ns since boot, the ns
#: reading is taken as a frame period only up to this rate (fps): a date in s, ms or µs
#: with a frame period in its unit is preferred to ns since boot at over 1000 fps.
MAX_USUAL_FPS = 1000.0


def _is_date(lo: int, hi: int, ns_per_unit: int) -> bool:
    return (EPOCH_DATES_S[0] * 10**9 <= lo * ns_per_unit
            and hi * ns_per_unit < EPOCH_DATES_S[1] * 10**9)


def _integer_stamp_unit(values: list[int], where: str) -> tuple[str, int, bool] | None:
    """``(unit, ns per unit, since the epoch)`` of distinct integer name stamps, or None
    for frame numbers (the rule: :func:`name_stamps`)."""
    steps = np.diff(np.sort(np.asarray(values, dtype=np.int64)))
    step = float(np.median(steps)) if len(steps) else None  # in the names' own unit
    date = next(((u, k) for u, k in NAME_STAMP_UNITS
                 if _is_date(min(values), max(values), k)), None)
    if step is None:
        return (*date, True) if date else ("ns", 1, False)
    ns_step = step * 1e-9
    as_ns = ns_step >= MIN_NAME_STAMP_STEP
    if date is None or date[1] == 1:  # ns: since boot, or a 19-digit date
        return ("ns", 1, date is not None) if as_ns else None
    unit, ns_per_unit = date
    date_step = step * ns_per_unit * 1e-9
    as_date = MIN_NAME_STAMP_STEP <= date_step <= MAX_NAME_STAMP_STEP
    usual_ns = ns_step > 1.0 / MAX_USUAL_FPS
    if as_date and not (as_ns and usual_ns):
        return unit, ns_per_unit, True
    if as_ns and usual_ns and not as_date:
        return "ns", 1, False
    if not as_ns:
        return None  # too slow a date, too fast for ns: numbers
    raise SequenceError(
        f"{where}: the stamps in the file names read as {unit} since the epoch (a frame "
        f"every {date_step:.3g} s) or as ns since boot (a frame every {ns_step * 1e3:.3g} "
        "ms); write a data.csv ('#timestamp [ns],filename', EuRoC) beside the images to "
        "say which")


def name_stamps(stems: list[str], where: str = "the images") -> tuple[np.ndarray, str] | None:
    """The stamps (ns, int64) in file names and their unit, or None when the names carry
    none.

    Every name must end in a stamp of one kind (see ``_NAME_STAMP``): seconds with a
    decimal point (read exactly, to the nanosecond), or an integer of at least nine digits,
    whose unit is read from the stamps themselves, by two readings:

    - as a date: the unit (s, ms, µs or ns) in which they lie in 2000–2100
      (:data:`EPOCH_DATES_S`; 10, 13, 16 or 19 digits), taken when their median step in it
      is a frame period, :data:`MIN_NAME_STAMP_STEP` (10 000 fps) to
      :data:`MAX_NAME_STAMP_STEP` (a still a minute): ``1700000000033`` is ms, at a 30 fps
      step of 33 ms (as ns that step would be 33 ns);
    - as ns since boot (any number of digits, as before), taken when the median step is at
      least :data:`MIN_NAME_STAMP_STEP`, else the names are frame numbers (``000000123``).
      A 13-digit ns stamp an hour after boot (3.6e12) with a 33 ms step is an ms date too,
      but its step in ms, 9 h, is no frame period: ns.

    Where both readings are frame periods (only 16 digits can be: µs since the epoch or ns
    11–47 days after boot) the date is taken when the ns one is over :data:`MAX_USUAL_FPS`
    (1000 fps, the µs step under a second); the names are refused when it is not (a µs date
    a frame every 1–60 s is as likely as ns since boot at 17–1000 fps), or when the date's
    step is too slow and ns would be over 1000 fps: a :class:`SequenceError` naming the
    folder and asking for a ``data.csv``.

    The stamps must be distinct and, where the names have several prefixes, in the names'
    own order (else they are a clock time's seconds, ``12-00-59.9``).

    Parameters
    ----------
    stems : list of str
        File names without their extension.
    where : str
        The folder, for the error.

    Returns
    -------
    (array (F,) int64, str) or None
        The stamps (ns) in the names' order, and their unit: ``"ms since the epoch"``,
        ``"ns since boot"`` (no date), ``"s since the epoch"`` (decimal seconds) …

    Raises
    ------
    SequenceError
        Names that read as plausibly in one unit as in another (µs since the epoch or ns
        since boot), named with both readings.
    """
    if not stems:
        return None
    tokens = [m.group(1) if (m := _NAME_STAMP.search(s)) else None for s in stems]
    if any(t is None for t in tokens) or len({"." in t for t in tokens}) != 1:
        return None
    if "." in tokens[0]:
        whole = [t.split(".") for t in tokens]
        ns = [int(a) * 1_000_000_000 + int((b + "0" * 9)[:9]) for a, b in whole]
    else:
        ns = [int(t) for t in tokens]
    if max(ns) >= 2**63:
        return None  # no stamp in int64 ns: a long number, not a time
    stamps = np.asarray(ns, dtype=np.int64)
    prefixes = {s[: len(s) - len(t)] for s, t in zip(stems, tokens, strict=True)}
    by_name = sorted(range(len(stems)), key=lambda i: natural_key(stems[i]))
    if len(prefixes) > 1 and list(np.argsort(stamps, kind="stable")) != by_name:
        return None  # the numbers run against the names' own order (a clock time's seconds)
    steps = np.diff(np.sort(stamps))
    if len(steps) and steps.min() <= 0:
        return None
    if "." in tokens[0]:
        if len(steps) and np.median(steps) * 1e-9 < MIN_NAME_STAMP_STEP:
            return None
        return stamps, "s since " + ("the epoch" if _is_date(min(ns), max(ns), 1) else "boot")
    unit = _integer_stamp_unit(ns, where)
    if unit is None:
        return None
    name, ns_per_unit, since_epoch = unit
    if ns_per_unit > 1:
        stamps = np.asarray([v * ns_per_unit for v in ns], dtype=np.int64)
    return stamps, name + (" since the epoch" if since_epoch else " since boot")


#: ``CameraFrames.stamp_source`` of stamps read from file names: ``"file names, ms since
#: the epoch"``; :func:`stamp_kind` is the part before the comma.
NAME_STAMP_SOURCE = "file names"


def stamp_kind(source: str) -> str:
    """The kind of a :attr:`CameraFrames.stamp_source` without its unit (``"file names"``
    of ``"file names, ms since the epoch"``)."""
    return source.split(",")[0]


def _image_stamps(paths: list[Path], fps: float | None):
    folder = paths[0].parent  # the images' folder: cam0/data of an EuRoC cam0/ too
    for csv_path in (folder / "data.csv",
                     folder.parent / "data.csv" if folder.name == "data" else None):
        if csv_path is not None and csv_path.is_file():
            rows = read_euroc_csv(csv_path)
            files = [folder / name for _, name in rows]
            for p in files:
                if not p.is_file():
                    raise MissingFileError(f"{csv_path} lists {p.name}, which is not in "
                                           f"{folder}")
            return files, np.array([s for s, _ in rows]) * 1e-9, "data.csv"
    found = name_stamps([p.stem for p in paths], str(folder))
    if found is not None:
        stamps, unit = found
        order = np.argsort(stamps, kind="stable")
        return [paths[i] for i in order], stamps[order] * 1e-9, f"{NAME_STAMP_SOURCE}, {unit}"
    rate = fps or DEFAULT_FPS
    note = f"index / {rate:g} fps" + ("" if fps else " assumed (no stamps; give --fps)")
    return paths, np.arange(len(paths)) / rate, note


def camera_frames(spec, side: str, fps: float | None = None) -> CameraFrames:
    """Resolve one camera's input and its frame stamps (see the module doc).

    Parameters
    ----------
    spec : str, Path or list of paths
        Image folder, glob, list of images or video (as :func:`rig.io.sequences.open_stereo`).
    side : str
        ``"left"`` or ``"right"``, for messages.
    fps : float, optional
        Frame rate of images without stamps.

    Returns
    -------
    CameraFrames
    """
    if fps is not None and not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise SequenceError(f"the {side} frame rate (--fps) must be above 0 and at most "
                            f"{MAX_FPS:g} fps, got {float(fps):.3g}")
    # one input, resolved as the stereo pass resolves each of its two
    cam = open_stereo(spec, spec).left
    if cam.kind == "images":
        files, times, source = _image_stamps(list(cam.paths), fps)
        return CameraFrames([str(p) for p in files], times, source, paths=files)
    cap = cv2.VideoCapture(str(cam.video))
    if not cap.isOpened():
        raise MissingFileError(f"cannot open the {side} video {cam.video}")
    times = []
    while cap.grab():
        times.append(cap.get(cv2.CAP_PROP_POS_MSEC) * 1e-3)
    cap.release()
    if not times:
        raise VideoDecodeError(f"{cam.video}: frame 0 cannot be decoded (no decodable frame)")
    times = np.asarray(times)
    if np.any(np.diff(times) <= 0):  # a container without usable stamps
        rate = fps or DEFAULT_FPS
        return CameraFrames([f"{cam.video}#{i}" for i in range(len(times))],
                            np.arange(len(times)) / rate, f"index / {rate:g} fps",
                            video=cam.video)
    return CameraFrames([f"{cam.video}#{i}" for i in range(len(times))], times, "container",
                        video=cam.video)


def bag_frames(bag, topic: str) -> CameraFrames:
    """One camera's frames from an image topic of a ROS bag, by header stamp."""
    t = bag_topic(bag, topic)  # raises, naming the topics that have images, on none
    return CameraFrames([f"{bag}:{topic}@{s}" for s in t.stamps_ns], t.stamps_ns * 1e-9,
                        t.stamp_source, bag=t)


def subset_frames(frames: CameraFrames, keep) -> CameraFrames:
    """Some of a stream's frames (``keep``: indices, in order), for a bag or image files.

    Raises
    ------
    ValueError
        A video's frames (they are decoded by position, so a video is not cut).
    """
    if frames.video is not None:
        raise ValueError(f"{frames.video}: a video's frames cannot be subset")
    keep = [int(k) for k in keep]
    bag = frames.bag
    if bag is not None:
        bag = replace(bag, stamps_ns=bag.stamps_ns[keep], order=bag.order[keep],
                      keys=[bag.keys[k] for k in keep])
    return CameraFrames([frames.names[k] for k in keep], np.asarray(frames.times)[keep],
                        frames.stamp_source,
                        paths=[frames.paths[k] for k in keep] if frames.paths else [],
                        bag=bag)


def frame_keys(frames: CameraFrames) -> list[str]:
    """The detection cache's content key of every frame: the SHA-1 of an image file, of a
    video file plus the frame index, or of a bag message (:attr:`BagTopic.keys`)."""
    if frames.bag is not None:
        return list(frames.bag.keys)
    return camera_frame_keys(frames.paths, frames.video, len(frames.times))


def _frames_of(frames: CameraFrames, wanted):
    """Yield ``(frame, grey image)`` of the frames in ``wanted`` (decoding a video or a bag
    once, in its own order; the other frames of a video are only ``grab()``-ed, those of a
    bag not deserialized, image files not read)."""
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
    cap = cv2.VideoCapture(str(frames.video))
    last = max(wanted)
    try:
        for i in range(last + 1):
            if i not in wanted:
                ok, img = cap.grab(), None
            else:
                ok, img = cap.read()
                ok = ok and img is not None
            if not ok:
                raise VideoDecodeError(f"{frames.video}: frame {i} cannot be decoded")
            if img is not None:
                yield i, cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    finally:
        cap.release()


def detect_stream(frames: CameraFrames, board: Board | str,
                  settings: DetectorSettings | None = None, workers: int | None = None,
                  progress: bool = True, side: str = "",
                  cache_path: Path | None = None) -> CameraStream:
    """Detect the board in every frame of one camera (threads, as the stereo pass).

    Frames the detection cache holds (the one-camera table of
    :func:`rig.io.sequences.detect_camera_sequence`, keyed by :func:`frame_keys`) are not
    decoded nor detected again; the new detections are merged into it.

    Parameters
    ----------
    frames : CameraFrames
    board : Board or str
    settings : DetectorSettings, optional
    workers : int, optional
        Worker processes (default: the number of cores; :func:`rig.io.sequences._pool`).
    progress : bool
    side : str
        For the progress bar.
    cache_path : Path, optional
        The detection cache file (:func:`rig.io.sequences.cache_file`); None: no cache.

    Returns
    -------
    CameraStream
    """
    board = parse_board(board)
    settings = settings or DetectorSettings()
    n_workers = workers or os.cpu_count() or 1
    cached, entry_keys = cached_frames(cache_path, frame_keys(frames) if cache_path else [],
                                       board, settings)
    out: list[Detection | None] = [cached.get(i) for i in range(len(frames.times))]
    todo = {i for i, d in enumerate(out) if d is None}
    tasks = ((i, img, board.spec, settings) for i, img in _frames_of(frames, todo))
    with tqdm(total=len(todo), desc=f"detecting {side}".strip(), unit="frame",
              disable=not progress) as bar:
        for i, d in _run_pass(_detect_frame, tasks, n_workers if len(todo) > 1 else 1):
            out[i] = d
            bar.update(1)
    missing = sorted(i for i in todo if out[i] is None)
    if missing:
        raise VideoDecodeError(f"{frames.names[missing[0]]}: {len(missing)} frames could not "
                               "be read back (the input ended early)")
    store_frames(cache_path, entry_keys, {i: out[i] for i in todo})
    return CameraStream(frames, out, len(todo))
