"""Each camera's frames with their timestamps, for the passes that put two streams in time.

For free-running cameras (:mod:`rig.stereo.sync`) the two cameras are read separately: each
frame keeps its own stamp and the pairs are made later, at common instants
(:mod:`rig.detection.synchronized`).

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
- videos: the container's stamps (``cv2.CAP_PROP_POS_MSEC``, from the encoded packets without
  decoding them where the backend can: :func:`rig.io.video.video_stamps`);
- ROS bag topics (:mod:`rig.io.bags`): the messages' header stamps;
- otherwise the frame index divided by ``fps`` (given, or 30 assumed and said so).
"""

from __future__ import annotations

import csv
import re
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from rig.errors import MissingFileError, SequenceError
from rig.io.bags import bag_topic
from rig.io.frames import CameraFrames, natural_key
from rig.io.video import video_stamps

__all__ = ["bag_frames", "camera_frames", "name_stamps", "read_euroc_csv", "stamp_kind",
           "subset_frames"]

#: Frame rate assumed for image folders without stamps when none is given.
DEFAULT_FPS = 30.0
#: The fastest frame rate given (fps): an infinite one stamped every frame at 0 s.
MAX_FPS = 1e5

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


def camera_frames(cam: CameraFrames, side: str, fps: float | None = None) -> CameraFrames:
    """One camera's frames with their stamps (see the module doc), in stamp order.

    Parameters
    ----------
    cam : CameraFrames
        Image files or a video, as resolved by :func:`rig.io.frames.open_camera`.
    side : str
        ``"left"`` or ``"right"``, for messages.
    fps : float, optional
        Frame rate of images without stamps.

    Returns
    -------
    CameraFrames
        ``cam`` with ``times`` and ``stamp_source`` (image files reordered by stamp).
    """
    if fps is not None and not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise SequenceError(f"the {side} frame rate (--fps) must be above 0 and at most "
                            f"{MAX_FPS:g} fps, got {float(fps):.3g}")
    if cam.kind == "images":
        files, times, source = _image_stamps(list(cam.paths), fps)
        return CameraFrames(paths=files, times=times, stamp_source=source)
    cap = cv2.VideoCapture(str(cam.video))
    opened = cap.isOpened()
    cap.release()
    if not opened:
        raise MissingFileError(f"cannot open the {side} video {cam.video}")
    times = np.asarray(video_stamps(cam.video))  # not decoded: the detection decodes once
    if np.any(np.diff(times) <= 0):  # a container without usable stamps
        rate = fps or DEFAULT_FPS
        return CameraFrames(video=cam.video, times=np.arange(len(times)) / rate,
                            stamp_source=f"index / {rate:g} fps")
    return CameraFrames(video=cam.video, times=times, stamp_source="container")


def bag_frames(bag, topic: str) -> CameraFrames:
    """One camera's frames from an image topic of a ROS bag, by header stamp."""
    t = bag_topic(bag, topic)  # raises, naming the topics that have images, on none
    return CameraFrames(bag=t, times=t.stamps_ns * 1e-9, stamp_source=t.stamp_source,
                        source=str(bag))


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
    return CameraFrames(paths=[frames.paths[k] for k in keep] if frames.paths else [],
                        bag=bag, times=np.asarray(frames.times)[keep],
                        stamp_source=frames.stamp_source, source=frames.source)
