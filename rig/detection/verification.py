"""The scan-then-verify pass of a pre-screened chessboard recording
(:mod:`rig.detection.prescreen`).

The sampled pairs are only *scanned* (:func:`rig.targets.rough_detection`); the
views are chosen on their rough corners for the calibration's precision
(:func:`rig.detection.selection.precision_order`), and only the chosen ones, with
:data:`SPARE_VIEWS` more, are verified (:func:`rig.targets.detect` from their rough
corners) on the surroundings of the board that the scan kept of their frames
(:func:`board_crop`), or decoded again: the same corners as a full detection's.
"""

from __future__ import annotations

import os

import numpy as np
from tqdm import tqdm

from calibration.folds import farthest_point_order
from rig.detection.selection import pair_features, precision_order
from rig.detection.usable import min_shared_corners, usable_pair
from rig.detection.workers import run_pass, verify_pair
from rig.errors import VideoDecodeError
from rig.io.frames import StereoSource, pairs_of
from rig.targets import Detection, DetectorSettings
from rig.targets.boards import Board, ChessBoard
from rig.targets.saddles import MAX_MOVE, MAX_SYMMETRY_RADIUS, neighbour_spacing

__all__ = ["SPARE_VIEWS", "board_crop", "uncropped", "verified_selection"]


def board_crop(img: np.ndarray, rough: Detection, board: ChessBoard):
    """``(x0, y0, pixels)``: the part of a frame that verifying ``rough``'s corners (a board
    found) reads (:func:`detect` from them).

    Its bounding box, widened by what the verification can reach: the symmetry windows
    (at most :data:`~rig.targets.saddles.MAX_SYMMETRY_RADIUS`, sized again where a corner
    moved, by at most :data:`~rig.targets.saddles.MAX_MOVE` of its spacing), their gradients'
    3 px and the sharpness's tenth of the board (:func:`~rig.targets.sharpness`),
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


def uncropped(crop, size: tuple[int, int]) -> np.ndarray:
    """A frame of ``size`` (w, h) holding a :func:`board_crop` (black elsewhere)."""
    x0, y0, pixels = crop
    img = np.zeros((size[1], size[0]), np.uint8)
    img[y0:y0 + pixels.shape[0], x0:x0 + pixels.shape[1]] = pixels
    return img


#: Views verified beyond ``max_views`` in each pass of :func:`verified_selection` (a
#: fraction of ``max_views``): the next ones of the selection's order, should some fail.
SPARE_VIEWS = 0.25


def verified_selection(src: StereoSource, rough: dict, crops: dict, results: dict,
                        board: Board, settings: DetectorSettings, max_views: int,
                        workers: int | None, progress: bool,
                        views: str = "design") -> tuple[list[int], list[int]]:
    """The views chosen among scanned pairs, verified: their detections go to ``results``.

    ``rough`` holds :func:`rough_detection` pairs.  Pairs without the board (where the grid
    finder, the first step of :func:`detect`, found none) go to ``results`` as they are.
    The rest, with the usable pairs already in ``results`` (from the cache), are ordered for
    the calibration's precision (:func:`precision_order`, on the rough corners; where no
    rig can be estimated from them, or with ``views="spread"``, spread by
    :func:`farthest_point_order` of their coverage features); the first ``max_views`` and
    :data:`SPARE_VIEWS` more not yet verified are verified on their ``crops`` from the
    scan, or decoded again (:func:`detect` from their rough corners, the same corners as a
    full detection's); those that fail drop out and
    the selection is made again, until every chosen view is verified (none failing, the
    order stands: it is made on the rough corners, so it is not made twice).  Returns the
    chosen frames and the verified ones.
    """
    min_common = min_shared_corners(board, settings)
    alive = set()  # the candidates
    for i, (dl, dr) in rough.items():
        if dl.found and dr.found:
            alive.add(i)
        else:  # what detect() says too: the finder found no board, or a blurred one
            results[i] = (dl, dr)
    alive |= {i for i, pair in results.items()
              if i not in rough and usable_pair(*pair, min_common)}
    n_workers = workers or os.cpu_count() or 1
    spare = max(1, int(np.ceil(SPARE_VIEWS * max_views)))
    verified: list[int] = []
    while alive:
        pairs = {i: rough.get(i) or results[i] for i in sorted(alive)}
        order = precision_order(board, pairs, max_views + spare) if views == "design" \
            else None
        if order is None:  # no intrinsics to weigh the views by: spread them
            frames = list(pairs)
            order = [frames[k] for k in farthest_point_order(
                np.array([pair_features(board, *pairs[i]) for i in frames]),
                max_views + spare)]
        if all(i in results for i in order[:max_views]):
            return sorted(order[:max_views]), verified
        need = [i for i in order if i not in results]
        verified += need
        bar = tqdm(total=len(need), desc="verifying", unit="pair", disable=not progress)
        tasks = ((i, gl, gr, board, settings, (rough[i][0].corners, rough[i][1].corners))
                 for i, gl, gr in frames_to_verify(src, need, crops, rough))
        try:
            for i, dl, dr in run_pass(verify_pair, tasks, n_workers if len(need) > 1 else 1):
                results[i] = (dl, dr)
                bar.update(1)
        finally:
            bar.close()
        if missing := [i for i in need if i not in results]:
            raise VideoDecodeError(f"frames {missing[:5]} of the sequence could not be read "
                                   "back a second time (the videos ended early)")
        failed = {i for i in need if not usable_pair(*results[i], min_common)}
        if not failed:  # the same candidates: the same order, now every chosen one verified
            return sorted(order[:max_views]), verified
        alive -= failed
    return [], verified


def frames_to_verify(src: StereoSource, frames: list[int], crops: dict,
                      rough: dict):
    """Yield (i, left_gray, right_gray) of the pairs ``frames``: from their crops where the
    scan kept them (:func:`uncropped`), the others decoded again
    (:func:`rig.io.frames.pairs_of`)."""
    again = []
    for i in frames:
        if i in crops:
            yield (i, *(uncropped(c, d.image_size)
                        for c, d in zip(crops[i], rough[i], strict=True)))
        else:
            again.append(i)
    if again:
        yield from pairs_of(src, sorted(again))
