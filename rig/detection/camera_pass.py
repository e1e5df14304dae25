"""The one-camera pass: a board detected in every frame of one camera, diverse views kept.

The one-camera variant of :mod:`rig.detection.stereo_pass`: the same workers
(:func:`rig.detection.workers.run_pass`), detector, cache file (entries under
``"frames"``, :mod:`rig.io.corner_cache`) and view selection (:mod:`rig.detection.selection`:
a mono A-optimal design, or ROS's X, Y, size, skew spread).
"""

from __future__ import annotations

import os

import numpy as np
from tqdm import tqdm

from rig.detection.diagnostics import what_is_seen
from rig.detection.drops import Drops, camera_drops
from rig.detection.results import CameraDetections, CameraView
from rig.detection.selection import choose_views, selection_features, view_coverage
from rig.detection.view_motion import NEIGHBOURS, moving_frames
from rig.detection.workers import detect_frame, run_pass
from rig.errors import BoardNotFoundError, SequenceError, TooFewPairsError, VideoDecodeError
from rig.io.corner_cache import cache_file, cached_frames, store_frames
from rig.io.frames import CameraFrames, iter_video_frames, read_image
from rig.io.imageheader import image_size_from_header
from rig.io.sizes import LeftOut, check_one_size
from rig.io.video import video_length, video_truncation
from rig.targets import DetectorSettings
from rig.targets.boards import Board, ChessBoard

__all__ = ["detect_camera_sequence"]


def detect_camera_sequence(cam: CameraFrames, board: Board, *, out_dir=None,
                           cache: bool = True, cache_path=None,
                           max_views: int = 40, settings: DetectorSettings | None = None,
                           workers: int | None = None, progress: bool = True,
                           min_views: int = 3, left_out: LeftOut | None = None,
                           views: str = "design", neighbours: bool = False
                           ) -> CameraDetections:
    """Detect a board in every frame of one camera and select diverse views.

    The one-camera variant of :func:`rig.detection.stereo_pass.detect_stereo_sequence`
    (module doc); cache entries are keyed by the frame's content hash, board and settings.

    Parameters
    ----------
    cam : CameraFrames
        Image files or a video (:func:`rig.io.frames.open_camera`).
    board : Board
        Parsed by the caller.
    out_dir, cache, cache_path, max_views, settings, workers, progress
        As :func:`rig.detection.stereo_pass.detect_stereo_sequence`.
    min_views : int
        Fewest usable frames (default 3).
    left_out : LeftOut
        Frames left out (``--exclude``, ``--skip-odd-sizes``), rejected with their reason.
    views : {"design", "spread"}
        How the kept views are chosen (:func:`rig.detection.selection.choose_views`).
    neighbours : bool
        Keep only views whose previous or next frame is usable too (those with two on each
        side where enough are, :func:`rig.detection.view_motion.moving_frames`), and return
        the usable frames up to :data:`rig.detection.view_motion.NEIGHBOURS` on each side
        (the view's own among them; ``neighbours``: the board's motion at each view, for a
        rolling shutter, :mod:`calibration.rolling_shutter`).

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
    settings = settings or DetectorSettings()
    if max_views < 1:
        raise SequenceError(f"max_views must be ≥ 1, got {max_views}")
    n = len(cam.paths) if cam.kind == "images" else video_length(cam.video)
    names = [cam.name(i) for i in range(n)]
    partial: dict[int, str] = {}
    left_out = left_out or LeftOut()
    if cam.kind == "images":
        partial = left_out.frames(names, [image_size_from_header(p) for p in cam.paths])
    else:
        trunc = video_truncation(cam.video, n)
        if trunc is not None:
            partial = {i: f"{trunc.reason}; dropped" for i in range(trunc.first, n)}
    partial.update(left_out.excluded(names))
    cache_path = cache_file(out_dir, cache, cache_path)
    results, keys = cached_frames(cache_path, cam.frame_keys(n) if cache_path else [],
                                  board, settings, skip=partial)
    todo = [i for i in range(n) if i not in results and i not in partial]
    if todo:
        todo_set = set(todo)
        if cam.kind == "images":  # read in the workers
            tasks = ((i, cam.paths[i], board, settings) for i in todo)
        else:
            tasks = ((i, img, board, settings) for i, img in iter_video_frames(cam, n)
                     if i in todo_set)
        n_workers = (workers or os.cpu_count() or 1) if len(todo) > 1 else 1
        with tqdm(total=len(todo), desc="detecting", unit="frame", disable=not progress) as bar:
            for i, d in run_pass(detect_frame, tasks, n_workers):
                results[i] = d
                bar.update(1)
        missing = [i for i in todo if i not in results]
        if missing:
            raise VideoDecodeError(f"{cam.video}: frames {missing[:5]} could not be read back "
                                   "(the video ended early)")
        store_frames(cache_path, keys, {i: results[i] for i in todo})
    detections = _camera_detections(board, results, partial, names, cam, settings, max_views,
                                    min_views, cache_path, len(todo), views, neighbours)
    detections.n_cached = len(results) - len(todo)
    return detections


def _camera_detections(board, results, partial, names, cam, settings, max_views, min_views,
                       cache_path, n_detected, choice="design", neighbours: bool = False
                       ) -> CameraDetections:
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
            usable.append(CameraView.of(i, d, obj_all, names[i]))
    if n and not any(d.found or d.reason.startswith("blurred") for d in results.values()):
        first = read_image(cam.paths[0]) if cam.kind == "images" else \
            next(iter_video_frames(cam, 1))[1]
        raise BoardNotFoundError(
            f"no frame had a {board.size_text} {board.kind} ({board.spec}) ({n} frames "
            f"looked at); in the first frame ({names[0]}) there is: "
            f"{'; '.join(what_is_seen(first, board)) or 'nothing recognizable'}")
    if len(usable) < min_views:
        raise TooFewPairsError(
            f"only {len(usable)} usable frames of {n} (need {min_views}); "
            + ("rejected: " + "; ".join(f"{names[f]}: {r}" for f, r in rejected[:5])
               if rejected else "none was rejected: record more views of the board"))
    by_frame = {v.frame: v for v in usable}
    moving = set(moving_frames(by_frame, [set(by_frame)], min_views)) if neighbours else None
    candidates = [v for v in usable if moving is None or v.frame in moving]
    if len(candidates) < min_views:
        raise TooFewPairsError(f"only {len(candidates)} usable frames of {n} have a usable "
                               f"neighbouring frame (need {min_views}) to measure the board's "
                               "motion: record the board moving through consecutive frames")
    feats = np.array([selection_features(board, v.ids, v.corners, size) for v in candidates])
    keep, how = choose_views(board, candidates, feats, max_views, choice, (size,))
    views = [candidates[k] for k in keep]
    drops = Drops(board.n_points)
    camera_drops(drops, "camera", [(v.frame, v.name, results[v.frame]) for v in views])
    drops.views = [(int(f), names[f], str(r)) for f, r in rejected]
    return CameraDetections(
        board=board, views=views, usable=[v.frame for v in usable],
        rejected=rejected, coverage=view_coverage(feats[keep], cameras=("camera",)),
        image_size=size, n_frames=n, cache_path=cache_path, n_detected=n_detected,
        names=names, drops=drops, selection=how,
        neighbours={v.frame: [by_frame[f] for f in range(v.frame - NEIGHBOURS,
                                                         v.frame + NEIGHBOURS + 1)
                              if f in by_frame] for v in views} if neighbours else None)
