"""The detection pass's workers: one pool for every pass, and the tasks it runs.

Every pass (:mod:`rig.detection.stereo_pass`, :mod:`~rig.detection.camera_pass`,
:mod:`~rig.detection.stream_pass`) sends its frames through :func:`run_pass`: worker
processes forked on Linux, threads elsewhere, one per core, OpenCV's own threading set to 1
during the pass.  A task carries the parsed :class:`~rig.targets.boards.Board` itself (a
frozen dataclass: it pickles in about 150 bytes, so the workers parse nothing) and the
detector settings.
"""

from __future__ import annotations

import multiprocessing
import sys
from concurrent.futures import (
    FIRST_COMPLETED,
    Executor,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from pathlib import Path

import cv2

from rig.io.frames import read_image
from rig.io.sizes import odd_sizes_error
from rig.targets import detect, rough_detection

__all__ = ["detect_frame", "detect_pair", "run_pass", "scan_pair", "verify_pair"]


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


def detect_frame(task):
    """Worker: (index, grey image or path, board, settings) → (index, Detection)."""
    i, image, board, settings = task
    img = read_image(image) if isinstance(image, Path) else image
    return i, detect(img, board, settings)


def _task_images(left, right, expect):
    """The grey images of a pair task (read when paths), each of the size expected (or an
    :class:`ImageSizeError` naming the file, before the costly detection)."""
    gl = read_image(left) if isinstance(left, Path) else left
    gr = read_image(right) if isinstance(right, Path) else right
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
