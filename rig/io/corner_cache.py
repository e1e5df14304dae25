"""The detection cache: every frame's corners, kept in ``<out_dir>/detections_cache.json``.

A second run on the same sequence detects nothing again.  Entries are keyed by the SHA-1
of each frame's content (:meth:`rig.io.frames.CameraFrames.frame_keys`: of an image file,
of a video file plus the frame index, of a bag message), the board spec and the detector
settings (:meth:`rig.targets.DetectorSettings.key`), in three tables: ``"pairs"``
(the stereo pass by index), ``"frames"`` (one camera's frames: the one-camera pass and the
streams put in time) and ``"videos"`` (a video's frame count, by its hash).

The file is JSON, version 1.  A missing, unreadable or malformed cache (or entry) costs a
warning and a detection, never an error; two runs into one folder merge their entries
under a lock (:func:`merge_into_cache`).
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from rig.io import jsontext
from rig.io.atomic import atomic_write_text
from rig.io.frames import StereoSource
from rig.targets import Detection, DetectorSettings
from rig.targets.boards import Board

__all__ = ["CACHE_NAME", "cache_file", "cached_frames", "cached_pairs", "load_cache",
           "merge_into_cache", "store_frames"]

CACHE_NAME = "detections_cache.json"


def _empty_cache() -> dict:
    return {"version": 1, "pairs": {}, "videos": {}, "frames": {}}


def _cache_warning(path: Path, why: str) -> None:
    """One line on stderr: a bad cache costs a detection pass, it is not an error."""
    print(f"warning: {path}: {why}", file=sys.stderr)


def load_cache(path: Path | None, warn: bool = True) -> dict:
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
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError):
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


def merge_into_cache(path: Path, pairs: dict, videos: dict, frames: dict | None = None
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
            store = load_cache(path, warn=False)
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


def cached_frames(cache_path: Path | None, frame_keys: list[str], board: Board,
                  settings: DetectorSettings, skip=()) -> tuple[dict[int, Detection], list[str]]:
    """One camera's detections that the cache holds (the table ``"frames"``).

    Parameters
    ----------
    cache_path : Path or None
        No cache: nothing is looked up.
    frame_keys : list of str
        Content key of each frame (:meth:`rig.io.frames.CameraFrames.frame_keys`).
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
    store = load_cache(cache_path)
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
    lock, :func:`merge_into_cache`); nothing without a cache or new detections."""
    if cache_path is not None and detections:
        merge_into_cache(cache_path, {}, {}, {entry_keys[i]: d.to_dict()
                                               for i, d in detections.items()})


def cached_pairs(store: dict, cache_path, src: StereoSource, n_pairs: int, board: Board,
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
