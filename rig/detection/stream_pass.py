"""The stream pass: the board detected in every frame of one camera's stream, alone.

For cameras put in time later (:mod:`rig.detection.synchronized`): each frame keeps its
own stamp (:mod:`rig.io.streams`); the frames go through the workers of
:func:`rig.detection.workers.run_pass` and the one-camera table of the detection cache
(:mod:`rig.io.corner_cache`).
"""

from __future__ import annotations

import os
from pathlib import Path

from tqdm import tqdm

from rig.detection.results import CameraStream
from rig.detection.workers import detect_frame, run_pass
from rig.errors import VideoDecodeError
from rig.io.corner_cache import cached_frames, store_frames
from rig.io.frames import CameraFrames, frames_of
from rig.targets import Detection, DetectorSettings
from rig.targets.boards import Board

__all__ = ["detect_stream"]


def detect_stream(frames: CameraFrames, board: Board,
                  settings: DetectorSettings | None = None, workers: int | None = None,
                  progress: bool = True, side: str = "",
                  cache_path: Path | None = None, only=None) -> CameraStream:
    """Detect the board in every frame of one camera (threads, as the stereo pass).

    Frames the detection cache holds (the one-camera table of
    :func:`rig.detection.camera_pass.detect_camera_sequence`, keyed by
    :meth:`rig.io.frames.CameraFrames.frame_keys`) are not
    decoded nor detected again; the new detections are merged into it.

    Parameters
    ----------
    frames : CameraFrames
        With their stamps (:func:`rig.io.streams.camera_frames`, a bag's topic).
    board : Board
    settings : DetectorSettings, optional
    workers : int, optional
        Worker processes (default: the number of cores; :func:`rig.detection.workers.run_pass`).
    progress : bool
    side : str
        For the progress bar.
    cache_path : Path, optional
        The detection cache file (:func:`rig.io.corner_cache.cache_file`); None: no cache.
    only : set of int, optional
        Detect only these frames (a pre-screening's sample); the others' detections are
        None (not looked at), unless the cache holds them.

    Returns
    -------
    CameraStream
    """
    settings = settings or DetectorSettings()
    n_workers = workers or os.cpu_count() or 1
    cached, entry_keys = cached_frames(cache_path, frames.frame_keys() if cache_path else [],
                                       board, settings)
    out: list[Detection | None] = [cached.get(i) for i in range(len(frames.times))]
    todo = {i for i, d in enumerate(out) if d is None and (only is None or i in only)}
    tasks = ((i, img, board, settings) for i, img in frames_of(frames, todo))
    with tqdm(total=len(todo), desc=f"detecting {side}".strip(), unit="frame",
              disable=not progress) as bar:
        for i, d in run_pass(detect_frame, tasks, n_workers if len(todo) > 1 else 1):
            out[i] = d
            bar.update(1)
    missing = sorted(i for i in todo if out[i] is None)
    if missing:
        raise VideoDecodeError(f"{frames.names[missing[0]]}: {len(missing)} frames could not "
                               "be read back (the input ended early)")
    store_frames(cache_path, entry_keys, {i: out[i] for i in todo})
    return CameraStream(frames, out, len(todo))
