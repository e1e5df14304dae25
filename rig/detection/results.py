"""What the detection passes return: the kept views of a stereo sequence or of one camera,
and one camera's stream detected frame by frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.detection.drops import Drops
from rig.detection.selection import CHOICE_TEXT
from rig.io.frames import CameraFrames
from rig.targets.boards import Board

__all__ = ["CameraDetections", "CameraStream", "CameraView", "StereoDetections", "StereoView"]


def _selection_line(how: str, kept: int, usable: int) -> list[str]:
    """The summary's line on how the kept views were chosen (none when not said, or when
    every usable view is kept)."""
    if not how or how == "all":
        return []
    return [f"  views: {kept} of {usable} usable chosen {CHOICE_TEXT[how]}"]


@dataclass
class StereoView:
    """One kept view: the corners seen in both images.

    Attributes
    ----------
    frame : int
        Index of the pair in the sequence.
    ids : array, shape (M,)
        Corner ids (into ``board.object_points()``) seen in both views.
    left, right : array, shape (M, 2)
        Their pixels in the left and right images.
    object_points : array, shape (M, 3)
    names : (str, str)
        Left and right frame names (file or ``video#index``).
    """

    frame: int
    ids: np.ndarray
    left: np.ndarray
    right: np.ndarray
    object_points: np.ndarray
    names: tuple[str, str] = ("", "")


@dataclass
class StereoDetections:
    """Result of :func:`rig.detection.stereo_pass.detect_stereo_sequence`.

    Attributes
    ----------
    board : Board
    views : list of StereoView
        The kept (selected) views, in frame order.
    usable : list of int
        Every frame whose pair was usable (before selection).
    rejected : list of (int, str)
        ``(frame, reason)`` of the rejected pairs.
    unpaired : list of (str, int, str)
        ``(side, index, name)`` of frames without a partner in the other sequence.
    coverage : dict
        ``{"left": {"X": {...}, "Y": ..., "size": ..., "skew": ...}, "right": ...,
        "n_views": int}``, each measure ``{"min", "max", "progress"}``.
    image_size_left, image_size_right : (int, int)
    n_pairs : int
    cache_path : Path or None
    n_detected : int
        Pairs actually detected in this run.
    n_skipped : int
        Pairs the pre-screening left undetected (:mod:`rig.detection.prescreen`).
    n_unverified : int
        Pairs the pre-screening scanned, where the board's rough corners were found in both
        views, but that the view selection did not need: not verified (neither usable nor
        rejected; :func:`rig.targets.rough_detection`).
    n_cached : int
        Pairs whose detections came from the cache.
    """

    board: Board
    views: list[StereoView]
    usable: list[int]
    rejected: list[tuple[int, str]]
    unpaired: list[tuple[str, int, str]]
    coverage: dict
    image_size_left: tuple[int, int]
    image_size_right: tuple[int, int]
    n_pairs: int
    cache_path: Path | None = None
    n_detected: int = 0
    n_skipped: int = 0
    n_unverified: int = 0
    n_cached: int = 0
    #: How the streams were put in time
    #: (:func:`rig.detection.synchronized.detect_synchronized`), or None.
    sync: dict | None = None
    #: The corners dropped in the kept views and the rejected pairs, with their reasons
    #: (:mod:`rig.detection.drops`), or None.
    drops: Drops | None = None
    #: How the kept views were chosen: a key of
    #: :data:`rig.detection.selection.CHOICE_TEXT` ("" when not said).
    selection: str = ""
    #: Free-running pairs: ``{left frame: ((N, 2), (N, 2))}``, how far an error of the time
    #: offset moves each kept view's left and right corners, px per second of error
    #: (:mod:`rig.detection.interpolation`), or None.
    offset_shifts: dict | None = None
    #: ``{kept frame: (left views, right views)}``: each camera's usable frames around each
    #: kept pair (its own among them), when asked for (a rolling shutter's board motion,
    #: :mod:`rig.detection.pair_motion`), else None.
    neighbours: dict | None = None

    @property
    def frames(self) -> list[int]:
        return [v.frame for v in self.views]

    def summary(self) -> str:
        lines = [
            f"{self.n_pairs} pairs, {len(self.usable)} usable, {len(self.views)} kept, "
            f"{len(self.rejected)} rejected, {len(self.unpaired)} unpaired "
            f"({self.n_detected} detected"
            + (f", {self.n_cached} from the cache" if self.n_cached else "")
            + (f", {self.n_skipped} skipped by the pre-screening" if self.n_skipped else "")
            + (f", {self.n_unverified} with the board scanned but not needed by the view "
               "selection" if self.n_unverified else "") + ")"
        ]
        if self.drops is not None:
            lines.append("  " + self.drops.summary_line())
        lines += _selection_line(self.selection, len(self.views), len(self.usable))
        for cam in ("left", "right"):
            c = self.coverage.get(cam, {})
            lines.append(f"  {cam}: " + "  ".join(
                f"{k} {v['min']:.2f}–{v['max']:.2f} ({100 * v['progress']:.0f}%)"
                for k, v in c.items()))
        for f, r in self.rejected[:10]:
            lines.append(f"  rejected frame {f}: {r}")
        if len(self.rejected) > 10:
            lines.append(f"  ... and {len(self.rejected) - 10} more rejected")
        for side, i, name in self.unpaired[:10]:
            lines.append(f"  unpaired {side} frame {i}: {name}")
        if self.sync:
            lines.append("  sync: " + self.sync["text"])
        return "\n".join(lines)


@dataclass
class CameraView:
    """One kept view of a single camera.

    Attributes
    ----------
    frame : int
        Index of the frame in the sequence.
    ids : array, shape (M,)
        Corner ids (into ``board.object_points()``), sorted.
    corners : array, shape (M, 2)
        Their pixels.
    object_points : array, shape (M, 3)
    name : str
        The frame's file (or ``video#index``).
    """

    frame: int
    ids: np.ndarray
    corners: np.ndarray
    object_points: np.ndarray
    name: str = ""

    @classmethod
    def of(cls, frame: int, detection, object_points_all: np.ndarray, name: str = ""):
        """The view of a found :class:`rig.targets.Detection`, its corners in id order;
        ``object_points_all`` is ``board.object_points()``."""
        order = np.argsort(detection.ids)
        ids = detection.ids[order]
        return cls(frame, ids, detection.corners[order], object_points_all[ids], name)


@dataclass
class CameraDetections:
    """Result of :func:`rig.detection.camera_pass.detect_camera_sequence` (one camera's
    :class:`StereoDetections`).

    Attributes
    ----------
    board : Board
    views : list of CameraView
        The kept (selected) views, in frame order.
    usable : list of int
    rejected : list of (int, str)
        ``(frame, reason)``.
    coverage : dict
        ``{"camera": {"X": {...}, ...}, "n_views": int}``.
    image_size : (int, int)
    n_frames, n_detected : int
    cache_path : Path or None
    names : list of str
        Every frame's name.
    """

    board: Board
    views: list[CameraView]
    usable: list[int]
    rejected: list[tuple[int, str]]
    coverage: dict
    image_size: tuple[int, int]
    n_frames: int
    cache_path: Path | None = None
    n_detected: int = 0
    names: list = field(default_factory=list)
    #: Frames whose detections came from the cache (the others of ``n_frames`` were
    #: detected in this run or left out before any detection).
    n_cached: int = 0
    #: The corners dropped in the kept views and the rejected frames, with their reasons
    #: (:mod:`rig.detection.drops`), or None.
    drops: Drops | None = None
    #: How the kept views were chosen (as :attr:`StereoDetections.selection`).
    selection: str = ""
    #: Free-running pairs: ``{left frame: ((N, 2), (N, 2))}``, how far an error of the time
    #: offset moves each kept view's left and right corners, px per second of error
    #: (:mod:`rig.detection.interpolation`), or None.
    offset_shifts: dict | None = None
    #: ``{kept frame: [CameraView, …]}``: the usable frames around each kept view (its own
    #: among them), when asked for (a rolling shutter's board motion), else None.
    neighbours: dict | None = None

    @property
    def frames(self) -> list[int]:
        return [v.frame for v in self.views]

    def summary(self) -> str:
        c = self.coverage.get("camera", {})
        lines = [f"{self.n_frames} frames, {len(self.usable)} usable, {len(self.views)} kept, "
                 f"{len(self.rejected)} rejected ({self.n_detected} detected"
                 + (f", {self.n_cached} from the cache" if self.n_cached else "") + ")",
                 "  camera: " + "  ".join(f"{k} {v['min']:.2f}–{v['max']:.2f} "
                                          f"({100 * v['progress']:.0f}%)" for k, v in c.items())]
        if self.drops is not None:
            lines.append("  " + self.drops.summary_line())
        lines += _selection_line(self.selection, len(self.views), len(self.usable))
        lines += [f"  rejected frame {f} ({self.names[f]}): {r}" for f, r in self.rejected[:10]]
        if len(self.rejected) > 10:
            lines.append(f"  ... and {len(self.rejected) - 10} more rejected")
        return "\n".join(lines)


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
        # a pre-screened stream's frames not looked at are None
        first = next((d for d in self.detections if d is not None), None)
        return tuple(first.image_size) if first is not None else (0, 0)
