"""Every drop explained: the corners the detector dropped in the kept views, and the views
the passes rejected, each with its frame and reason, counted per kind of reason.

The detector (:mod:`rig.targets.saddles`) drops a corner that fails one of its checks and
says why (:attr:`rig.targets.Detection.dropped_reasons`); a corner of the board it names
neither kept nor dropped (a partial view's corners outside its grid, a ChArUco corner not
seen) is counted as :data:`NOT_FOUND`.  So, per camera image of a kept view,
kept + dropped = the board's corners.  A stereo pair's calibration uses the corners kept
in BOTH images; each image's drops are counted in its own camera.

A reason's *kind* (:func:`reason_kind`) is its text without the figures, which differ from
corner to corner: "off the prediction from its grid neighbours (1.23 px > 0.50)" is of the
kind "off the prediction from its grid neighbours".  The files (``meta["detection"]``,
:meth:`Drops.to_dict`) hold the kinds in a table and each drop as ``[frame, corner, code]``.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from rig.targets import Detection

__all__ = ["NOT_FOUND", "DroppedCorner", "Drops", "camera_drops", "reason_kind", "stereo_drops"]

#: The reason of a board corner a detection neither kept nor dropped.
NOT_FOUND = "not found by the detector"

_FIGURE = re.compile(r"(?<![\w.×])-?\d+(\.\d+)?(?![\w.×])")  # not a board size: 9×6


def reason_kind(reason: str) -> str:
    """The kind of a drop's reason: the text before its first `` (``, figures as ``N``,
    without a ``left: ``/``right: `` prefix; the kinds of a reason of several parts
    (``"; "``) joined by `` and ``."""
    kinds = []
    for part in reason.split("; "):
        part = re.sub(r"^(left|right): ", "", part.strip())
        part = _FIGURE.sub("N", part.split(" (")[0]).strip()
        if part and part not in kinds and part != "dropped":
            kinds.append(part)
    return " and ".join(kinds) or reason


@dataclass(frozen=True)
class DroppedCorner:
    """One corner of a kept view the detector did not keep.

    Attributes
    ----------
    frame : int
        The view's frame index (the left frame's for a pair).
    name : str
        The image's name (file or ``video#index``).
    camera : str
        ``"left"``, ``"right"`` or ``"camera"``.
    corner : int
        Its id (into ``board.object_points()``).
    reason : str
        Why, as the detector said it (with its figures).
    """

    frame: int
    name: str
    camera: str
    corner: int
    reason: str

    @property
    def kind(self) -> str:
        return reason_kind(self.reason)


@dataclass
class Drops:
    """The drops of one detection pass (module doc).

    Attributes
    ----------
    n_board : int
        Corners of one board.
    n_images : dict
        ``{camera: images of kept views}``.
    n_kept : dict
        ``{camera: corners the detector kept in those images}``.
    corners : list of DroppedCorner
    views : list of (int, str, str)
        ``(frame, name, reason)`` of each rejected view.
    """

    n_board: int
    n_images: dict = field(default_factory=dict)
    n_kept: dict = field(default_factory=dict)
    corners: list = field(default_factory=list)
    views: list = field(default_factory=list)

    @property
    def n_corners(self) -> int:
        """Board corners in every image of the kept views (kept + dropped)."""
        return self.n_board * sum(self.n_images.values())

    def corner_counts(self) -> dict:
        """``{kind: dropped corners}``, most first."""
        return dict(Counter(d.kind for d in self.corners).most_common())

    def view_counts(self) -> dict:
        """``{kind: rejected views}``, most first."""
        return dict(Counter(reason_kind(r) for _, _, r in self.views).most_common())

    def summary_line(self) -> str:
        """One line: the dropped corners of the kept views and the rejected views, with a
        count per kind of reason."""
        def counted(counts: dict) -> str:
            return ", ".join(f"{n} {k}" for k, n in counts.items())

        images = " + ".join(str(n) for n in self.n_images.values())
        per_cam = Counter(d.camera for d in self.corners)
        detail = [", ".join(f"{cam} {per_cam.get(cam, 0)}" for cam in self.n_images)] \
            if len(self.n_images) > 1 else []
        if self.corners:
            detail.append(counted(self.corner_counts()))
        line = (f"corners dropped by the detector: {len(self.corners)} of {self.n_corners} "
                f"in {images} images")
        if detail:
            line += f" ({'; '.join(detail)})"
        line += f"; views rejected: {len(self.views)}"
        if self.views:
            line += f" ({counted(self.view_counts())})"
        return line

    def to_dict(self) -> dict:
        """``meta["detection"]`` of ``rig.json`` / ``camera.json``: the counts per kind, and
        each drop as ``[frame, corner, code]`` per camera (corners) or ``[frame, code]``
        (views), ``code`` indexing ``reasons``; ``names`` maps a frame to its image name."""
        kinds = list(dict.fromkeys([d.kind for d in self.corners]
                                   + [reason_kind(r) for _, _, r in self.views]))
        code = {k: i for i, k in enumerate(kinds)}
        cams: dict = {}
        for d in self.corners:
            c = cams.setdefault(d.camera, {"dropped": [], "names": {}})
            c["dropped"].append([int(d.frame), int(d.corner), code[d.kind]])
            c["names"][str(d.frame)] = d.name
        return {
            "board_corners": int(self.n_board),
            "images": {c: int(n) for c, n in self.n_images.items()},
            "corners_kept": {c: int(n) for c, n in self.n_kept.items()},
            "corners_dropped": len(self.corners),
            "reasons": kinds,
            "corner_counts": self.corner_counts(),
            "corners": cams,
            "views_rejected": len(self.views),
            "view_counts": self.view_counts(),
            "views": [[int(f), name, code[reason_kind(r)]] for f, name, r in self.views],
            "text": self.summary_line(),
        }


def camera_drops(drops: Drops, camera: str, views: list[tuple[int, str, Detection]]) -> None:
    """Add one camera's kept views ``(frame, name, detection)`` to ``drops``: the ids the
    detection dropped with its reasons, the board's other missing ids as :data:`NOT_FOUND`."""
    drops.n_images[camera] = drops.n_images.get(camera, 0) + len(views)
    for frame, name, det in views:
        kept = {int(i) for i in np.asarray(det.ids).reshape(-1)}
        drops.n_kept[camera] = drops.n_kept.get(camera, 0) + len(kept)
        said = {}
        for i, why in zip(np.asarray(det.dropped_ids).reshape(-1), det.dropped_reasons,
                          strict=True):
            if int(i) not in kept:
                said.setdefault(int(i), str(why))
        for i in range(drops.n_board):
            if i not in kept:
                drops.corners.append(DroppedCorner(int(frame), str(name), camera, i,
                                                   said.get(i, NOT_FOUND)))


def stereo_drops(n_board: int, views, detections, rejected, name_of) -> Drops:
    """The drops of a stereo pass.

    Parameters
    ----------
    n_board : int
        Corners of one board.
    views : list of StereoView
        The kept views.
    detections : mapping
        ``{frame: (left Detection, right Detection or None)}`` for every kept view's frame
        (None: the right corners were interpolated between frames, no single detection:
        only the left camera's drops are counted).
    rejected : list of (int, str)
        The rejected pairs ``(frame, reason)``.
    name_of : callable
        Frame index → the frame's (left) name.
    """
    drops = Drops(n_board)
    camera_drops(drops, "left", [(v.frame, v.names[0], detections[v.frame][0]) for v in views])
    right = [(v.frame, v.names[1], detections[v.frame][1]) for v in views
             if detections[v.frame][1] is not None]
    if right or not views:
        camera_drops(drops, "right", right)
    drops.views = [(int(f), str(name_of(f)), str(r)) for f, r in rejected]
    return drops
