"""The detection pass's workers: one pool for every pass, and the tasks it runs.

Every pass (:mod:`rig.detection.stereo_pass`, :mod:`~rig.detection.camera_pass`,
:mod:`~rig.detection.stream_pass`) sends its frames through :func:`run_pass`: worker
processes forked on Linux, threads elsewhere, one per core, OpenCV's own threading set to 1
during the pass.  A task carries the parsed :class:`~rig.targets.boards.Board` itself (a
frozen dataclass: it pickles in about 150 bytes, so the workers parse nothing) and the
detector settings.
"""

from __future__ import annotations

import mmap
import multiprocessing
import sys
from concurrent.futures import (
    FIRST_COMPLETED,
    Executor,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rig.io.frames import read_image
from rig.io.sizes import odd_sizes_error
from rig.targets import detect, rough_detection

__all__ = ["FrameSlots", "SlotImage", "detect_frame", "detect_pair", "run_pass", "scan_pair",
           "verify_pair"]


#: The start method of the detection pass's worker processes: ``fork`` where the platform
#: has it (Linux), else None (worker threads, :func:`_pool`).
_FORK = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else None


def _pool(n_workers: int) -> Executor:
    """Workers for the detection pass: forked processes on Linux, else threads.

    Our grid finder and refinement are numpy code that holds the GIL most of the time, so
    threads ran a pass at about 1.5 of 2 cores; processes use both.  They are forked (no
    ``__main__`` guard is needed in the caller's script, nothing is imported again), all of
    them here, before the caller opens a video, with OpenCV set to one thread by the caller
    (:func:`run_pass`): the children inherit no decoder and no OpenCV thread pool, the
    two things a fork could leave half copied.  The tasks and results are pickled (the
    images, about a millisecond each).  Elsewhere, threads: OpenCV releases the GIL in
    ``imread``, the decoders and its own detectors.
    """
    if _FORK is None or multiprocessing.current_process().daemon:  # a daemon has no children
        return ThreadPoolExecutor(max_workers=n_workers, thread_name_prefix="rig-detect")
    ex = ProcessPoolExecutor(max_workers=n_workers, mp_context=_FORK)
    ex.submit(int).result()  # forks every worker now (the fork start method starts them all)
    return ex


def run_pass(worker, tasks, n_workers: int):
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


#: The shared memory of the last :class:`FrameSlots` made (the workers forked after it see it).
_SLOTS: mmap.mmap | None = None


@dataclass(frozen=True)
class SlotImage:
    """An image of a task in a :class:`FrameSlots` slot: where, of what shape and type (a
    few dozen bytes pickled, instead of the image's pixels)."""

    offset: int
    shape: tuple
    dtype: str

    def array(self) -> np.ndarray:
        """The image, read in place (valid until its slot is released)."""
        count = int(np.prod(self.shape))
        return np.frombuffer(_SLOTS, np.dtype(self.dtype), count, self.offset).reshape(self.shape)


class FrameSlots:
    """Shared memory for the frames of the tasks in flight, so that a task carries where its
    images are (:class:`SlotImage`) instead of their pixels.

    Pickling a 1024×768 grey pair to a worker and unpickling it there cost 3.5 ms of CPU
    (2.3 s in the caller and 1.3 s in the workers for 600 pairs): a fifth of the detection
    pass of a pre-screened 2-minute recording beside the decoding.  The memory is an
    anonymous shared mapping made before :func:`run_pass` forks its workers, which see what
    is written in it later.  Make it just before the pass and release each task's slot when
    its result is back (:meth:`release`), :meth:`close` it after the pass; a task that finds
    no slot free, or images too large for one, carries its pixels as before.

    Parameters
    ----------
    n_slots : int
        At least the tasks in flight at once (:func:`run_pass`: 4 per worker, and the one
        being made).
    nbytes : int
        Bytes of one task's images.
    """

    def __init__(self, n_slots: int, nbytes: int):
        global _SLOTS
        self.nbytes = int(nbytes)
        _SLOTS = self._buf = mmap.mmap(-1, max(1, int(n_slots) * self.nbytes))
        self._free = list(range(int(n_slots)))[::-1]
        self._held: dict = {}

    def put(self, key, images) -> list[SlotImage] | None:
        """The images copied into a free slot held for ``key``, or None (none free, too
        large)."""
        images = [np.ascontiguousarray(im) for im in images]
        if not self._free or sum(im.nbytes for im in images) > self.nbytes:
            return None
        slot = self._free.pop()
        offset, refs = slot * self.nbytes, []
        for im in images:
            ref = SlotImage(offset, tuple(im.shape), im.dtype.str)
            ref.array()[...] = im
            refs.append(ref)
            offset += im.nbytes
        self._held[key] = slot
        return refs

    def release(self, key) -> None:
        """``key``'s slot free again (its task is done)."""
        slot = self._held.pop(key, None)
        if slot is not None:
            self._free.append(slot)

    def close(self) -> None:
        """The memory given back (after the pass: its workers have ended)."""
        global _SLOTS
        self._free, self._held = [], {}
        if _SLOTS is self._buf:
            _SLOTS = None
        try:
            self._buf.close()
        except BufferError:  # an image still read somewhere: the collector frees it
            pass


def _image(x):
    """A task's image: read from its file, from its slot, or as it came."""
    if isinstance(x, Path):
        return read_image(x)
    return x.array() if isinstance(x, SlotImage) else x


def detect_frame(task):
    """Worker: (index, grey image or path, board, settings) → (index, Detection)."""
    i, image, board, settings = task
    img = read_image(image) if isinstance(image, Path) else image
    return i, detect(img, board, settings)


def _task_images(left, right, expect):
    """The grey images of a pair task (read when paths), each of the size expected (or an
    :class:`ImageSizeError` naming the file, before the costly detection)."""
    gl, gr = _image(left), _image(right)
    for side, img, path, ref in (("left", gl, left, expect[0]), ("right", gr, right, expect[1])):
        size = (img.shape[1], img.shape[0])
        if ref is not None and isinstance(path, Path) and size != ref[0]:
            raise odd_sizes_error([(str(path), size)], ref[1] + 1, ref[0], f"{side} images")
    return gl, gr


def detect_pair(task):
    """Worker: (index, left image or path, right image or path, board, settings,
    expected (size, name) of the left and right images or None)."""
    i, left, right, board, settings, expect = task
    gl, gr = _task_images(left, right, expect)
    return i, detect(gl, board, settings), detect(gr, board, settings)


def scan_pair(task):
    """Worker: the rough detections (:func:`rough_detection`) of a pair; the task is
    :func:`detect_pair`'s."""
    i, left, right, board, settings, expect = task
    gl, gr = _task_images(left, right, expect)
    return i, rough_detection(gl, board, settings), rough_detection(gr, board, settings)


def verify_pair(task):
    """Worker: (index, left image, right image, board, settings, (left, right) rough
    corners): the pair's detections from its rough corners (:func:`detect`'s ``start``)."""
    i, gl, gr, board, settings, (start_l, start_r) = task
    return (i, detect(gl, board, settings, start=start_l),
            detect(gr, board, settings, start=start_r))
