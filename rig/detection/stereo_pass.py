"""The stereo pass by index: a board detected in every frame pair of a stereo sequence.

Every pair goes through :func:`rig.targets.detect` on the workers of
:func:`rig.detection.workers.run_pass` (forked processes on Linux, threads elsewhere; one
per core; OpenCV's own threading set to 1 during the pass) behind a tqdm bar.  A pair is
rejected, with its reason, when either view is blurred (variance of the Laplacian below
``settings.blur_threshold``, default :data:`rig.targets.DEFAULT_BLUR_THRESHOLD`) or
lacks the board, or when the two views share too few corners
(:mod:`rig.detection.usable`).  Detections are cached (:mod:`rig.io.corner_cache`), so a
second run on the same sequence detects nothing again.

Before detection, a truncated video's partial last frame (:mod:`rig.io.video`) is dropped
with a reason naming the file and the frame, and the image sizes are compared from the
files' headers (:func:`rig.io.sizes.header_sizes`; from the decoded image for other
formats), so that one frame of another size is refused before it is searched for the board.
The kept views are chosen by :mod:`rig.detection.selection`; a long recording can be
pre-screened (:mod:`rig.detection.prescreen`, :mod:`rig.detection.verification`).

Errors are :class:`rig.errors.SequenceError` (a ``ValueError``) subclasses.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import cv2
import numpy as np
from tqdm import tqdm

from rig.detection.diagnostics import board_not_found, too_few_pairs
from rig.detection.drops import stereo_drops
from rig.detection.pair_motion import moving_pairs, pair_neighbours
from rig.detection.prescreen import Prescreen, StillGate, prescreen_stride
from rig.detection.results import StereoDetections
from rig.detection.selection import choose_views, selection_features, view_coverage
from rig.detection.usable import board_seen, camera_size, usable_views
from rig.detection.verification import board_crop, verified_selection
from rig.detection.workers import FrameSlots, detect_pair, run_pass, scan_pair
from rig.errors import SequenceError, VideoDecodeError
from rig.io.corner_cache import cache_file, cached_pairs, load_cache, merge_into_cache
from rig.io.frames import StereoSource, iter_pairs, truncated_pairs
from rig.io.sizes import LeftOut, header_sizes
from rig.io.video import open_capture, video_length
from rig.targets import Detection, DetectorSettings
from rig.targets.boards import Board, ChessBoard

__all__ = ["SCAN_CROP_BYTES", "detect_stereo_sequence"]


#: Most bytes of frame crops kept from the scan of a pre-screened recording for the
#: verification (:func:`rig.detection.verification.board_crop`); the chosen pairs beyond are
#: decoded again.
SCAN_CROP_BYTES = 512 * 2**20


def detect_stereo_sequence(src: StereoSource, board: Board, *, out_dir=None,
                           cache: bool = True,
                           cache_path=None, max_views: int = 40,
                           settings: DetectorSettings | None = None,
                           blur_threshold: float | None | str = "default",
                           workers: int | None = None, progress: bool = True,
                           min_pairs: int = 3,
                           prescreen: Prescreen | None = None,
                           left_out: LeftOut | None = None,
                           views: str = "design", neighbours: bool = False
                           ) -> StereoDetections:
    """Detect a board in every frame pair of a stereo sequence and select diverse views.

    Parameters
    ----------
    src : StereoSource
        The two cameras' frames (:func:`rig.io.frames.open_stereo`).
    board : Board
        Parsed by the caller (:func:`rig.targets.boards.parse_board`).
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
        :data:`rig.targets.DEFAULT_BLUR_THRESHOLD`).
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
        (:mod:`rig.detection.prescreen`); the others are counted in ``n_skipped``, neither usable
        nor rejected.  Default: every pair.
    left_out : LeftOut
        Pairs left out (``--exclude``, ``--skip-odd-sizes``), rejected with their reason.
    views : {"design", "spread"}
        How the kept views are chosen (:func:`rig.detection.selection.choose_views`): for
        the calibration's precision (default) or spread over ROS's coverage measures.
    neighbours : bool
        Keep only pairs whose cameras each saw the board in a neighbouring frame, and
        return each camera's frames around the kept pairs (``neighbours``: the board's
        motion, for a rolling shutter, :mod:`rig.detection.pair_motion`).

    Returns
    -------
    StereoDetections

    Raises
    ------
    MissingFileError, VideoDecodeError, ImageSizeError, BoardNotFoundError, TooFewPairsError
    """
    settings = settings or DetectorSettings()
    if blur_threshold != "default":
        settings = replace(settings, blur_threshold=blur_threshold)
    # a long recording: the grid at half size first on large frames (about 2× faster), and
    # for a chessboard the rough corners of every sampled pair, verified only where the
    # view selection wants them (:func:`rig.detection.verification.verified_selection`)
    scan_first = prescreen is not None and isinstance(board, ChessBoard) \
        and settings.chessboard_method in ("auto", "grid")
    if prescreen is not None:
        settings = replace(settings, coarse_first=True)
    if max_views < 1:
        raise SequenceError(f"max_views must be ≥ 1, got {max_views}")
    cache_path = cache_file(out_dir, cache, cache_path)
    store = load_cache(cache_path)

    counts = _frame_counts(src, store["videos"])
    n_left, n_right = counts
    n_pairs = min(n_left, n_right)
    unpaired = [("left", i, src.left.name(i)) for i in range(n_pairs, n_left)]
    unpaired += [("right", i, src.right.name(i)) for i in range(n_pairs, n_right)]
    partial = truncated_pairs(src, counts, n_pairs)
    partial.update((left_out or LeftOut()).pairs(src, n_pairs, partial))
    results, pair_keys = cached_pairs(store, cache_path, src, n_pairs, board, settings)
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
            progress, max_views, scan_first, views)
        if cache_path is not None:
            merge_into_cache(cache_path, {pair_keys[i]: {"left": results[i][0].to_dict(),
                                                          "right": results[i][1].to_dict()}
                                           for i in new}, store["videos"])

    sizes = {side: camera_size(side, cam, results, n_pairs, partial, k)
             for k, (side, cam) in enumerate((("left", src.left), ("right", src.right)))}
    usable, rejected, n_l, n_r = usable_views(src, results, n_pairs, partial, board, settings)
    if n_pairs and n_l == 0 and n_r == 0:
        raise board_not_found(src, n_pairs, board)
    if len(usable) < min_pairs:
        raise too_few_pairs(usable, rejected, unpaired, n_pairs, n_l, n_r, min_pairs)
    if neighbours:
        usable = moving_pairs(usable, results, min_pairs)

    feats = np.array([
        np.concatenate([selection_features(board, v.ids, v.left, sizes["left"]),
                        selection_features(board, v.ids, v.right, sizes["right"])])
        for v in usable
    ])
    if chosen is None:
        keep, how = choose_views(board, usable, feats, max_views, views,
                                 (sizes["left"], sizes["right"]))
    else:
        chosen_set, how = set(chosen), views
        keep = np.array([k for k, v in enumerate(usable) if v.frame in chosen_set],
                        dtype=int)
    views = [usable[k] for k in keep]
    drops = stereo_drops(board.n_points, views, results, rejected, src.left.name)
    return StereoDetections(
        board=board, views=views, usable=[v.frame for v in usable], rejected=rejected,
        unpaired=unpaired, coverage=view_coverage(feats[keep]), image_size_left=sizes["left"],
        image_size_right=sizes["right"], n_pairs=n_pairs, cache_path=cache_path,
        n_detected=n_detected,
        n_skipped=n_pairs - len(partial) - len(results) - n_unverified,
        n_unverified=n_unverified,
        n_cached=sum(results.get(i) is pair for i, pair in cached.items()), drops=drops,
        selection=how, neighbours=pair_neighbours(
            views, results, board, lambda side, f: getattr(src, side).name(f))
        if neighbours else None,
    )


def _detect_todo(src: StereoSource, counts, todo: list[int], partial: dict, results: dict,
                 board: Board, settings: DetectorSettings, prescreen, stride: int,
                 workers: int | None, progress: bool, max_views: int, scan_first: bool,
                 views: str = "design"):
    """Detect the pairs ``todo`` into ``results``: all of them (:func:`_detect_pairs`), or
    with ``scan_first`` a scan of all and a verification of the views the selection picks
    (:func:`rig.detection.verification.verified_selection`).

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
                          stride, workers, progress, worker=scan_pair, crops=crops)
    chosen, verified = verified_selection(src, rough, crops, results, board,
                                           settings, max_views, workers, progress, views)
    no_board = [i for i, pair in rough.items() if not any(map(board_seen, pair))]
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
            lengths = ex.map(video_length, [c.video for c in uncounted.values()])
            for h, n in zip(uncounted, lengths, strict=True):
                videos[h] = n
    return [len(cam.paths) if h is None else int(videos[h])
            for h, cam in zip(hashes, (src.left, src.right), strict=True)]


def _detect_pairs(src: StereoSource, counts, todo: list[int], partial: dict, results: dict,
                  board: Board, settings: DetectorSettings, prescreen, stride: int,
                  workers: int | None, progress: bool, worker=detect_pair,
                  crops: dict | None = None) -> list[int]:
    """Detect the pairs ``todo`` into ``results`` on worker processes, behind a progress bar;
    returns the sampled pairs the pre-screening skipped as unchanged.  ``worker``:
    :func:`rig.detection.workers.detect_pair`, or :func:`~rig.detection.workers.scan_pair`
    for the rough detections, whose boards' surroundings
    (:func:`rig.detection.verification.board_crop`) then go to ``crops``
    (``{i: (left, right)}``) up to :data:`SCAN_CROP_BYTES` in all."""
    still: list[int] = []
    in_flight: dict[int, tuple] = {}  # the decoded frames whose detection is under way
    kept_bytes = 0
    n_workers = workers or os.cpu_count() or 1
    # with pre-screening each detected pair stands for `stride` frames of the recording
    bar = tqdm(total=len(todo) * stride,
               desc="scanning" if worker is scan_pair else "detecting",
               unit="frame" if prescreen else "pair", disable=not progress)
    all_images = src.left.kind == "images" and src.right.kind == "images" \
        and prescreen is None
    slots = None  # the decoded frames' way to the workers (FrameSlots), when their size is known
    frames = [i for i in range(min(counts)) if i not in partial]
    expect = (header_sizes(src.left, "left", frames),
              header_sizes(src.right, "right", frames))
    if all_images:
        tasks = ((i, src.left.paths[i], src.right.paths[i], board, settings, expect)
                 for i in todo)
    else:
        todo_set = set(todo)
        gate = StillGate(prescreen.still_threshold, prescreen.thumbnail_scale) \
            if prescreen else None
        nbytes = _pair_bytes(src, expect) if n_workers > 1 and len(todo) > 1 else 0
        slots = FrameSlots(4 * n_workers + 2, nbytes) if nbytes else None

        def tasks_of_moved():
            for i, gl, gr in iter_pairs(src, todo_set.__contains__):
                if gate is None or gate.moved(gl, gr):
                    if crops is not None:
                        in_flight[i] = (gl, gr)
                    shared = slots.put(i, (gl, gr)) if slots is not None else None
                    yield (i, *(shared or (gl, gr)), board, settings, expect)
                else:
                    still.append(i)
                    bar.update(stride)

        tasks = tasks_of_moved()
    try:
        for i, dl, dr in run_pass(worker, tasks, n_workers if len(todo) > 1 else 1):
            if slots is not None:
                slots.release(i)
            results[i] = (dl, dr)
            frames = in_flight.pop(i, None)
            # only a pair with the board in both views can be chosen, and so verified
            if frames is not None and dl.found and dr.found and kept_bytes < SCAN_CROP_BYTES:
                crops[i] = (board_crop(frames[0], dl, board), board_crop(frames[1], dr, board))
                kept_bytes += sum(c[2].nbytes for c in crops[i])
            bar.update(stride)
    finally:
        bar.close()
        if slots is not None:
            slots.close()
    skipped_still = set(still)
    missing = [i for i in todo if i not in results and i not in skipped_still]
    if missing:
        raise VideoDecodeError(
            f"frames {missing[:5]} of the sequence could not be read back "
            "(the videos ended early)"
        )
    return still


def _pair_bytes(src: StereoSource, expect) -> int:
    """Bytes of one decoded grey pair (:class:`rig.detection.workers.FrameSlots`' slot):
    from the videos' headers (a side-by-side video's two halves together) and the image
    files' (``expect``, :func:`rig.io.sizes.header_sizes`); 0 where a size is not known."""
    total = 0
    for cam, ref in ((src.left, expect[0]), (src.right, expect[1])):
        if cam.kind == "video":
            cap = open_capture(cam.video)
            w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            cap.release()
            size = (w // 2, h) if src.side_by_side else (w, h)
        else:
            size = None if ref is None else ref[0]
        if size is None or min(size) <= 0:
            return 0
        total += size[0] * size[1]
    return total
